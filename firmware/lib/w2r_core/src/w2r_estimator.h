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
// Float is fine here: this runs once per IMU sample (OUTER_HZ), not in the
// 1 kHz loop.
#ifndef W2R_ESTIMATOR_H
#define W2R_ESTIMATOR_H

#include <stdint.h>

#include "w2r_lsm6ds3.h"

namespace w2r {

class Estimator {
public:
    Estimator();

    void reset();
    // tau: filter time constant in seconds (the estimator.tau_s parameter).
    void set_tau(float tau_s);

    void update(const ImuRaw& raw);

    float theta_deg() const { return theta_; }
    float omega_dps() const { return omega_; }
    int16_t turns() const { return turns_; }
    bool valid() const { return valid_; }

    // Integer views used by the gait guards and telemetry; rounding here is
    // the one place the float estimate becomes the engine's integers.
    int32_t theta_cdeg() const;   // in (-18000, 18000]
    int32_t omega_cdps() const;

    static float accel_theta_deg(const ImuRaw& raw);
    static float gyro_rate_dps(const ImuRaw& raw);
    static float wrap180(float deg);

private:
    float alpha_;
    float theta_;
    float omega_;
    int16_t turns_;
    bool valid_;
};

int32_t round_to_i32(float v);

}  // namespace w2r

#endif
