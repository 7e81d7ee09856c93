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
    // The direction pins change only when the mode does (forward, reverse,
    // idle): at 1 kHz, rewriting them with every duty change would cost
    // more than the PID.
    int8_t mode = duty > 0 ? 1 : duty < 0 ? -1 : 0;
    if (reverse_) mode = (int8_t)-mode;
    // The PWM magnitude is |duty| whatever the wiring; idle: brake ignores
    // PWM, coast needs it high (PWM low would brake).
    uint8_t pwm = mode != 0 ? (uint8_t)(duty < 0 ? -duty : duty) : cfg::IDLE_BRAKE ? 0 : (uint8_t)cfg::PWM_MAX;
    bool valid = pins_valid_;
    if (!valid || mode != mode_) {
        bool idle_high = cfg::IDLE_BRAKE;
        bool in1 = mode > 0 || (mode == 0 && idle_high);
        bool in2 = mode < 0 || (mode == 0 && idle_high);
        // Only the input that changes (brake <-> run changes one of them).
        if (!valid || in1 != in1_) b.pin_write(in1_pin_, in1);
        if (!valid || in2 != in2_) b.pin_write(in2_pin_, in2);
        in1_ = in1;
        in2_ = in2;
        pins_valid_ = true;
        mode_ = mode;
    }
    // analogWrite is the dearest call of the tick (~270 cycles on AVR):
    // skip it when only the direction changed (d -> -d) or the value is
    // the one on the pin already.
    if (!valid || pwm != pwm_) {
        b.pwm_write(pwm_pin_, pwm);
        pwm_ = pwm;
    }
}

}  // namespace w2r
