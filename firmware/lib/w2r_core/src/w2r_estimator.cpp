#include "w2r_estimator.h"

#include <math.h>

#include "w2r_config.h"

namespace w2r {

namespace {
const float RAD_TO_DEG = 57.29577951308232f;
// Beyond this the arithmetic has gone wrong (inf/NaN from a bad parameter);
// restart from the accelerometer rather than loop forever in wrap180.
const float SANE_DEG = 1.0e5f;
}  // namespace

int32_t round_to_i32(float v) {
    if (v >= 2147483520.0f) return 2147483647L;
    if (v <= -2147483520.0f) return -2147483647L - 1;
    return (int32_t)(v >= 0 ? v + 0.5f : v - 0.5f);
}

Estimator::Estimator() : alpha_(cfg::EST_ALPHA) { reset(); }

void Estimator::reset() {
    theta_ = 0;
    omega_ = 0;
    turns_ = 0;
    valid_ = false;
}

void Estimator::set_tau(float tau_s) {
    // Same discretisation as codegen's EST_ALPHA: samples arrive every EST_DT_S.
    if (tau_s > 0) alpha_ = tau_s / (tau_s + cfg::EST_DT_S);
}

float Estimator::wrap180(float deg) {
    if (!(deg < SANE_DEG && deg > -SANE_DEG)) return 0;
    while (deg > 180.0f) deg -= 360.0f;
    while (deg <= -180.0f) deg += 360.0f;
    return deg;
}

float Estimator::accel_theta_deg(const ImuRaw& r) {
    // atan2 is scale-free, so raw LSB need no conversion to g.
    float fwd = (float)cfg::MOUNT_FWD_SIGN * (float)r.accel[cfg::MOUNT_FWD_AXIS];
    float up = (float)cfg::MOUNT_UP_SIGN * (float)r.accel[cfg::MOUNT_UP_AXIS];
    return atan2f(fwd, up) * RAD_TO_DEG;
}

float Estimator::gyro_rate_dps(const ImuRaw& r) {
    return (float)cfg::MOUNT_PITCH_SIGN * (float)r.gyro[cfg::MOUNT_PITCH_AXIS] * cfg::GYRO_DPS_PER_LSB;
}

void Estimator::update(const ImuRaw& raw) {
    float acc = accel_theta_deg(raw);
    omega_ = gyro_rate_dps(raw);
    if (!valid_) {
        // Start from the accelerometer: no settling transient at power-up.
        theta_ = wrap180(acc);
        valid_ = true;
        return;
    }
    // Predict with the gyro, then pull towards the accelerometer by the
    // *wrapped* disagreement, so -179 vs +179 is a 2 degree error, not 358.
    float pred = theta_ + omega_ * cfg::EST_DT_S;
    float err = wrap180(acc - pred);
    float next = pred + (1.0f - alpha_) * err;
    if (!(next < SANE_DEG && next > -SANE_DEG)) {
        reset();
        return;
    }
    // Count the wrap by where the small step lands, not by comparing the
    // wrapped values, so noise around 0 can never count a turn.
    float step = wrap180(next - theta_);
    float raw_next = theta_ + step;
    if (raw_next <= -180.0f) {
        if (turns_ < 32767) ++turns_;
    } else if (raw_next > 180.0f) {
        if (turns_ > -32767) --turns_;
    }
    theta_ = wrap180(raw_next);
}

int32_t Estimator::theta_cdeg() const {
    int32_t c = round_to_i32(theta_ * 100.0f);
    // -179.996 rounds to -18000, which the (-18000, 18000] convention spells +18000.
    return c <= -18000L ? c + 36000L : c;
}

int32_t Estimator::omega_cdps() const { return round_to_i32(omega_ * 100.0f); }

}  // namespace w2r
