// Estimator: known orientations give theta_G within 0.5 degree; rolling
// through -180 keeps the unwrapped angle and counts the turn.
#include "check.h"
#include "w2r_config.h"
#include "w2r_estimator.h"

using namespace w2r;

static const double PI = 3.14159265358979323846;

// The IMU sample a body at theta_deg (paper convention) rotating at
// omega_dps would give, through the spec's mounting.
static ImuRaw body_sample(double theta_deg, double omega_dps) {
    ImuRaw r = {{0, 0, 0}, {0, 0, 0}};
    double g_lsb = 1.0 / cfg::ACCEL_G_PER_LSB;
    double t = theta_deg * PI / 180.0;
    r.accel[cfg::MOUNT_FWD_AXIS] = (int16_t)lround(cfg::MOUNT_FWD_SIGN * sin(t) * g_lsb);
    r.accel[cfg::MOUNT_UP_AXIS] = (int16_t)lround(cfg::MOUNT_UP_SIGN * cos(t) * g_lsb);
    r.gyro[cfg::MOUNT_PITCH_AXIS] = (int16_t)lround(cfg::MOUNT_PITCH_SIGN * omega_dps / cfg::GYRO_DPS_PER_LSB);
    return r;
}

static double wrap(double d) {
    while (d > 180) d -= 360;
    while (d <= -180) d += 360;
    return d;
}

static void known_orientations() {
    for (int deg = -179; deg <= 180; deg += 7) {
        Estimator e;
        for (int i = 0; i < 50; ++i) e.update(body_sample(deg, 0));
        CHECK_NEAR(wrap(e.theta_deg() - deg), 0, 0.5);
        CHECK_EQ(e.turns(), 0);
        int32_t c = e.theta_cdeg();
        CHECK(c > -18000 && c <= 18000);
        // First sample alone (no filter history) is already the tilt.
        Estimator f;
        f.update(body_sample(deg, 0));
        CHECK_NEAR(wrap(f.theta_deg() - deg), 0, 0.5);
    }
    // Upright and the paper's sign: forward lean is negative.
    Estimator e;
    e.update(body_sample(-30, 0));
    CHECK(e.theta_deg() < -29.5f && e.theta_deg() > -30.5f);
}

// Rolling forward at a steady rate: theta_G decreases, wraps from -180 to
// +180, and turns counts each wrap; the unwrapped angle theta - 360 turns
// follows the true angle.
static void roll_through_180(double rate_dps, int expect_turns) {
    Estimator e;
    double dt = cfg::EST_DT_S;
    double truth = 0;
    int n = (int)(fabs(expect_turns) * 360.0 / fabs(rate_dps) / dt) + 20;
    double worst = 0;
    for (int i = 0; i < n; ++i) {
        e.update(body_sample(truth, rate_dps));
        double unwrapped = e.theta_deg() - 360.0 * e.turns();
        double err = fabs(unwrapped - truth);
        if (err > worst) worst = err;
        truth += rate_dps * dt;
    }
    CHECK_EQ(e.turns(), expect_turns);
    CHECK(worst < 3.0);  // gyro quantisation only; no 360 jump
}

static void rate_sign() {
    Estimator e;
    e.update(body_sample(0, 100));
    CHECK_NEAR(e.omega_dps(), 100, 0.05);
    CHECK_NEAR(e.omega_cdps(), 10000, 5);
}

static void oscillation_across_180_does_not_count() {
    Estimator e;
    for (int i = 0; i < 400; ++i) {
        double th = 180.0 + 5.0 * sin(i * 0.1);
        e.update(body_sample(th, 0));
    }
    CHECK(e.turns() >= -1 && e.turns() <= 1);
    // Net turns are zero when it ends where it started, on either side.
    double unwrapped = e.theta_deg() - 360.0 * e.turns();
    CHECK(fabs(wrap(unwrapped) - unwrapped) < 1e-3 || fabs(unwrapped) > 170);
}

