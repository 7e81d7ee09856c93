// The physics twin: the legs' motor model (motor.h) drives a MuJoCo model of
// the robot (MJCF from w2r.hil.twin.mjcf.build_mjcf), the encoders follow
// its hinges and the LSM6DS3 model samples its body.
//
// Time: MuJoCo steps at the model's own timestep h (a whole number of HIL
// world steps); the world steps in between see the state of the last
// physics step (zero-order hold, h <= 1 ms against a ~20 ms leg time
// constant and a 4.8 ms IMU sample period). The motor torque of a step is
// computed from the driver inputs and the hinge rate at its start and held
// over it; it acts on the hinge dof, so MuJoCo applies the reaction to the
// body (a joint torque is internal to the pair).
#include <math.h>
#include <setjmp.h>
#include <stdio.h>

#include <mujoco/mujoco.h>

#include "hil_world.h"

namespace w2rhil {

namespace {

const double RAD2DEG = 180.0 / 3.14159265358979323846;

// xorshift64* (Vigna): a fixed generator, so the seeded IMU noise is the
// same bits on every platform and standard library.
struct Rng {
    uint64_t s = 1;
    void seed(uint64_t v) { s = v ? v : 0x9E3779B97F4A7C15ULL; }
    double uniform() {  // (0, 1)
        s ^= s >> 12;
        s ^= s << 25;
        s ^= s >> 27;
        const uint64_t r = s * 2685821657736338717ULL;
        return (static_cast<double>(r >> 11) + 0.5) * (1.0 / 9007199254740992.0);
    }
    double normal() {  // Box-Muller, one value per call (simple; 2.5 kHz of calls)
        const double u1 = uniform(), u2 = uniform();
        return sqrt(-2.0 * log(u1)) * cos(2.0 * 3.14159265358979323846 * u2);
    }
};

class TwinImu : public ImuSource {
public:
    // The chip's view of the body, plus its offsets and noise. Each sensor's
    // chain (the accelerometer's anti-aliasing filter, the gyroscope's
    // low-pass) is a first-order low-pass whose time constant is the chain's
    // group delay at the body's rates (a few Hz, far under its corner). A
    // filter, not a pure delay: a contact impulse lasts one physics step and
    // its height goes as 1 / step, so point samples of a delayed copy read
    // it by the step's luck (1 / 0.5 / 0.25 ms moved the rolling speed -6 %
    // and -3 % per halving); the filter integrates it as the chip's does
    // and the figures no longer depend on the step. Between physics steps
    // the last one's output is held.
    bool at(double, double out[6]) const override {
        for (int i = 0; i < 3; ++i) {
            out[i] = y[i] + accel_bias[i] + (accel_sigma > 0 ? accel_sigma * rng.normal() : 0.0);
            out[3 + i] = y[3 + i] + gyro_bias[i] + (gyro_sigma > 0 ? gyro_sigma * rng.normal() : 0.0);
        }
        return true;
    }
    // A physics step's sample (sense()) at time t: the filters step on,
    // exactly for an input held over the step.
    void push(double t) {
        for (int i = 0; i < 6; ++i) {
            const double tau = i < 3 ? accel_delay : gyro_delay;
            if (!primed || !(tau > 0)) {
                y[i] = sample[i];
            } else {
                y[i] += (sample[i] - y[i]) * -expm1(-(t - t_last) / tau);
            }
        }
        t_last = t;
        primed = true;
    }
    void clear() { primed = false; }
    double sample[6] = {0, 0, 0, 0, 0, 0};
    double accel_sigma = 0.0, gyro_sigma = 0.0;
    double accel_bias[3] = {0, 0, 0}, gyro_bias[3] = {0, 0, 0};
    double accel_delay = 0.0, gyro_delay = 0.0;  // s: the filters' time constants
    mutable Rng rng;

private:
    double y[6] = {0, 0, 0, 0, 0, 0};
    double t_last = 0.0;
    bool primed = false;
};

// Gearbox play (backlash) of one leg. The encoder sits on the motor shaft
// (FIT0487: a 7-pulse Hall encoder behind the motor), so the firmware reads
// the motor side; the leg is driven only while the motor side presses on
// one flank. In between the motor turns on its own: its reflected inertia
// under its own torque line, exactly integrated over a step (linear in the
// rate), and the leg moves free of the motor (the hinge keeps its armature:
// the approximation is the leg's inertia in the play, not the motor's).
struct Play {
    double delta = 0.0;   // motor side minus leg, output rad, within [-half, half]
    double wm = 0.0;      // motor side rate while free (output rad/s)
    bool engaged = false;
};

struct Twin {
    mjModel* m = nullptr;
    mjData* d = nullptr;
    HilTwinConfig cfg;
    int body = -1;
    int v_x = 0, v_z = 0;
    int q_x = 0, q_z = 0, q_pitch = 0, q_hinge[HIL_LEGS] = {0, 0}, v_hinge[HIL_LEGS] = {0, 0};
    int site_tip[HIL_LEGS] = {-1, -1};
    int acc_adr = 0, gyro_adr = 0;
    uint64_t h_us = 1000, next_us = 0;
    double h_s = 1e-3;
    double power_w = 0.0, energy_j = 0.0;
    double torque[HIL_LEGS] = {0, 0};
    TwinImu imu;
    Play play[HIL_LEGS];
    double q_before[HIL_LEGS] = {0, 0};
    double bus_v = 0.0;   // the motor supply this step (sags with the current)
    std::vector<HilTwinState> hist;
    size_t hist_read = 0;

