// Leg position PID for the 1 kHz inner loop, in integers only: the AVR has
// no FPU and a float PID for two legs would cost a large share of each
// tick. Error is in encoder counts, output in signed PWM steps.
//
// The physical gains of the spec (duty per degree, per degree-second, per
// degree/second) are converted once, in configure(), with the leg's
// counts_per_deg, PWM_MAX and the inner period:
//   kp: Q12 PWM per count
//   ki: Q20 PWM per count per tick (the integral accumulates PWM, Q20)
//   kd: Q12 PWM per (count per tick)
// Behaviour:
//   - derivative on measurement: a target step does not kick the output;
//   - the integral is clamped to integral_limit, and does not integrate
//     while the output saturates in the direction of the error;
//   - output clamped to min(output_limit, cfg::DUTY_LIMIT_PWM);
//   - bumpless: a target change keeps the integral and the derivative
//     memory; a gain change moves the integral by the change in the
//     proportional term, so the output does not jump;
//   - targets are clamped to the leg's mechanical range.
// The integral gain is per nominal tick: a late tick integrates one tick's
// worth (overruns are counted by the scheduler, not compensated).
//
// Cost: update() runs twice per inner tick, so its arithmetic is sized for
// the 8-bit AVR: the error and the derivative fit int16 (they are capped
// far inside that), each gain product is one or two 16x16->32 multiplies
// instead of libgcc's 32x32 one, and saturation is decided before rounding
// so a saturated leg pays no shift. The results are bit for bit those of
// the plain int32 formulation (firmware/test/test_pid.cpp checks it).
#ifndef W2R_PID_H
#define W2R_PID_H

#include <stdint.h>

#include "w2r_config.h"

namespace w2r {

class Pid {
public:
    Pid();

    void configure(const cfg::PidCfg& g, const cfg::LegCfg& leg);
    // Forget the integral and the derivative memory (after a fault, or when
    // the motor was off and the loop must start fresh).
    void reset();

    int16_t update(int32_t target_counts, int32_t measured_counts);

    int32_t clamp_target(int32_t target_counts) const;
    int16_t output_limit() const { return out_lim_; }
    int16_t last_output() const { return out_; }
    int32_t integral_q20() const { return i_q20_; }

    // Native gains, exposed for tests and the parameter readback.
    int32_t kp_q12() const { return kp_q12_; }
    int32_t ki_q20() const { return ki_q20_; }
    int32_t kd_q12() const { return kd_q12_; }

private:
    int32_t kp_q12_, ki_q20_, kd_q12_;
    int32_t i_q20_, i_lim_q20_;
    int32_t min_counts_, max_counts_;
    int32_t prev_meas_;
    // The output limit in Q12 (anti-windup test), and the same less half a
    // PWM step: update() decides saturation on the unrounded sum and only
    // rounds when the output is inside the limits.
    int32_t lim_q12_, sat_q12_;
    int16_t e_cap_p_, e_cap_i_, d_cap_;  // keep every product inside int32
    int16_t last_err_;
    int16_t out_lim_;
    int16_t out_;
    bool primed_;
};

}  // namespace w2r

#endif
