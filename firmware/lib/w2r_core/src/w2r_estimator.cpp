#include "w2r_estimator.h"

#include <string.h>

#include "w2r_config.h"
#include "w2r_units.h"

namespace w2r {

namespace {
const int32_t HALF_TURN = 180L * 65536L;  // Q16 degrees
const int32_t FULL_TURN = 360L * 65536L;
const int32_t QUARTER_TURN = 90L * 65536L;

int32_t wrap_q16(int32_t v) {
    while (v > HALF_TURN) v -= FULL_TURN;
    while (v <= -HALF_TURN) v += FULL_TURN;
    return v;
}

// Round half away from zero of v / 2^shift for shift 8 or 16: the shifts
// by whole bytes are free on AVR.
inline int32_t round_shift16(int32_t v) { return v < 0 ? -((-v + 32768L) >> 16) : (v + 32768L) >> 16; }
inline int32_t round_shift8(int32_t v) { return v < 0 ? -((-v + 128L) >> 8) : (v + 128L) >> 8; }

// floor(num * 2^16 / den) for 0 <= num < den: 16 steps of restoring
// division in 16 bits (libgcc's 32-bit division is ~600 cycles).
// One step of the long division, written out twice per loop pass: half the
// loop's counting and branching on the AVR (every IMU sample runs 16 steps).
#define W2R_RATIO_STEP                 \
    r = (uint16_t)(r << 1);            \
    q = (uint16_t)(q << 1);            \
    if (r >= den) {                    \
        r = (uint16_t)(r - den);       \
        q |= 1;                        \
    }
uint16_t ratio_q16(uint16_t num, uint16_t den) {
    uint16_t r = num, q = 0;  // r < den <= 32768, so r << 1 fits
    for (uint8_t i = 0; i < 8; ++i) {
        W2R_RATIO_STEP
        W2R_RATIO_STEP
    }
    return q;
}
#undef W2R_RATIO_STEP

// atan(t) in Q16 degrees for t in Q16 [0, 1): t * P(t^2), P a degree-4
// polynomial (least-max-error fit of atan(t)/t in degrees) with Q9
// coefficients; within 0.004 degree of atan over [0, 1]. Every product is
// 16x16 and every rescale a shift by whole bytes (AVR shifts one bit per
// instruction, so a >> 15 is a 15-step loop).
int32_t atan_q16(uint16_t t) {
    static const int16_t C0 = 29332, C1 = -9690, C2 = 5285, C3 = -2498, C4 = 611;
    uint16_t z = (uint16_t)((mul_uu(t, t) + 32768UL) >> 16);
    int16_t acc = C4;
    acc = (int16_t)(C3 + ((mul_su(acc, z) + 32768L) >> 16));
    acc = (int16_t)(C2 + ((mul_su(acc, z) + 32768L) >> 16));
    acc = (int16_t)(C1 + ((mul_su(acc, z) + 32768L) >> 16));
    acc = (int16_t)(C0 + ((mul_su(acc, z) + 32768L) >> 16));
    // Q16 * Q9 = Q25 -> Q16, rounded
    int32_t q = mul_su(acc, t) >> 8;
    return (q + 1) >> 1;
}

// dt in units of 2^DT_SHIFT us so that two nominal periods fit 16 bits
// (shift 0 from 52 Hz up, 1 at 26 Hz, 2 at 12.5 Hz).
const uint8_t DT_SHIFT = cfg::OUTER_PERIOD_US * 2UL < 65536UL ? 0 : cfg::OUTER_PERIOD_US < 65536UL ? 1 : 2;
const uint32_t DT_MAX_US = cfg::OUTER_PERIOD_US * 2UL;

// Q16 degrees per LSB per dt unit, in Q32 (under 2^27 for any LSM6DS3 scale).
uint32_t rate_q32() {
    return (uint32_t)round_to_i32(cfg::GYRO_DPS_PER_LSB * 1e-6f * (float)(1UL << DT_SHIFT) * 281474976710656.0f);
}

uint32_t beta_q24(float beta) {
    if (!(beta > 0)) return 0;
    if (beta >= 1.0f) return 1UL << 24;
    return (uint32_t)round_to_i32(beta * 16777216.0f);
}
}  // namespace

int32_t round_to_i32(float v) {
    // |v| < 2^30 (the float's bits below 0x4E800000): no saturation test,
    // which costs two libgcc float compares on AVR. Same result as below.
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    if ((bits & 0x7FFFFFFFUL) < 0x4E800000UL) return (int32_t)((bits >> 31) ? v - 0.5f : v + 0.5f);
    if (v >= 2147483520.0f) return 2147483647L;
    if (v <= -2147483520.0f) return -2147483647L - 1;
    return (int32_t)(v >= 0 ? v + 0.5f : v - 0.5f);  // NaN lands here, as it always did
}

// Rates in the estimator's units from the generated float constants, once
// (the AVR pays for float only here and in set_tau):
//   cdps_q8_: omega in cdps * 256 per LSB (exact for the datasheet's
//             sensitivities, 4.375 .. 70 mdps/LSB);
//   rate_hi_, rate_lo_: Q16 degrees per LSB per dt unit, in Q32, as 16-bit
//             halves (the high half is 150 for the default spec, < 1300
//             for any LSM6DS3 scale and rate).
Estimator::Estimator()
    : cdps_q8_((int16_t)round_to_i32(cfg::GYRO_DPS_PER_LSB * 100.0f * 256.0f)),
      rate_hi_((uint16_t)(rate_q32() >> 16)),
      rate_lo_((uint16_t)(rate_q32() & 0xFFFF)),
      nominal_step_((uint32_t)round_to_i32(cfg::GYRO_DPS_PER_LSB * cfg::EST_DT_S * 65536.0f * 65536.0f)),
      beta_q24_(beta_q24(1.0f - cfg::EST_ALPHA)) {
    reset();
}

void Estimator::reset() {
    theta_q16_ = 0;
    theta_cdeg_ = 0;
    omega_cdps_ = 0;
    gyro_lsb_ = 0;
    turns_ = 0;
    valid_ = false;
}

void Estimator::set_tau(float tau_s) {
    // Same discretisation as codegen's EST_ALPHA = tau / (tau + dt): samples
    // arrive every EST_DT_S; 1 - alpha = dt / (tau + dt).
    if (tau_s > 0) beta_q24_ = beta_q24(cfg::EST_DT_S / (tau_s + cfg::EST_DT_S));
}

float Estimator::omega_dps() const {
    return (float)((int32_t)cfg::MOUNT_PITCH_SIGN * gyro_lsb_) * cfg::GYRO_DPS_PER_LSB;
}

// Exactly: cdps_q8_ = C is the sensitivity x 25600 (an integer for the
// datasheet's), so the rate is g * C / 2560 deci-dps. One 16x16 product,
// then / 512 as a shift and / 5 as a multiply by 52429 / 2^18 (exact below
// 2^16; x < 2^17 here, and 65536 + xl = 5 * 13107 + 1 + xl). The float
// formula it replaces, (float)g * sensitivity * 10, cost ~550 cycles per
// telemetry frame on the AVR and rounded exact halves either way.
int16_t Estimator::omega_ddps() const {
    const int16_t g = gyro_lsb_;
    const uint16_t mag = (uint16_t)(g < 0 ? -(int32_t)g : g);
    const uint32_t x = (mul_uu(mag, (uint16_t)cdps_q8_) + 1280UL) >> 9;  // |g| * C <= 32768 * 1792 < 2^26
    const uint16_t xl = (uint16_t)x;
    uint16_t q = (uint16_t)(mul_uu(xl, 52429u) >> 18);
    if (x >> 16) {
        if ((uint16_t)(xl - 5u * q) == 4u) ++q;
        q = (uint16_t)(q + 13107u);
    }
    const bool neg = (g < 0) != (cfg::MOUNT_PITCH_SIGN < 0);
    return neg ? (int16_t)-(int16_t)q : (int16_t)q;
}

int32_t Estimator::atan2_q16(int32_t y, int32_t x) {
    uint16_t ax = (uint16_t)(x < 0 ? -x : x);  // |int16| <= 32768 fits
    uint16_t ay = (uint16_t)(y < 0 ? -y : y);
    if (ax == 0 && ay == 0) return 0;
    int32_t a;
    if (ay == ax) {
        a = QUARTER_TURN / 2;
    } else if (ay > ax) {
        a = QUARTER_TURN - atan_q16(ratio_q16(ax, ay));
    } else {
        a = atan_q16(ratio_q16(ay, ax));
    }
    if (x < 0) a = HALF_TURN - a;
    return y < 0 ? -a : a;
}

int32_t Estimator::accel_theta_q16(const ImuRaw& r) {
    // atan2 is scale-free, so raw LSB need no conversion to g.
    int32_t fwd = (int32_t)cfg::MOUNT_FWD_SIGN * r.accel[cfg::MOUNT_FWD_AXIS];
    int32_t up = (int32_t)cfg::MOUNT_UP_SIGN * r.accel[cfg::MOUNT_UP_AXIS];
    return atan2_q16(fwd, up);
}

// rate_q32 * dt (Q16 degrees per LSB, in Q16): rate_q32 is under 2^27 and
// dt under 2^16, so the product is taken as (hi * dt) + (lo * dt) / 2^16 in
// 16x16 products, under 2^27.
uint32_t Estimator::step_q32(uint32_t dt_us) const {
    uint16_t u = (uint16_t)((dt_us > DT_MAX_US ? DT_MAX_US : dt_us) >> DT_SHIFT);
    return mul_uu(rate_hi_, u) + ((mul_uu(rate_lo_, u) + 32768UL) >> 16);
}

void Estimator::update_step(const ImuRaw& raw, uint32_t step) {
    int32_t acc = accel_theta_q16(raw);
    int16_t g = raw.gyro[cfg::MOUNT_PITCH_AXIS];
    gyro_lsb_ = g;
    // omega in cdps, rounded half away from zero (symmetric, so the sign
    // can be applied last).
    int32_t oc = round_shift8(mul_ss(g, cdps_q8_));
    omega_cdps_ = cfg::MOUNT_PITCH_SIGN < 0 ? -oc : oc;

    if (!valid_) {
        // Start from the accelerometer: no settling transient at power-up.
        theta_q16_ = acc;
        valid_ = true;
    } else {
        // Predict with the gyro: g * step / 2^16 as two 16x16 products
        // (g * step would need 43 bits), rounded: with a long tau a
        // truncation bias would add up over thousands of samples.
        int32_t d = mul_ss(g, (int16_t)(step >> 16)) + ((mul_su(g, (uint16_t)(step & 0xFFFF)) + 32768L) >> 16);
        int32_t pred = theta_q16_ + (cfg::MOUNT_PITCH_SIGN < 0 ? -d : d);
        // Pull towards the accelerometer by the *wrapped* disagreement, so
        // -179 vs +179 is a 2 degree error, not 358: err * beta / 2^24 from
        // 16-bit halves (|err| < 2^24, beta <= 2^24).
        int32_t err = wrap_q16(acc - pred);
        int16_t eh = (int16_t)(err >> 16);
        uint16_t el = (uint16_t)(err & 0xFFFF);
        int16_t bh = (int16_t)(beta_q24_ >> 16);
        uint16_t bl = (uint16_t)(beta_q24_ & 0xFFFF);
        int32_t mid = mul_su(eh, bl) + mul_su(bh, el) + (int32_t)(mul_uu(el, bl) >> 16);
        int32_t next = pred + mul_ss(eh, bh) * (int32_t)256 + ((mid + 128L) >> 8);
        // Count the wrap by where the small step lands, not by comparing the
        // wrapped values, so noise around 0 can never count a turn.
        int32_t raw_next = theta_q16_ + wrap_q16(next - theta_q16_);
        if (raw_next <= -HALF_TURN) {
            if (turns_ < 32767) ++turns_;
        } else if (raw_next > HALF_TURN) {
            if (turns_ > -32767) --turns_;
        }
        theta_q16_ = wrap_q16(raw_next);
    }
    // theta_q16 * 100 / 2^16, rounded half away, from 16-bit halves.
    int32_t m = theta_q16_ < 0 ? -theta_q16_ : theta_q16_;
    int32_t c = mul_ss((int16_t)(m >> 16), 100) + (int32_t)((mul_uu((uint16_t)m, 100) + 32768UL) >> 16);
    if (theta_q16_ < 0) c = -c;
    // -179.996 rounds to -18000, which the (-18000, 18000] convention spells +18000.
    theta_cdeg_ = c <= -18000L ? c + 36000L : c;
}

}  // namespace w2r
