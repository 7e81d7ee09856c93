// Safety supervisor: decides when the motors must stop. It only detects and
// latches; the controller acts on a trip (zero duty, driver standby, gait to
// STOP_STATE). The first fault is kept until the host clears it, so the
// cause a user sees in telemetry is the one that stopped the robot.
//
//   stall: |duty| at the output limit while the encoder has not moved for
//          cfg::STALL_US (a leg against an obstacle, a dead encoder, a
//          disconnected motor) -> FAULT_STALL_FRONT / FAULT_STALL_REAR;
//   IMU:   absent at start-up -> FAULT_IMU_ABSENT; no sample for
//          cfg::IMU_TIMEOUT_US -> FAULT_IMU_TIMEOUT.
#ifndef W2R_SAFETY_H
#define W2R_SAFETY_H

#include <stdint.h>

#include "w2r_config.h"
#include "w2r_protocol.h"

namespace w2r {

class Safety {
public:
    // An encoder dithering on one edge of a stalled gear is not motion.
    static const int32_t STALL_JITTER_COUNTS = 1;

    Safety() : fault_(proto::FAULT_NONE) { clear(); }

    uint8_t fault() const { return fault_; }
    bool faulted() const { return fault_ != proto::FAULT_NONE; }
    // Latch f unless a fault is already latched; true if f is now latched.
    bool trip(uint8_t f);
    void clear();

    // Inner-loop rate (twice per tick), hence inline. True when this call
    // latched a stall fault.
    bool check_stall(uint8_t leg, uint32_t now_us, int16_t duty, int16_t limit, int32_t counts) {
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
    // True when this call latched the IMU time-out.
    bool check_imu(uint32_t now_us, uint32_t last_sample_us) {
        if (now_us - last_sample_us <= cfg::IMU_TIMEOUT_US) return false;
        return trip(proto::FAULT_IMU_TIMEOUT);
    }

private:
    struct Watch {
        bool on;
        uint32_t since_us;
        int32_t ref_counts;
    };
    Watch watch_[cfg::LEG_COUNT];
    uint8_t fault_;
};

}  // namespace w2r

#endif
