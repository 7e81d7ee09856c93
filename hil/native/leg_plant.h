// One leg: TB6612FNG channel -> DC gearmotor(s) -> leg with hard stops,
// plus the 4x quadrature encoder on the motor.
#ifndef W2R_HIL_LEG_PLANT_H
#define W2R_HIL_LEG_PLANT_H

#include <stdint.h>

#include "hil_api.h"

namespace w2rhil {

enum Drive { DRIVE_COAST = 0, DRIVE_FORWARD = 1, DRIVE_REVERSE = 2, DRIVE_BRAKE = 3, DRIVE_STANDBY = 4 };

// The driver's inputs as the pins show them.
struct DriverInputs {
    bool stby, in1, in2;
    double pwm;  // 0..1, the PWM pin's duty
    bool operator==(const DriverInputs& o) const {
        return stby == o.stby && in1 == o.in1 && in2 == o.in2 && pwm == o.pwm;
    }
};

class LegPlant {
public:
    void configure(const HilLegConfig& c, double battery_v);
    // Integrate one step (the encoder model then turns target_counts()
    // into edges).
    // Inline fast path: a leg held by stiction under unchanged driver
    // inputs stays exactly where it is (step_full would compute the same
    // torque and return before touching the state), so the full step is
    // skipped. Exact, not an approximation: angle, rate and the reported
    // duty / torque / drive are what step_full would leave.
    void step(const DriverInputs& in, double dt_s) {
        if (held_ && in == held_in_) return;
        step_full(in, dt_s);
    }
    void step_full(const DriverInputs& in, double dt_s);
    int32_t target_counts() const;
    bool moving() const { return rate != 0.0; }

    HilLegConfig cfg;
    double battery_v = 7.4;
    double angle = 0.0, rate = 0.0;   // rad, rad/s (leg, + = opening)
    double duty = 0.0, torque = 0.0;
    int drive = DRIVE_STANDBY;
    double min_seen = 0.0, max_seen = 0.0;  // rad

    // Derived once in configure(): the step runs 20k-50k times a second.
    double inv_inertia_ = 1.0, inv_w0_ = 1.0, inv_rated_v_ = 1.0, tau_stall_ = 0.0, lo_ = 0.0, hi_ = 0.0;
    double counts_per_rad_ = 0.0, angle0_ = 0.0;

    // Set when the last step_full returned through stiction with these
    // inputs (rate 0, angle unchanged); cleared by any motion.
    bool held_ = false;
    DriverInputs held_in_ = {false, false, false, 0.0};

    // Encoder emitted state.
    int32_t counts = 0;
    int32_t edges = 0;
    int64_t stuck_at_us = -1;
};

// Quadrature levels (A, B) for a count; A leads B when counting up.
inline void quadrature(int32_t c, bool* a, bool* b) {
    const int phase = ((c % 4) + 4) % 4;
    *a = phase == 1 || phase == 2;
    *b = phase == 2 || phase == 3;
}

}  // namespace w2rhil

#endif
