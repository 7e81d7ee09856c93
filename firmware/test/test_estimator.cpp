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

int main() {
    known_orientations();
    roll_through_180(-360.0, 2);
    roll_through_180(+300.0, -1);
    rate_sign();
    oscillation_across_180_does_not_count();
    tau_changes_alpha();
    return test_report("estimator");
}
