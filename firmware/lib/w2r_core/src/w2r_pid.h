// Leg position PID for the 1 kHz inner loop, in integers only: the AVR has
// no FPU and a float PID for two legs would cost a large share of each
// tick. Error is in encoder counts, output in signed PWM steps.
//
// The physical gains of the spec (duty per degree, per degree-second, per
// degree/second) are converted once, in configure(), with the leg's
// counts_per_deg, PWM_MAX and the inner period:
//   kp: Q12 PWM per count
//   ki: Q20 PWM per count per tick (the integral accumulates PWM, Q20)
//   kd: Q12 PWM per (count per derivative window)
// Behaviour:
//   - derivative on measurement: a target step does not kick the output;
//   - the measured rate is the difference over the leg's derivative window
//     (LegCfg.d_window_ticks, from the spec's pid.<leg>.d_window_s): the
//     spec's kd = 0.0055 duty per deg/s is ~51 PWM steps per encoder count
//     per 1 ms tick, so a one-tick difference turns every count of a
//     creeping leg into a 51-step spike (chatter); over N ticks a count
//     moves the output by kd / N, for N ticks. A box filter of the per-tick
//     differences: one add and one subtract per tick, no multiply;
//   - the integral is clamped to integral_limit, and does not integrate
//     while the output saturates in the direction of the error;
//   - output clamped to min(output_limit, cfg::DUTY_LIMIT_PWM);
//   - bumpless: a target change keeps the integral and the derivative
//     memory; a gain change moves the integral by the change in the
//     proportional term, so the output does not jump;
//   - targets come in the leg's mechanical range: GaitEngine::set_target
//     clamps each when it is set (a state entry), so update() does not pay
//     two int32 compares and eight loads for it every tick;
//   - deadband (pid.<leg>.deadband_deg, in counts from configure(); 0 =
//     off): while |error| <= the band the output is 0, the driver's idle
//     (brake by default), and the integral is held, neither grown nor
//     cleared. Held, because it is what the leg needed against its load
//     when it entered the band: leaving the band the output starts where it
//     was instead of from the P term alone, so a loaded leg does not sag a
//     full band's worth further while the integral rebuilds, and a band
//     entered and left many times per revolution does not pump the
//     integral's windup/rebuild cycle. The derivative window keeps
//     counting inside the band, so the rate is current when the leg
//     leaves it. One unsigned compare per update decides it, and a band
//     of 0 never matches, so a spec without a band runs as before.
// The integral gain is per nominal tick: a late tick integrates one tick's
// worth (overruns are counted by the scheduler, not compensated).
//
// Cost: update() runs twice per inner tick, so its arithmetic is sized for
// the 8-bit AVR: the error and the derivative fit int16 (they are capped
// far inside that); each gain is split into 16-bit halves once, in
// configure(), so a gain product is one 16x16->32 multiply plus, for a gain
// >= 2^16, an inline 16x16->16 one, instead of libgcc's 32x32; the
// anti-windup test looks only at the limit on the side of the step; and
// saturation is decided before rounding so a saturated leg pays no shift.
// The results are bit for bit those of the plain int32 formulation
// (firmware/test/test_pid.cpp checks it). It stays out of line, by
// attribute: the real-target build links with -flto, which inlined it into
// the inner tick's leg loop anyway, where avr-gcc kept a pointer per member
// access, spilled a dozen of them to the stack and stepped them every
// iteration (the 4809 simulation: inner step 2240 cycles inlined, 1615 not).
#ifndef W2R_PID_H
#define W2R_PID_H

#include <stdint.h>

#include "w2r_config.h"

namespace w2r {

class Pid {
public:
    // Per-tick measured difference cap (counts per tick; ~1 M counts/s, far
    // beyond any encoder): with the window <= 32 ticks the sum fits int16.
    static const int16_t D_STEP_CAP = 1023;
    // No constructor: every member is value-initialised ({} below), so an
    // unconfigured Pid, static or local, is all zero: gains, limits, caps
    // and window 0, and update() gives 0 (w2r_pid.cpp says why). A value
    // per field here would repeat what configure() and the first update()
    // set before anything reads it.

    void configure(const cfg::PidCfg& g, const cfg::LegCfg& leg);
    // Forget the integral and the derivative memory (after a fault, or when
    // the motor was off and the loop must start fresh).
    void reset();

    // target_counts must lie in the leg's range (GaitEngine::set_target
    // clamps every target it holds).
    int16_t update(int32_t target_counts, int32_t measured_counts) __attribute__((noinline));

    int16_t output_limit() const { return out_lim_; }
    int16_t last_output() const { return out_; }
    int32_t integral_q20() const { return i_q20_; }

    // Native gains, exposed for tests and the parameter readback.
    int32_t kp_q12() const { return kp_.value(); }
    int32_t ki_q20() const { return ki_.value(); }
    int32_t kd_q12() const { return kd_.value(); }  // per count of the window's difference
    uint8_t d_window() const { return d_n_; }
    int16_t deadband_counts() const { return db_; }

    // A native gain (0..2^24) kept as its 16-bit halves, split once in
    // configure(): update() multiplies by each half (see mul_gain).
    struct Gain {
        uint16_t lo;
        int16_t hi;  // 0..256
        int32_t value() const { return (int32_t)hi * 65536L + lo; }
        void set(int32_t k) {
            lo = (uint16_t)k;
            hi = (int16_t)(k >> 16);
        }
    };

private:
    Gain kp_{}, ki_{}, kd_{};
    int32_t i_q20_{}, i_lim_q20_{};
    // Deadband: |e| <= db_ is (uint16_t)(e + db_) < db_span_ with db_span_
    // = 2 db_ + 1, or 0 (never true) when the band is off. Early, inside the
    // AVR's 64-byte displacement reach: placed last, their loads took
    // pointer arithmetic and the inner tick 44 cycles more (1821 vs 1777).
    int16_t db_{};
    uint16_t db_span_{};
    int32_t prev_meas_{};
    // Derivative window: the last d_n_ per-tick differences (each capped at
    // D_STEP_CAP, so their sum fits int16) and their running sum.
    int16_t d_hist_[cfg::PID_D_WINDOW_MAX]{};
    int16_t d_sum_{};
    uint8_t d_n_{}, d_idx_{};
    bool primed_{};  // here, not last: inside the AVR's 64-byte displacement reach
    // The output limit in Q12 (anti-windup test), and the same less half a
    // PWM step: update() decides saturation on the unrounded sum and only
    // rounds when the output is inside the limits.
    int32_t lim_q12_{}, sat_q12_{};
    int16_t e_cap_p_{}, e_cap_i_{}, d_cap_{};  // keep every product inside int32
    int16_t last_err_{};
    int16_t out_lim_{};
    int16_t out_{};
    // The negated limits, set with the limits in configure(): update()
    // compares against both sides every tick, and negating an int32 is eight
    // instructions on the AVR.
    int32_t neg_i_lim_q20_{}, neg_lim_q12_{}, neg_sat_q12_{};
};

}  // namespace w2r

#endif
