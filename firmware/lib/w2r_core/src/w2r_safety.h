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
//          motion just under the clamp (same faults); or, once its target
//          has changed, the duty above cfg::MOTION_PWM summed until it
//          moves, MOTION_PWM for cfg::STALL_EFFORT_US worth (a dead
//          encoder the PID barely pushes against; same faults);
//   IMU:   absent at start-up -> FAULT_IMU_ABSENT; no sample for
//          cfg::IMU_TIMEOUT_US -> FAULT_IMU_TIMEOUT.
#ifndef W2R_SAFETY_H
#define W2R_SAFETY_H

#include <stdint.h>

#include "w2r_config.h"
#include "w2r_protocol.h"

namespace w2r {

// Compile-time helpers of Safety, at namespace scope so that the class's
// constants can use them (a static member function is not usable in the
// class's own initialisers) and the unit tests can pin them at their
// boundaries: gait.yaml's build takes one value of each, so a test through
// check_stall alone could not see a wrong rounding or a wrong shift of a
// spec with other times.
//
// A time in inner ticks, rounded to the nearest tick (a half rounds up).
constexpr uint32_t safety_ticks(uint32_t us) {
    return (us + cfg::INNER_PERIOD_US / 2) / cfg::INNER_PERIOD_US;
}
// The right shift that brings a no-motion budget (PWM steps x ticks) under
// 2^16; the spec's longest (10 s at 4 kHz at the friction level) needs 4.
constexpr uint8_t motion_shift(uint32_t budget) {
    return budget < 0x10000UL ? 0 : budget < 0x20000UL ? 1 : budget < 0x40000UL ? 2 : budget < 0x80000UL ? 3 : 4;
}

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

