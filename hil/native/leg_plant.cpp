// Leg plant: averaged-PWM model of a TB6612FNG channel driving DC
// gearmotors (linear torque-speed line from stall torque and no-load
// speed), leg + reflected rotor inertia, viscous and Coulomb friction, and
// spring-damper hard stops at the mechanical range. Semi-implicit Euler at
// the harness step (20-50 us, far below the ~20 ms mechanical time constant
// and the ~30 ms period of a stop's spring), so the integration is stable.
#include "leg_plant.h"

#include <math.h>

namespace w2rhil {

namespace {
const double DEG = 3.14159265358979323846 / 180.0;
}

void LegPlant::configure(const HilLegConfig& c, double vbat) {
    cfg = c;
    battery_v = vbat;
    angle = c.initial_deg * DEG;
    rate = 0.0;
    min_seen = max_seen = angle;
    counts = target_counts();
}

int32_t LegPlant::target_counts() const {
    // The encoder counts from where the leg was at power-up.
    const double revs = (angle - cfg.initial_deg * DEG) / (2.0 * 3.14159265358979323846);
    return static_cast<int32_t>(floor(cfg.encoder_sign * revs * cfg.counts_per_rev + 0.5));
}

void LegPlant::step(const DriverInputs& in, double dt) {
    // TB6612FNG truth table. With PWM low the forward/reverse modes short-
    // brake, so averaged over a PWM period the terminals see duty x V_bat
    // and the back-EMF always acts (the motor is never left open).
    bool connected = true;
    double v = 0.0;
    duty = 0.0;
    if (!in.stby) {
        drive = DRIVE_STANDBY;
        connected = false;
    } else if (in.in1 && in.in2) {
        drive = DRIVE_BRAKE;
    } else if (in.in1) {
        drive = DRIVE_FORWARD;
        duty = in.pwm;
    } else if (in.in2) {
        drive = DRIVE_REVERSE;
        duty = -in.pwm;
    } else {
        drive = DRIVE_COAST;
        connected = false;
    }
    v = duty * battery_v;

    const double w0 = cfg.no_load_dps * DEG;
    const double tau_stall = cfg.stall_torque_nm * cfg.motors;
    // In leg coordinates: motor_sign maps forward drive to opening.
    torque = connected ? tau_stall * (cfg.motor_sign * v / cfg.rated_v - rate / w0) : 0.0;
    double tau = torque - cfg.viscous * rate;
    const double lo = cfg.min_deg * DEG, hi = cfg.max_deg * DEG;
    if (angle > hi) tau -= cfg.stop_stiffness * (angle - hi) + (rate > 0 ? cfg.stop_damping * rate : 0.0);
    if (angle < lo) tau += cfg.stop_stiffness * (lo - angle) - (rate < 0 ? cfg.stop_damping * rate : 0.0);

    const double inertia = cfg.leg_inertia + cfg.motors * cfg.rotor_inertia * cfg.gear_ratio * cfg.gear_ratio;
    if (rate == 0.0) {
        // Stiction: the leg stays put until the torque beats breakaway.
        if (fabs(tau) > cfg.coulomb) rate = (tau - copysign(cfg.coulomb, tau)) / inertia * dt;
    } else {
        const double next = rate + (tau - copysign(cfg.coulomb, rate)) / inertia * dt;
        // Friction can stop the leg but never reverse it.
        rate = (next * rate < 0.0 && fabs(tau) <= cfg.coulomb) ? 0.0 : next;
    }
    angle += rate * dt;
    if (angle < min_seen) min_seen = angle;
    if (angle > max_seen) max_seen = angle;
}

}  // namespace w2rhil