    void free() {
        if (d) mj_deleteData(d);
        if (m) mj_deleteModel(m);
        d = nullptr;
        m = nullptr;
        hist.clear();
        hist_read = 0;
    }
    ~Twin() { free(); }
};

Twin T;

// MuJoCo's own warnings and errors. Without a handler it prints them on
// stdout and appends them to MUJOCO_LOG.TXT in the current folder (the
// user's); here they are counted for the run's report, and the one that
// says the simulation is unstable stops the run (twin_step).
struct MjReport {
    unsigned warnings = 0;
    double first_t = 0.0;
    char first[300] = {0};
    bool stepping = false;  // inside mj_step: an error may escape to hil_run_until
};
MjReport R;

void on_mj_warning(const char* msg) {
    if (R.warnings++ == 0) {
        snprintf(R.first, sizeof R.first, "%s", msg);
        R.first_t = W.world * 1e-6;
    }
}

void on_mj_error(const char* msg) {
    fail("MuJoCo stopped the physics twin at %.3f s: %s", W.world * 1e-6, msg);
    if (R.stepping) {
        R.stepping = false;
        W.in_fw = false;
        longjmp(W.escape, 1);
    }
}

// A blow-up: a state that is not finite, or a body moving faster than this
// robot ever can (a unstable model spends kJ throwing it metres up).
const double MAX_BODY_SPEED_MPS = 50.0;

bool unstable(const char** why) {
    const mjData* d = T.d;
    if (d->warning[mjWARN_BADQACC].number > 0) {
        *why = "MuJoCo found Nan, Inf or huge accelerations (the simulation is unstable)";
        return true;
    }
    for (int i = 0; i < T.m->nq; ++i)
        if (!isfinite(d->qpos[i])) {
            *why = "a position became non-finite";
            return true;
        }
    const double vx = d->qvel[T.v_x], vz = d->qvel[T.v_z];
    if (!(vx * vx + vz * vz <= MAX_BODY_SPEED_MPS * MAX_BODY_SPEED_MPS)) {
        *why = "the body moves faster than 50 m/s";
        return true;
    }
    return false;
}

int name_id(int type, const char* name, const char* what) {
    const int id = mj_name2id(T.m, type, name);
    if (id < 0) fail("the physics model has no %s named '%s'", what, name);
    return id;
}

// t_state: the time of the state the sensors describe. mj_step evaluates
// them in its forward pass, before it integrates: after a step they are the
// state one step back.
void sense(double t_state) {
    // Sensors in the imu site's frame = body axes (x forward, y left, z up).
    const double* acc = T.d->sensordata + T.acc_adr;
    const double* gyr = T.d->sensordata + T.gyro_adr;
    const double* R = T.cfg.chip_from_body;
    for (int i = 0; i < 3; ++i) {
        double a = 0, g = 0;
        for (int k = 0; k < 3; ++k) {
            a += R[3 * i + k] * acc[k];
            g += R[3 * i + k] * gyr[k];
        }
        T.imu.sample[i] = a / T.cfg.gravity_mps2;
        T.imu.sample[3 + i] = g * RAD2DEG;
    }
    T.imu.push(t_state);
}

// The supply under load: V = V_oc - R_int I_bat, with each leg's current
// (a V - e) / R_a from its signed duty a, back-EMF e and winding resistance
// R_a = rated_v / i_stall, and I_bat = sum a I (averaged PWM; short brake
// draws nothing from the cells). Linear in V: solved exactly each step.
double supply(const double rate[HIL_LEGS], double* i_bat) {
    const double v_oc = W.legs[0].motor.battery_v, r = T.cfg.battery_internal_ohm;
    double num = v_oc, den = 1.0;
    for (int i = 0; i < HIL_LEGS; ++i) {
        const Motor& m = W.legs[i].motor;
        if (!m.connected_) continue;
        const double a = m.motor_sign * m.duty, g = m.i_stall_ * m.inv_rated_v_;  // 1 / R_a
        const double e = rate[i] * m.inv_w0_ * m.rated_v_;
        num += r * a * e * g;
        den += r * a * a * g;
    }
    const double v = num / den;
    double ib = 0.0;
    for (int i = 0; i < HIL_LEGS; ++i) {
        const Motor& m = W.legs[i].motor;
        if (!m.connected_) continue;
        const double a = m.motor_sign * m.duty;
        ib += a * (a * v - rate[i] * m.inv_w0_ * m.rated_v_) * m.i_stall_ * m.inv_rated_v_;
    }
    *i_bat = ib;
    return v;
}

// The torque the gearbox passes to the leg this step (backlash: Play).
double through_play(int i, double rate) {
    const Motor& mot = W.legs[i].motor;
    Play& p = T.play[i];
    const double half = 0.5 * T.cfg.backlash_rad;
    const double tau = mot.torque(rate);
    if ((p.delta >= half && tau > 0) || (p.delta <= -half && tau < 0)) {
        p.engaged = true;
        p.wm = rate;
        return tau;
    }
    p.engaged = false;
    // free motor side: w' = (tau_stall / J)(D - w / w0), D w0 its free speed
    const double J = mot.reflected_inertia, w_free = mot.drive_term_ / mot.inv_w0_;
    double travel;
    if (mot.connected_ && J > 0) {
        const double tc = J / (mot.tau_stall_ * mot.inv_w0_);
        const double k = exp(-T.h_s / tc);
        travel = w_free * T.h_s + (p.wm - w_free) * tc * (1.0 - k);
        p.wm = w_free + (p.wm - w_free) * k;
    } else {
        travel = p.wm * T.h_s;  // coasting (or no inertia): it keeps its rate
    }
    p.delta += travel;  // the leg's own motion is taken off after the step
    return 0.0;
}

void fill_state(HilTwinState* out) {
    memset(out, 0, sizeof *out);
    if (!T.m) return;
    const mjData* d = T.d;
    out->t_s = d->time;
    out->x_m = d->xpos[3 * T.body + 0];
    out->z_m = d->xpos[3 * T.body + 2];
    out->pitch_deg = T.cfg.pitch_sign * d->qpos[T.q_pitch] * RAD2DEG;
    out->front_tip_x_m = d->site_xpos[3 * T.site_tip[0] + 0];
    out->front_tip_z_m = d->site_xpos[3 * T.site_tip[0] + 2];
    out->rear_tip_x_m = d->site_xpos[3 * T.site_tip[1] + 0];
    out->rear_tip_z_m = d->site_xpos[3 * T.site_tip[1] + 2];
    out->power_w = T.power_w;
    out->energy_j = T.energy_j;
    out->potential_j = d->energy[0];
    out->kinetic_j = d->energy[1];
    for (int i = 0; i < HIL_LEGS; ++i) {
        out->leg_deg[i] = d->qpos[T.q_hinge[i]] * RAD2DEG;
        out->leg_rate_dps[i] = d->qvel[T.v_hinge[i]] * RAD2DEG;
        out->motor_torque_nm[i] = T.torque[i];
    }
}

void record(uint64_t t) {
    if (T.cfg.record_history && t % 1000 == 0) {
        T.hist.push_back(HilTwinState());
        fill_state(&T.hist.back());
        T.hist.back().t_s = t * 1e-6;  // exact ms, not MuJoCo's summed time
    }
}

}  // namespace

bool twin_active() { return T.m != nullptr; }

void twin_reset() { T.free(); }

void twin_step(uint64_t t, bool inputs_changed) {
    if (inputs_changed) {
        for (int i = 0; i < HIL_LEGS; ++i) W.legs[i].decode(W.drv[i]);
    }
    if (t < T.next_us) return;
    T.next_us = t + T.h_us;
    double p = 0.0;
    const bool play = T.cfg.backlash_rad > 0;
    double rate[HIL_LEGS];
    for (int i = 0; i < HIL_LEGS; ++i) {
        rate[i] = T.d->qvel[T.v_hinge[i]];
        // the motor turns at its own rate in the play
        if (play && !T.play[i].engaged) rate[i] = T.play[i].wm;
    }
    if (T.cfg.battery_internal_ohm > 0) {
        double i_bat;
        T.bus_v = supply(rate, &i_bat);
        for (int i = 0; i < HIL_LEGS; ++i) {
            Motor& m = W.legs[i].motor;
            m.drive_term_ = m.motor_sign * m.duty * T.bus_v * m.inv_rated_v_;
        }
        if (i_bat > 0) p += T.cfg.battery_internal_ohm * i_bat * i_bat;  // the cells' own loss
    }
    for (int i = 0; i < HIL_LEGS; ++i) {
        const Motor& mot = W.legs[i].motor;
        const double leg_rate = T.d->qvel[T.v_hinge[i]];
        if (play) {
            T.q_before[i] = T.d->qpos[T.q_hinge[i]];
            T.torque[i] = through_play(i, leg_rate);
            p += mot.power(T.play[i].engaged ? leg_rate : T.play[i].wm);
        } else {
            T.torque[i] = mot.torque(leg_rate);
            p += mot.power(leg_rate);
        }
        T.d->qfrc_applied[T.v_hinge[i]] = T.torque[i];
    }
    T.power_w = p;
    T.energy_j += p * T.h_s;
    R.stepping = true;
    mj_step(T.m, T.d);
    R.stepping = false;
    const char* why = nullptr;
    if (unstable(&why)) {
        fail("the physics twin blew up at %.3f s: %s (body at x %.3g m, z %.3g m; %.3g J spent by the "
             "motors): the spec's plant or geometry makes an unstable model",
             t * 1e-6, why, T.d->xpos[3 * T.body + 0], T.d->xpos[3 * T.body + 2], T.energy_j);
        W.in_fw = false;
        longjmp(W.escape, 1);
    }
    sense(t * 1e-6 - T.h_s);
    for (int i = 0; i < HIL_LEGS; ++i) {
        LegPlant& leg = W.legs[i];
        leg.angle = T.d->qpos[T.q_hinge[i]];
        leg.rate = T.d->qvel[T.v_hinge[i]];
        if (play) {
            // The motor side where it is now; the leg moved under it. A
            // flank reached stops the motor side against the leg.
            Play& pl = T.play[i];
            const double half = 0.5 * T.cfg.backlash_rad;
            if (!pl.engaged) pl.delta -= leg.angle - T.q_before[i];
            if (pl.delta > half || pl.delta < -half) {
                pl.delta = pl.delta > half ? half : -half;
                pl.wm = leg.rate;
            }
            leg.angle += pl.delta;  // what the encoder turns with
        }
        leg.torque = T.torque[i];
        // the range the leg itself swept (the stops hold the leg, not the motor side)
        const double q = T.d->qpos[T.q_hinge[i]];
        if (q < leg.min_seen) leg.min_seen = q;
        if (q > leg.max_seen) leg.max_seen = q;
        emit_edges(leg, t);
    }
    record(t);
}

}  // namespace w2rhil

