// TB6612FNG-style channel: IN1/IN2 pick the direction, PWM the magnitude,
// one standby line for the whole driver. Truth table used:
//   IN1 H, IN2 L, PWM d  -> forward at d   (positive effective duty)
//   IN1 L, IN2 H, PWM d  -> reverse at d
//   IN1 H, IN2 H         -> short brake    (duty 0, cfg::IDLE_BRAKE)
//   IN1 L, IN2 L, PWM H  -> coast (outputs off; PWM held high because
//                           PWM low with the inputs set means brake)
//   STBY L               -> everything off (faults)
// The effective duty is duty * LegCfg.direction, so a leg wired the other
// way round is a spec change, not a code change.
#ifndef W2R_MOTOR_H
#define W2R_MOTOR_H

#include <stdint.h>

#include "w2r_board.h"
#include "w2r_config.h"

namespace w2r {

class Motor {
public:
    Motor()
        : in1_pin_(0), in2_pin_(0), pwm_pin_(0), reverse_(false), last_(0), mode_(0), pwm_(0), written_(false),
          pins_valid_(false), in1_(false), in2_(false) {}
    // The leg's pins and direction are copied here once: write() runs in
    // the inner tick and indexing cfg::LEGS there costs a multiply per call.
    void attach(uint8_t leg) {
        const cfg::LegCfg& L = cfg::LEGS[leg];
        in1_pin_ = L.in1_pin;
        in2_pin_ = L.in2_pin;
        pwm_pin_ = L.pwm_pin;
        reverse_ = L.direction < 0;
        written_ = pins_valid_ = false;
    }

    // duty in PWM steps, sign = opening direction; clamped to +-PWM_MAX.
    // Pins are written on change only: the inner loop calls this at 1 kHz
    // and mostly with the duty it had, so that test is inline.
    __attribute__((always_inline)) void drive(Board& b, int16_t duty) {
        if (written_ && duty == last_) return;
        write(b, duty);
    }
    int16_t duty() const { return last_; }

    static void enable(Board& b, bool on) { b.pin_write(cfg::STBY_PIN, on); }

private:
    void write(Board& b, int16_t duty);

    uint8_t in1_pin_, in2_pin_, pwm_pin_;
    bool reverse_;  // LegCfg.direction < 0
    int16_t last_;
    int8_t mode_;
    uint8_t pwm_;  // PWM value last written (valid with pins_valid_)
    bool written_;
    bool pins_valid_;
    bool in1_, in2_;  // levels last written (valid with pins_valid_)
};

}  // namespace w2r

#endif
