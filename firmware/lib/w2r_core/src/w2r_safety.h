// Safety supervisor: decides when the motors must stop. It only detects and
// latches; the controller acts on a trip (zero duty, driver standby, gait to
// STOP_STATE). The first fault is kept until the host clears it, so the
// cause a user sees in telemetry is the one that stopped the robot.
//
//   stall: |duty| at the output limit for a total of cfg::STALL_US while
//          the encoder has not moved (a leg against an obstacle, a dead
//          encoder, a disconnected motor) -> FAULT_STALL_FRONT / _REAR;
//          or |duty| at least cfg::STALL_EFFORT_PWM without a pause for
//          cfg::STALL_EFFORT_US while it has not moved: effort with no
//          motion just under the clamp (same faults);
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
    static const int16_t STALL_JITTER_COUNTS = 1;

    Safety() : fault_(proto::FAULT_NONE) { clear(); }

    uint8_t fault() const { return fault_; }
    bool faulted() const { return fault_ != proto::FAULT_NONE; }
    // Latch f unless a fault is already latched; true if f is now latched.
    bool trip(uint8_t f);
    void clear();

    // Inner-loop rate (twice per tick), hence inline. Called once per leg at
    // every inner tick; true when this call latched a stall fault.
    //
    // Saturated time is summed until the encoder moves, not reset when the
    // duty drops: a dead encoder on a leg that saturates only briefly per
    // cycle (the rear leg opens for ~0.4 s in S3, less than cfg::STALL_US,
    // then reads "at target" when the gait closes it again) must still trip.
    //
    // Time is counted in inner ticks (16-bit counters: the watch was the
    // dearest part of the tick after the PIDs with 32-bit microsecond
    // stamps): STALL_TICKS / EFFORT_TICKS are cfg::STALL_US /
    // cfg::STALL_EFFORT_US at the nominal period, and a late tick counts
    // once, as the PID's integral does (the scheduler counts the overrun).
    bool check_stall(uint8_t leg, int16_t duty, int16_t limit, int32_t counts) {
        Watch& w = watch_[leg];
        // A zero limit (a parameter set to 0) is "motor off", never saturation.
        // Ticks below the effort threshold (most of them) stop here: motion
        // since the last reset still shows at the next pushing tick as
        // counts != ref.
        const int16_t effort = limit < cfg::STALL_EFFORT_PWM ? limit : cfg::STALL_EFFORT_PWM;
        if (limit <= 0 || (duty < effort && duty > -effort)) {
            w.on = false;
            w.pushing = false;
            return false;
        }
        const bool sat = duty >= limit || duty <= -limit;
        // 16 bits of the count: a leg's travel is a few thousand counts, so
        // the difference since the last motion never wraps.
        const uint16_t c16 = (uint16_t)counts;
        const int16_t moved = (int16_t)(uint16_t)(c16 - w.ref_counts);
        if (moved > STALL_JITTER_COUNTS || moved < -STALL_JITTER_COUNTS) {
            w.ref_counts = c16;
            w.stalled_ticks = 0;
            w.push_ticks = 0;
            w.on = sat;
            w.pushing = true;
            return false;
        }
        // Ticks of this push so far (the first pushing tick starts it at 0).
        bool stalled = false;
        if (!w.pushing) {
            w.pushing = true;
            w.push_ticks = 0;
        } else if (++w.push_ticks >= EFFORT_TICKS) {
            w.push_ticks = EFFORT_TICKS;  // held: the fault latches once, the count must not wrap
            stalled = true;
        }
        if (sat) {
            if (w.on && ++w.stalled_ticks >= STALL_TICKS) {
                w.stalled_ticks = STALL_TICKS;
                stalled = true;
            }
            w.on = true;
        } else {
            w.on = false;
        }
        if (!stalled) return false;
        return trip(leg == cfg::LEG_FRONT ? proto::FAULT_STALL_FRONT : proto::FAULT_STALL_REAR);
    }
    // True when this call latched the IMU time-out; allowance_us extends it
    // (the chip's turn-on before its first sample).
    bool check_imu(uint32_t now_us, uint32_t last_sample_us, uint32_t allowance_us = 0) {
        if (now_us - last_sample_us <= cfg::IMU_TIMEOUT_US + allowance_us) return false;
        return trip(proto::FAULT_IMU_TIMEOUT);
    }

private:
    // The spec's limits (safety.stall_s, stall_effort_s <= 10 s, inner_hz
    // <= 4 kHz) in inner ticks: at most 40,000, so 16 bits hold them.
    static const uint32_t STALL_TICKS_32 = (cfg::STALL_US + cfg::INNER_PERIOD_US / 2) / cfg::INNER_PERIOD_US;
    static const uint32_t EFFORT_TICKS_32 = (cfg::STALL_EFFORT_US + cfg::INNER_PERIOD_US / 2) / cfg::INNER_PERIOD_US;
    static_assert(STALL_TICKS_32 >= 1 && STALL_TICKS_32 < 0xFFFFu, "safety.stall_s in inner ticks must fit 16 bits");
    static_assert(EFFORT_TICKS_32 >= 1 && EFFORT_TICKS_32 < 0xFFFFu,
                  "safety.stall_effort_s in inner ticks must fit 16 bits");
    static const uint16_t STALL_TICKS = (uint16_t)STALL_TICKS_32;
    static const uint16_t EFFORT_TICKS = (uint16_t)EFFORT_TICKS_32;

    struct Watch {
        bool on;                 // saturated at the previous check
        bool pushing;            // |duty| >= the effort threshold at the previous check
        uint16_t stalled_ticks;  // saturated ticks since the encoder last moved
        uint16_t push_ticks;     // ticks of the current push without motion
        uint16_t ref_counts;     // where the encoder last moved to (low 16 bits)
    };
    Watch watch_[cfg::LEG_COUNT];
    uint8_t fault_;
};

}  // namespace w2r

#endif
