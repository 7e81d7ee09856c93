// Conversions between the firmware's native units that more than one
// module needs, with the same rounding everywhere (the host and the HIL
// reproduce these formulas exactly).
#ifndef W2R_UNITS_H
#define W2R_UNITS_H

#include <stdint.h>

namespace w2r {

// 16x16->32 products: a few MULs in a small libgcc routine on AVR, where
// a 32x32 product (__mulsi3) costs twice that and ties up twice the
// registers. Signed x signed, signed x unsigned, unsigned x unsigned.
// Out of line (w2r_units.cpp) on purpose: inlined, gcc folds an operand
// like (int16_t)(x >> 16) back into the 32-bit x >> 16 and then calls the
// 32x32 multiply after all; a call boundary keeps the operands 16-bit.
int32_t mul_ss(int16_t a, int16_t b);
int32_t mul_su(int16_t a, uint16_t b);
uint32_t mul_uu(uint16_t a, uint16_t b);

inline int32_t clamp_i32(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : v > hi ? hi : v; }

inline int16_t sat_i16(int32_t v) { return (int16_t)clamp_i32(v, -32768L, 32767L); }

// centidegrees = floor(counts * cdeg_per_count_q16 / 65536), counts first
// clamped to +-32767. Split into high and low halves of the Q16 factor so
// the product never overflows int32 (and needs no 64-bit multiply on AVR).
// Both products are 16x16 (the high half of an int32 always fits int16).
inline int32_t counts_to_cdeg(int32_t counts, int32_t cdeg_per_count_q16) {
    int16_t c = (int16_t)clamp_i32(counts, -32767L, 32767L);
    int16_t hi = (int16_t)(cdeg_per_count_q16 >> 16);
    uint16_t lo = (uint16_t)(cdeg_per_count_q16 & 0xFFFFL);
    return mul_ss(c, hi) + (mul_su(c, lo) >> 16);
}

}  // namespace w2r

#endif
