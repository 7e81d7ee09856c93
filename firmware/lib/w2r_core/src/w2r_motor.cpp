#include "w2r_motor.h"

namespace w2r {

void Motor::drive(Board& b, int16_t duty) {
    if (duty > cfg::PWM_MAX) duty = cfg::PWM_MAX;
    if (duty < -cfg::PWM_MAX) duty = -cfg::PWM_MAX;
    // Pins are written on change only: the inner loop calls this at 1 kHz
    // and three pin writes per leg per tick would be most of its budget.
    if (written_ && duty == last_) return;
    written_ = true;
    last_ = duty;
    const cfg::LegCfg& L = cfg::LEGS[leg_];
    int16_t eff = L.direction < 0 ? (int16_t)-duty : duty;
    if (eff > 0) {
        b.pin_write(L.in2_pin, false);
        b.pin_write(L.in1_pin, true);
        b.pwm_write(L.pwm_pin, (uint8_t)eff);
    } else if (eff < 0) {
        b.pin_write(L.in1_pin, false);
        b.pin_write(L.in2_pin, true);
        b.pwm_write(L.pwm_pin, (uint8_t)-eff);
    } else if (cfg::IDLE_BRAKE) {
        b.pin_write(L.in1_pin, true);
        b.pin_write(L.in2_pin, true);
        b.pwm_write(L.pwm_pin, 0);
    } else {
        b.pin_write(L.in1_pin, false);
        b.pin_write(L.in2_pin, false);
        b.pwm_write(L.pwm_pin, (uint8_t)cfg::PWM_MAX);
    }
}

}  // namespace w2r