static void tau_changes_alpha() {
    Estimator slow, fast;
    slow.set_tau(10.0f);
    fast.set_tau(0.01f);
    slow.update(body_sample(0, 0));
    fast.update(body_sample(0, 0));
    for (int i = 0; i < 10; ++i) {
        slow.update(body_sample(-40, 0));
        fast.update(body_sample(-40, 0));
    }
    CHECK(fast.theta_deg() < -39);
    CHECK(slow.theta_deg() > -5);
}

// ---- reference: the estimator as first written, in float with atan2f.
// The fixed-point one must follow it to a small fraction of the 0.5 degree
// the tests above allow, count the same turns and give the same rates.
struct RefEstimator {
    float alpha = cfg::EST_ALPHA, theta = 0, omega = 0;
    int turns = 0;
    bool valid = false;
    static float wrap180(float deg) {
        if (!(deg < 1.0e5f && deg > -1.0e5f)) return 0;
        while (deg > 180.0f) deg -= 360.0f;
        while (deg <= -180.0f) deg += 360.0f;
        return deg;
    }
    void set_tau(float tau_s) {
        if (tau_s > 0) alpha = tau_s / (tau_s + cfg::EST_DT_S);
    }
    void update(const ImuRaw& r) {
        float fwd = (float)cfg::MOUNT_FWD_SIGN * (float)r.accel[cfg::MOUNT_FWD_AXIS];
        float up = (float)cfg::MOUNT_UP_SIGN * (float)r.accel[cfg::MOUNT_UP_AXIS];
        float acc = atan2f(fwd, up) * 57.29577951308232f;
        omega = (float)cfg::MOUNT_PITCH_SIGN * (float)r.gyro[cfg::MOUNT_PITCH_AXIS] * cfg::GYRO_DPS_PER_LSB;
        if (!valid) {
            theta = wrap180(acc);
            valid = true;
            return;
        }
        float pred = theta + omega * cfg::EST_DT_S;
        float err = wrap180(acc - pred);
        float next = pred + (1.0f - alpha) * err;
        float raw_next = theta + wrap180(next - theta);
        if (raw_next <= -180.0f) ++turns;
        else if (raw_next > 180.0f) --turns;
        theta = wrap180(raw_next);
    }
    int32_t theta_cdeg() const {
        int32_t c = round_to_i32(theta * 100.0f);
        return c <= -18000L ? c + 36000L : c;
    }
    int32_t omega_cdps() const { return round_to_i32(omega * 100.0f); }
};

static uint32_t rng = 99u;
static uint32_t rnd() {
    rng = rng * 1664525u + 1013904223u;
    return rng >> 8;
}
static double rnd_u() { return (double)(rnd() & 0xFFFFFF) / 16777216.0; }

static void atan2_accuracy() {
    double worst = 0;
    int n = 0;
    for (int i = 0; i < 400000; ++i) {
        int32_t y, x;
        if (i < 4 * 65536) {  // every angle of a circle of radius ~8000 LSB (1 g) and ~32767
            double a = (i % 65536) * (2 * PI / 65536.0);
            double rad = i < 2 * 65536 ? 8196.7 : 32767.0;
            if ((i / 65536) & 1) rad *= 0.37;
            y = (int32_t)lround(rad * sin(a));
            x = (int32_t)lround(rad * cos(a));
        } else {
            y = (int32_t)(rnd() % 65536) - 32768;
            x = (int32_t)(rnd() % 65536) - 32768;
            if ((i & 7) == 0) y = (int32_t)(rnd() % 65) - 32;  // small vectors
            if ((i & 7) == 1) x = (int32_t)(rnd() % 65) - 32;
        }
        if (x == 0 && y == 0) continue;
        double got = Estimator::atan2_q16(y, x) / 65536.0;
        CHECK(got > -180.0 && got <= 180.0);
        double err = fabs(wrap(got - atan2((double)y, (double)x) * 180.0 / PI));
        if (err > worst) worst = err;
        ++n;
    }
    // The corners: both signs of 0, the largest magnitudes.
    CHECK_EQ(Estimator::atan2_q16(0, 0), 0);
    CHECK_EQ(Estimator::atan2_q16(0, 5), 0);
    CHECK_EQ(Estimator::atan2_q16(0, -5), 180L * 65536);
    CHECK_EQ(Estimator::atan2_q16(7, 0), 90L * 65536);
    CHECK_EQ(Estimator::atan2_q16(-7, 0), -90L * 65536);
    CHECK_EQ(Estimator::atan2_q16(32768, 32768), 45L * 65536);
    CHECK_EQ(Estimator::atan2_q16(-32768, -32768), -135L * 65536);
    printf("  integer atan2: worst error %.4f degree over %d vectors\n", worst, n);
    CHECK(worst < 0.01);
}

