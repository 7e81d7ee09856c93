// avr/pgmspace.h shim: on the host, "program memory" is ordinary memory.
#ifndef W2R_HIL_PGMSPACE_H
#define W2R_HIL_PGMSPACE_H

#include <stdint.h>
#include <string.h>

#define PROGMEM
#define PGM_P const char*
#define PSTR(s) (s)
#define F(s) (s)

static inline uint8_t pgm_read_byte(const void* p) { return *(const uint8_t*)p; }
static inline uint16_t pgm_read_word(const void* p) { uint16_t v; memcpy(&v, p, 2); return v; }
static inline uint32_t pgm_read_dword(const void* p) { uint32_t v; memcpy(&v, p, 4); return v; }
static inline float pgm_read_float(const void* p) { float v; memcpy(&v, p, 4); return v; }
static inline const void* pgm_read_ptr(const void* p) { const void* v; memcpy(&v, p, sizeof v); return v; }
#define pgm_read_byte_near(p) pgm_read_byte(p)
#define pgm_read_word_near(p) pgm_read_word(p)
#define memcpy_P memcpy
#define strlen_P strlen
#define strcmp_P strcmp

#endif