using namespace w2rhil;

extern "C" {

int hil_twin_init(const char* xml, const HilTwinConfig* cfg) {
    T.free();
    mju_user_warning = on_mj_warning;
    mju_user_error = on_mj_error;
    R = MjReport();
    if (!W.inited) {
        fail("hil_init was not called before hil_twin_init");
        return -1;
    }
    if (!cfg || cfg->size != sizeof(HilTwinConfig)) {
        fail("HilTwinConfig size mismatch: caller %u, library %u (rebuild the HIL)",
             cfg ? cfg->size : 0u, static_cast<unsigned>(sizeof(HilTwinConfig)));
        return -1;
    }
    if (!xml) {
        fail("no physics model text");
        return -1;
    }
    T.cfg = *cfg;
    if (!(T.cfg.gravity_mps2 > 0) || (T.cfg.pitch_sign != 1 && T.cfg.pitch_sign != -1)) {
        fail("gravity_mps2 must be positive and pitch_sign +1 or -1");
        return -1;
    }
    char err[1000] = {0};
    mjVFS vfs;
    mj_defaultVFS(&vfs);
    const int n = static_cast<int>(strlen(xml));
    if (mj_addBufferVFS(&vfs, "w2r_twin.xml", xml, n) != 0) {
        mj_deleteVFS(&vfs);
        fail("MuJoCo refused the model buffer");
        return -1;
    }
    mjModel* m = mj_loadXML("w2r_twin.xml", &vfs, err, sizeof err);
    mj_deleteVFS(&vfs);
    if (!m) {
        fail("the physics model does not compile: %s", err);
        return -1;
    }
    T.m = m;
    T.d = mj_makeData(m);
    const double h_us = m->opt.timestep * 1e6;
    T.h_us = static_cast<uint64_t>(floor(h_us + 0.5));
    if (T.h_us < W.cfg.step_us || T.h_us % W.cfg.step_us != 0 || fabs(h_us - T.h_us) > 1e-6) {
        fail("the physics timestep %.6g s is not a whole number of %u us world steps",
             m->opt.timestep, W.cfg.step_us);
        T.free();
        return -1;
    }
    T.h_s = m->opt.timestep;
    static const char* HINGE[HIL_LEGS] = {"front_hinge", "rear_hinge"};
    static const char* TIP[HIL_LEGS] = {"front_tip", "rear_tip"};
    const int jx = name_id(mjOBJ_JOINT, "root_x", "joint");
    const int jz = name_id(mjOBJ_JOINT, "root_z", "joint");
    const int jp = name_id(mjOBJ_JOINT, "root_pitch", "joint");
    int jh[HIL_LEGS];
    for (int i = 0; i < HIL_LEGS; ++i) {
        jh[i] = name_id(mjOBJ_JOINT, HINGE[i], "joint");
        T.site_tip[i] = name_id(mjOBJ_SITE, TIP[i], "site");
    }
    T.body = name_id(mjOBJ_BODY, "body", "body");
    const int s_acc = name_id(mjOBJ_SENSOR, "imu_acc", "sensor");
    const int s_gyro = name_id(mjOBJ_SENSOR, "imu_gyro", "sensor");
    if (W.dead) {
        T.free();
        return -1;
    }
    T.q_x = m->jnt_qposadr[jx];
    T.q_z = m->jnt_qposadr[jz];
    T.v_x = m->jnt_dofadr[jx];
    T.v_z = m->jnt_dofadr[jz];
    T.q_pitch = m->jnt_qposadr[jp];
    for (int i = 0; i < HIL_LEGS; ++i) {
        T.q_hinge[i] = m->jnt_qposadr[jh[i]];
        T.v_hinge[i] = m->jnt_dofadr[jh[i]];
        // The motor model owns the gearbox losses: viscous as dof damping,
        // Coulomb as MuJoCo's frictionloss (a constraint, stable where an
        // explicit sign(rate) torque would chatter at rest).
        const Motor& mot = W.legs[i].motor;
        m->dof_damping[T.v_hinge[i]] = mot.viscous;
        m->dof_frictionloss[T.v_hinge[i]] = mot.coulomb;
    }
    T.acc_adr = m->sensor_adr[s_acc];
    T.gyro_adr = m->sensor_adr[s_gyro];
    if (T.cfg.mechanical_energy) m->opt.enableflags |= mjENBL_ENERGY;

    T.d->qpos[T.q_z] = T.cfg.init_z_m;
    T.d->qpos[T.q_pitch] = T.cfg.pitch_sign * T.cfg.init_pitch_deg / RAD2DEG;
    for (int i = 0; i < HIL_LEGS; ++i) {
        LegPlant& leg = W.legs[i];
        T.d->qpos[T.q_hinge[i]] = leg.angle;  // the leg's power-up angle (encoder zero)
        leg.rate = 0.0;
    }
    mj_forward(T.m, T.d);
    T.imu.clear();
    sense(W.world * 1e-6);
    T.imu.accel_sigma = T.cfg.accel_noise_g;
    T.imu.gyro_sigma = T.cfg.gyro_noise_dps;
    T.imu.rng.seed(T.cfg.noise_seed);
    for (int i = 0; i < 3; ++i) {
        T.imu.accel_bias[i] = T.cfg.accel_bias_g[i];
        T.imu.gyro_bias[i] = T.cfg.gyro_bias_dps[i];
    }
    T.imu.accel_delay = T.cfg.accel_delay_s;
    T.imu.gyro_delay = T.cfg.gyro_delay_s;
    if (!(T.cfg.accel_delay_s >= 0 && T.cfg.gyro_delay_s >= 0) || !(T.cfg.backlash_rad >= 0) ||
        !(T.cfg.battery_internal_ohm >= 0)) {
        fail("the IMU delays, backlash and battery resistance must not be below 0");
        T.free();
        return -1;
    }
    for (int i = 0; i < HIL_LEGS; ++i) T.play[i] = Play();
    T.bus_v = W.legs[0].motor.battery_v;
    T.power_w = T.energy_j = 0.0;
    T.torque[0] = T.torque[1] = 0.0;
    T.next_us = W.world + T.h_us;
    W.imu.set_source(&T.imu);
    record(W.world);
    return 0;
}

void hil_twin_state(HilTwinState* out) {
    fill_state(out);
    if (T.m) out->t_s = W.world * 1e-6;
}

uint64_t hil_twin_history(HilTwinState* out, uint64_t max) {
    uint64_t n = 0;
    while (T.hist_read < T.hist.size() && n < max) out[n++] = T.hist[T.hist_read++];
    if (T.hist_read == T.hist.size()) {
        T.hist.clear();
        T.hist_read = 0;
    }
    return n;
}

double hil_twin_timestep_s(void) { return T.m ? T.m->opt.timestep : 0.0; }

const char* hil_twin_mujoco_version(void) { return mj_versionString(); }

unsigned hil_twin_warnings(double* first_t_s, const char** first) {
    if (first_t_s) *first_t_s = R.first_t;
    if (first) *first = R.first;
    return R.warnings;
}

}  // extern "C"
