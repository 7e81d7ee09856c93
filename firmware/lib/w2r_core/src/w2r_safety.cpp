#include "w2r_safety.h"

namespace w2r {

bool Safety::trip(uint8_t f) {
    if (faulted() || f == proto::FAULT_NONE) return false;
    fault_ = f;
    return true;
}

void Safety::clear() {
    fault_ = proto::FAULT_NONE;
    for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) watch_[i].on = false;
}

bool Safety::check_stall(uint8_t leg, uint32_t now_us, int16_t duty, int16_t limit, int32_t counts) {
    Watch& w = watch_[leg];
    int16_t mag = duty < 0 ? (int16_t)-duty : duty;
    // A zero limit (a parameter set to 0) is "motor off", never saturation.
    if (limit <= 0 || mag < limit) {
        w.on = false;
        return false;
    }
    int32_t moved = counts - w.ref_counts;
    if (!w.on || moved > STALL_JITTER_COUNTS || moved < -STALL_JITTER_COUNTS) {
        w.on = true;
        w.since_us = now_us;
        w.ref_counts = counts;
        return false;
    }
    if (now_us - w.since_us < cfg::STALL_US) return false;
    return trip(leg == cfg::LEG_FRONT ? proto::FAULT_STALL_FRONT : proto::FAULT_STALL_REAR);
}

bool Safety::check_imu(uint32_t now_us, uint32_t last_sample_us) {
    if (now_us - last_sample_us <= cfg::IMU_TIMEOUT_US) return false;
    return trip(proto::FAULT_IMU_TIMEOUT);
}

}  // namespace w2r