static void rates_match_float() {
    // Every gyro reading: omega_dps is the float formula's, bit for bit;
    // omega_cdps is that rate rounded half away from zero, exactly (the
    // float formula it replaces rounded the ties of odd LSB counts either
    // way, by float error: at most 1 cdps apart, and only there).
    int wrong = 0, float_ties = 0;
    for (int32_t g = -32768; g <= 32767; ++g) {
        ImuRaw r = {{0, 0, 0}, {0, 0, 8000}};
        r.gyro[cfg::MOUNT_PITCH_AXIS] = (int16_t)g;
        Estimator e;
        RefEstimator f;
        e.update(r);
        f.update(r);
        long exact = llround((double)cfg::MOUNT_PITCH_SIGN * g * (double)cfg::GYRO_DPS_PER_LSB * 100.0);
        if (e.omega_cdps() != exact) ++wrong;
        if (e.omega_dps() != f.omega) ++wrong;
        long d = e.omega_cdps() - f.omega_cdps();
        if (d != 0) {
            ++float_ties;
            CHECK(d == 1 || d == -1);
        }
    }
    CHECK_EQ(wrong, 0);
    printf("  omega_cdps exact for every reading (%d float-rounded ties differ by 1 cdps)\n", float_ties);
}

static void ddps_exact() {
    // Telemetry's rate in 0.1 deg/s, for every gyro reading: the rate
    // rounded half away from zero, exactly; the float formula it replaces
    // (omega_dps() * 10 rounded) differs only at exact halves, by 1.
    int wrong = 0, float_ties = 0;
    for (int32_t g = -32768; g <= 32767; ++g) {
        ImuRaw r = {{0, 0, 0}, {0, 0, 8000}};
        r.gyro[cfg::MOUNT_PITCH_AXIS] = (int16_t)g;
        Estimator e;
        e.update(r);
        long exact = llround((double)cfg::MOUNT_PITCH_SIGN * g * (double)cfg::GYRO_DPS_PER_LSB * 10.0);
        if (e.omega_ddps() != exact) ++wrong;
        long d = e.omega_ddps() - (long)round_to_i32(e.omega_dps() * 10.0f);
        if (d != 0) {
            ++float_ties;
            CHECK(d == 1 || d == -1);
            double v = (double)cfg::MOUNT_PITCH_SIGN * g * (double)cfg::GYRO_DPS_PER_LSB * 10.0;
            CHECK_NEAR(fabs(v - trunc(v)), 0.5, 1e-6);
        }
    }
    CHECK_EQ(wrong, 0);
    printf("  omega_ddps exact for every reading (%d float-rounded halves differ by 1)\n", float_ties);
}

