// Body angle theta_G (paper Section IV.B): the accelerometer's tilt
// atan2(a_forward, a_up) fused with the gyroscope's pitch rate by a
// complementary filter, so an impact's acceleration spike cannot flip the
// event controller while a slow drift of the gyro is still corrected.
//
// Signs follow the paper: 0 = upright, rolling forward makes theta_G
// decrease, omega_G > 0 is nose-up (rolling back). theta_G is wrapped to
// (-180, 180]; turns counts completed *forward* rolls (it increments each
// time theta_G wraps from -180 to +180 and decrements on the way back), so
// the unwrapped angle is theta_G - 360 * turns.
//
// Fixed point, not float: the AVR has no FPU, and at OUTER_HZ the float
// version (atan2f alone is ~3100 cycles, every add, multiply or compare
// a libgcc call of 70-170) was the largest item of the CPU budget. The
// angle is kept in Q16 degrees (1/65536 degree), so wrapping and the turn
// count are integer compares; the tilt comes from an integer atan2 (a
// rounded division and a degree-9 polynomial, within 0.006 degree of the
// exact angle); rates and gains are integer constants derived once from
// the generated float constants. The integer views used by the gait guards
// and telemetry are computed once per sample.
#ifndef W2R_ESTIMATOR_H
#define W2R_ESTIMATOR_H

#include <stdint.h>

#include "w2r_config.h"
#include "w2r_lsm6ds3.h"

namespace w2r {

class Estimator {
public:
    Estimator();

    void reset();
    // tau: filter time constant in seconds (the estimator.tau_s parameter).
    void set_tau(float tau_s);

    // One sample; dt_us is the measured time since the previous one
    // (micros() at data-ready). The gyro is integrated over it, not over
    // the nominal 1 / ODR: the chip's ODR clock is its own oscillator, not
    // the MCU's, and a sample the loop picked up late is a longer step.
    // dt_us is capped at two nominal periods (a gap after a time-out is not
    // a rotation at the last rate; the accelerometer pull corrects the
    // rest). The accelerometer's share per sample stays the nominal one.
    void update(const ImuRaw& raw, uint32_t dt_us) { update_step(raw, step_q32(dt_us)); }
    // At exactly the nominal 1 / ODR (tests, references).
    void update(const ImuRaw& raw) { update_step(raw, nominal_step_); }
    // Q16 degrees per LSB for a sample dt_us long, in Q16.
    uint32_t step_q32(uint32_t dt_us) const;

    float theta_deg() const { return (float)theta_q16_ * (1.0f / 65536.0f); }  // exact
    float omega_dps() const;
    int16_t turns() const { return turns_; }
    bool valid() const { return valid_; }

    // Integer views used by the gait guards and telemetry: the one place
    // the estimate becomes the engine's integers, rounded half away from
    // zero.
    int32_t theta_cdeg() const { return theta_cdeg_; }  // in (-18000, 18000]
    int32_t omega_cdps() const { return omega_cdps_; }
    // The rate in 0.1 deg/s (telemetry), rounded half away from zero.
    int16_t omega_ddps() const;
    int32_t theta_q16() const { return theta_q16_; }

    // The accelerometer's tilt through the spec's mounting, Q16 degrees in
    // (-180, 180]; atan2 of two integers (atan2(0, 0) = 0).
    static int32_t accel_theta_q16(const ImuRaw& raw);
    static int32_t atan2_q16(int32_t y, int32_t x);

private:
    void update_step(const ImuRaw& raw, uint32_t step_q32);

    int32_t theta_q16_;
    int32_t theta_cdeg_;
    int32_t omega_cdps_;
    int16_t gyro_lsb_;   // pitch rate as read, before the mounting sign
    int16_t cdps_q8_;
    // Q16 degrees per LSB per dt unit (2^DT_SHIFT us), in Q32, as 16-bit
    // halves: the step of one sample is this times its dt.
    uint16_t rate_hi_;
    uint16_t rate_lo_;
    uint32_t nominal_step_;  // step_q32 of exactly 1 / ODR
    uint32_t beta_q24_;  // 1 - alpha: the accelerometer's share per sample
    int16_t turns_;
    bool valid_;
};

int32_t round_to_i32(float v);

}  // namespace w2r

#endif