    // Inner-loop rate (twice per tick); out of line in w2r_safety.cpp (the
    // 328P proxy's flash). Called once per leg at every inner tick; true
    // when this call latched a stall fault.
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
    //
    // No motion (issue 27: a front encoder stuck while rolling read -0.3 deg
    // against a target of 0, so the PID's integral crept up for seconds to
    // 0.306, just under stall_effort, and the robot looped S1 <-> R1): once
    // the leg's target has changed since its encoder last moved, the duty
    // of every tick with |duty| at least cfg::MOTION_PWM (the least duty
    // that moves a free leg: validate.MIN_DRIVE) is summed until the
    // encoder moves; MOTION_PWM for cfg::STALL_EFFORT_US worth of it trips
    // the same stall fault, whatever the effort limit: 1 s at that duty,
    // 0.17 s at the 0.59 clamp (a stuck encoder's leg may get only the
    // target change's one saturated burst, 0.35 s of S2 and S3, and then
    // sit below the friction level for good). A free leg moves a count
    // within milliseconds at that duty. A leg holding a reached target
    // under load (its target unchanged since it last moved) never counts.
    // noinline: the real-target build's -flto inlined it into the inner
    // tick's leg loop, where it cost the tick about 400 cycles of spilled
    // loop pointers on the 4809 (as Pid::update did; w2r_pid.h).
    bool check_stall(uint8_t leg, int16_t duty, int16_t limit, int32_t counts, int32_t target)
        __attribute__((noinline));
#if defined(__AVR__) && !defined(__AVR_ATmega328P__)
    // The same, inlined where the leg is a constant (the real target's
    // written-out inner step, Controller::leg_step): watch_[leg] is then a
    // fixed address, which the out-of-line call recomputed (leg x 13) at
    // every member it touched (the 4809 simulation: see w2r_controller.cpp).
    __attribute__((always_inline)) bool check_stall_at(uint8_t leg, int16_t duty, int16_t limit, int32_t counts,
                                                        int32_t target) {
        return stall_step(leg, duty, limit, counts, target);
    }
#endif
    // The same with the target held where it was (the unit tests of the
    // saturation and effort watches on their own).
    bool check_stall(uint8_t leg, int16_t duty, int16_t limit, int32_t counts) {
        return check_stall(leg, duty, limit, counts, (int32_t)watch_[leg].ref_target);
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
    static const uint32_t STALL_TICKS_32 = safety_ticks(cfg::STALL_US);
    static const uint32_t EFFORT_TICKS_32 = safety_ticks(cfg::STALL_EFFORT_US);
    static_assert(STALL_TICKS_32 >= 1 && STALL_TICKS_32 < 0xFFFFu, "safety.stall_s in inner ticks must fit 16 bits");
    static_assert(EFFORT_TICKS_32 >= 1 && EFFORT_TICKS_32 < 0xFFFFu,
                  "safety.stall_effort_s in inner ticks must fit 16 bits");
    static const uint16_t STALL_TICKS = (uint16_t)STALL_TICKS_32;
    static const uint16_t EFFORT_TICKS = (uint16_t)EFFORT_TICKS_32;
    // The no-motion sum in 16 bits (32 cost the 328P proxy the bytes it did
    // not have): MOTION_PWM x EFFORT_TICKS is 26,000 at the default 1 s and
    // 1 kHz; the spec's longest (10 s at 4 kHz) is shifted down to fit, each
    // tick's duty with it (coarser there, never wrapping).
    static const uint32_t MOTION_BUDGET_32 = (uint32_t)cfg::MOTION_PWM * EFFORT_TICKS_32;
    static const uint8_t MOTION_SHIFT = motion_shift(MOTION_BUDGET_32);
    static_assert((MOTION_BUDGET_32 >> MOTION_SHIFT) < 0xFFFFUL, "the no-motion budget must fit 16 bits");
    static const uint16_t MOTION_BUDGET = (uint16_t)(MOTION_BUDGET_32 >> MOTION_SHIFT);

    struct Watch {
        bool on;                 // saturated at the previous check
        bool pushing;            // |duty| >= the effort threshold at the previous check
        uint16_t stalled_ticks;  // saturated ticks since the encoder last moved
        uint16_t push_ticks;     // ticks of the current push without motion
        uint16_t ref_counts;     // where the encoder last moved to (low 16 bits)
        uint16_t ref_target;     // the target at the last check (low 16 bits)
        bool asked;              // the target changed since the encoder last moved
        uint16_t idle_effort;    // PWM steps (>> MOTION_SHIFT) of the ticks at least MOTION_PWM since then, while asked
    };
    Watch watch_[cfg::LEG_COUNT];
    uint8_t fault_;

    // check_stall's body (one copy: the out-of-line call and check_stall_at).
    __attribute__((always_inline)) bool stall_step(uint8_t leg, int16_t duty, int16_t limit, int32_t counts,
                                                    int32_t target) {
        Watch& w = watch_[leg];
        const uint16_t t16 = (uint16_t)target;
        if (t16 != w.ref_target) {
            w.ref_target = t16;
            w.asked = true;
        }
        // A zero limit (a parameter set to 0) is "motor off", never saturation.
        // Ticks below the motion threshold (most of them) stop here: motion
        // since the last reset still shows at the next pushing tick as
        // counts != ref.
        // |duty| once (both signs compared as one: the 328P's flash)
        const uint16_t mag = (uint16_t)(duty < 0 ? -duty : duty);
        const uint16_t lim = (uint16_t)limit;
        if (limit <= 0 || mag < (lim < (uint16_t)cfg::MOTION_PWM ? lim : (uint16_t)cfg::MOTION_PWM)) {
            w.on = false;
            w.pushing = false;
            return false;
        }
        const bool push = mag >= (lim < (uint16_t)cfg::STALL_EFFORT_PWM ? lim : (uint16_t)cfg::STALL_EFFORT_PWM);
        const bool sat = mag >= lim;
        // 16 bits of the count: a leg's travel is a few thousand counts, so
        // the difference since the last motion never wraps.
        const uint16_t c16 = (uint16_t)counts;
        const int16_t moved = (int16_t)(uint16_t)(c16 - w.ref_counts);
        if (moved > STALL_JITTER_COUNTS || moved < -STALL_JITTER_COUNTS) {
            w.ref_counts = c16;
            w.stalled_ticks = 0;
            w.push_ticks = 0;
            w.idle_effort = 0;
            w.asked = false;
            w.on = sat;
            w.pushing = push;
            return false;
        }
        bool stalled = false;
        if (w.asked) {
            w.idle_effort += (uint16_t)(mag >> MOTION_SHIFT);
            if (w.idle_effort >= MOTION_BUDGET) {
                w.idle_effort = MOTION_BUDGET;  // held: the fault latches once, the sum must not wrap
                stalled = true;
            }
        }
        if (!push) {
            w.on = false;
            w.pushing = false;
        } else {
            // Ticks of this push so far (the first pushing tick starts it at 0).
            if (!w.pushing) {
                w.pushing = true;
                w.push_ticks = 0;
            } else if (++w.push_ticks >= EFFORT_TICKS) {
                w.push_ticks = EFFORT_TICKS;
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
        }
        if (!stalled) return false;
        return trip(leg == cfg::LEG_FRONT ? proto::FAULT_STALL_FRONT : proto::FAULT_STALL_REAR);
    }
};

}  // namespace w2r

#endif
