#include "w2r_units.h"

namespace w2r {

int32_t mul_ss(int16_t a, int16_t b) { return (int32_t)a * (int32_t)b; }
int32_t mul_su(int16_t a, uint16_t b) { return (int32_t)a * (int32_t)b; }
uint32_t mul_uu(uint16_t a, uint16_t b) { return (uint32_t)a * (uint32_t)b; }

}  // namespace w2r
