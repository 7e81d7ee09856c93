#include "w2r_motor.h"

namespace w2r {

void Motor::write(Board& b, int16_t duty) {
    if (duty > cfg::PWM_MAX) duty = cfg::PWM_MAX;
    if (duty < -cfg::PWM_MAX) duty = -cfg::PWM_MAX;
    // Again after clamping: an out-of-range duty may clamp to the last one.
    // Three pin writes per leg per tick would be most of the inner budget.
    if (written_ && duty == last_) return;
    written_ = true;
    last_ = duty;
    const cfg::LegCfg& L = cfg::LEGS[leg_];
    int16_t eff = L.direction < 0 ? (int16_t)-duty : duty;
    // The direction pins change only when the mode does (forward, reverse,
    // idle): at 1 kHz, rewriting them with every duty change would cost
    // more than the PID.
    int8_t mode = eff > 0 ? 1 : eff < 0 ? -1 : 0;
    if (!pins_valid_ || mode != mode_) {
        bool idle_high = cfg::IDLE_BRAKE;
        bool in1 = mode > 0 || (mode == 0 && idle_high);
        bool in2 = mode < 0 || (mode == 0 && idle_high);
        // Only the input that changes (brake <-> run changes one of them).
        if (!pins_valid_ || in1 != in1_) b.pin_write(L.in1_pin, in1);
        if (!pins_valid_ || in2 != in2_) b.pin_write(L.in2_pin, in2);
        in1_ = in1;
        in2_ = in2;
        pins_valid_ = true;
        mode_ = mode;
    }
    if (mode > 0) {
        b.pwm_write(L.pwm_pin, (uint8_t)eff);
    } else if (mode < 0) {
        b.pwm_write(L.pwm_pin, (uint8_t)-eff);
    } else {
        // Brake ignores PWM; coast needs it high (PWM low would brake).
        b.pwm_write(L.pwm_pin, cfg::IDLE_BRAKE ? 0 : (uint8_t)cfg::PWM_MAX);
    }
}

}  // namespace w2r