static void follows_float_reference() {
    double worst = 0;
    int32_t worst_cdeg = 0;
    for (int run = 0; run < 60; ++run) {
        Estimator e;
        RefEstimator f;
        if (run % 3 == 1) {
            float tau = (float)(0.001 + 10.0 * rnd_u() * rnd_u());
            e.set_tau(tau);
            f.set_tau(tau);
        }
        double truth = 360.0 * rnd_u() - 180.0, rate = 0;
        for (int i = 0; i < 3000; ++i) {
            // Rolls, rocking, standing, impacts: rate changes now and then,
            // accelerometer noise and the odd spike.
            if (rnd() % 200 == 0) rate = (rnd_u() - 0.5) * 1400.0;
            truth += rate * cfg::EST_DT_S;
            ImuRaw r = body_sample(truth + (rnd_u() - 0.5) * 2.0, rate + (rnd_u() - 0.5) * 4.0);
            if (rnd() % 100 == 0) r.accel[cfg::MOUNT_FWD_AXIS] = (int16_t)(rnd() % 65536 - 32768);
            e.update(r);
            f.update(r);
            double du = (e.theta_deg() - 360.0 * e.turns()) - (f.theta - 360.0 * f.turns);
            if (fabs(du) > worst) worst = fabs(du);
            int32_t dc = e.theta_cdeg() - f.theta_cdeg();
            if (dc > 18000) dc -= 36000;
            if (dc < -18000) dc += 36000;
            if (labs((long)dc) > worst_cdeg) worst_cdeg = labs((long)dc);
            CHECK(e.theta_cdeg() > -18000 && e.theta_cdeg() <= 18000);
            CHECK(labs((long)(e.omega_cdps() - f.omega_cdps())) <= 1);
        }
    }
    printf("  fixed point vs float: unwrapped angle within %.4f degree, theta_cdeg within %ld\n", worst,
           (long)worst_cdeg);
    CHECK(worst < 0.01);
    CHECK(worst_cdeg <= 1);
}

// Samples that come 8 % further apart than 1 / ODR (the chip's clock runs
// slow), integrated by their measured interval: the angle follows the
// truth; by the nominal interval it would fall behind by rate x 8 % x tau.
static void measured_interval() {
    Estimator e, nominal;
    e.set_tau(10.0f);  // the gyro's integration dominates
    nominal.set_tau(10.0f);
    const uint32_t dt_us = (uint32_t)lround(cfg::EST_DT_S * 1e6 * 1.08);
    const double rate = -100.0;
    double truth = 0, worst = 0, worst_nominal = 0;
    for (int i = 0; i < 300; ++i) {
        ImuRaw r = body_sample(truth, rate);
        e.update(r, dt_us);
        nominal.update(r);
        double err = fabs(wrap(e.theta_deg() - truth)), errn = fabs(wrap(nominal.theta_deg() - truth));
        if (err > worst) worst = err;
        if (errn > worst_nominal) worst_nominal = errn;
        truth = wrap(truth + rate * dt_us * 1e-6);
    }
    printf("  measured interval: worst error %.3f deg (nominal 1/ODR: %.3f deg)\n", worst, worst_nominal);
    CHECK(worst < 0.3);
    CHECK(worst_nominal > 5.0);
    // At exactly the nominal interval the step is the nominal one (to 1 in 10^6).
    CHECK_NEAR((double)e.step_q32(cfg::OUTER_PERIOD_US) / (cfg::GYRO_DPS_PER_LSB * cfg::OUTER_PERIOD_US * 1e-6 * 4294967296.0),
               1.0, 1e-5);
    // A gap (a time-out, a missed sample) integrates at most two periods.
    CHECK_EQ(e.step_q32(10 * cfg::OUTER_PERIOD_US), e.step_q32(2 * cfg::OUTER_PERIOD_US));
}

int main() {
    known_orientations();
    roll_through_180(-360.0, 2);
    roll_through_180(+300.0, -1);
    rate_sign();
    oscillation_across_180_does_not_count();
    tau_changes_alpha();
    atan2_accuracy();
    rates_match_float();
    ddps_exact();
    follows_float_reference();
    measured_interval();
    return test_report("estimator");
}
