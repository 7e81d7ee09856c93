// PID: the step response on a simple leg plant converges without overshoot
// beyond the spec's tolerance; the integral does not wind up under
// saturation; gain changes are bumpless; targets are clamped.
#include "check.h"
#include "w2r_config.h"
#include "w2r_pid.h"

using namespace w2r;

// Gearmotor leg: speed follows duty with a first-order lag. Nothing here is
// the HIL's model; it only has to be plausible enough to close the loop.
struct Plant {
    double deg = 0, dps = 0;
    double no_load_dps = 250.0;  // at full duty
    double tau_s = 0.03;
    bool blocked = false;
    void step(int duty, double dt) {
        double target = no_load_dps * duty / (double)cfg::PWM_MAX;
        dps += (target - dps) * dt / tau_s;
        if (blocked) dps = 0;
        deg += dps * dt;
    }
    int32_t counts(const cfg::LegCfg& L) const { return (int32_t)floor(deg * L.counts_per_deg); }
};

static const double DT = cfg::INNER_PERIOD_US * 1e-6;

static void step_response(int32_t target) {
    const cfg::LegCfg& L = cfg::LEGS[0];
    Pid pid;
    pid.configure(cfg::PIDS[0], L);
    Plant p;
    int32_t start = 0, peak_over = 0;
    int max_duty = 0;
    for (int i = 0; i < (int)(3.0 / DT); ++i) {
        int32_t c = p.counts(L);
        int d = pid.update(target, c);
        if (d > max_duty) max_duty = d;
        if (d < -max_duty) max_duty = -d;
        p.step(d, DT);
        int32_t over = target > start ? c - target : target - c;
        if (over > peak_over) peak_over = over;
    }
    int32_t e = target - p.counts(L);
    CHECK(e <= L.tolerance_counts && e >= -L.tolerance_counts);
    CHECK(peak_over <= L.tolerance_counts);
    CHECK(max_duty <= cfg::DUTY_LIMIT_PWM);
    CHECK_EQ(max_duty, pid.output_limit());  // a big step saturates
    printf("  step to %ld: final error %ld counts, overshoot %ld counts\n", (long)target, (long)e, (long)peak_over);
}

static void no_windup_while_saturated() {
    const cfg::LegCfg& L = cfg::LEGS[0];
    Pid pid;
    pid.configure(cfg::PIDS[0], L);
    // Blocked leg, big error: the output saturates at once, so the integral
    // must not move at all.
    for (int i = 0; i < 2000; ++i) {
        int d = pid.update(1000, 0);
        CHECK_EQ(d, pid.output_limit());
    }
    CHECK_EQ(pid.integral_q20(), 0);

    // Small error the P term cannot close (a load): the integral grows but
    // stops at integral_limit.
    Pid q;
    q.configure(cfg::PIDS[0], L);
    int32_t lim = (int32_t)lround(cfg::PIDS[0].integral_limit * cfg::PWM_MAX * 1048576.0);
    for (int i = 0; i < 20000; ++i) q.update(10, 0);
    CHECK(q.integral_q20() <= lim && q.integral_q20() >= lim - 2);
    // The output is P + the clamped integral, still inside the limit.
    int d = q.update(10, 0);
    int32_t expect = (q.kp_q12() * 10 + (q.integral_q20() >> 8) + 2048) >> 12;
    CHECK_EQ(d, expect > q.output_limit() ? q.output_limit() : expect);

    // Released after a long saturated push, the leg does not overshoot
    // beyond tolerance (no stored-up integral).
    Plant p;
    p.blocked = true;
    Pid r;
    r.configure(cfg::PIDS[0], L);
    for (int i = 0; i < 2000; ++i) {
        int dd = r.update(800, p.counts(L));
        p.step(dd, DT);
    }
    p.blocked = false;
    int32_t peak = 0;
    for (int i = 0; i < 3000; ++i) {
        int32_t c = p.counts(L);
        if (c - 800 > peak) peak = c - 800;
        p.step(r.update(800, c), DT);
    }
    CHECK(peak <= L.tolerance_counts);
}

static void derivative_on_measurement_and_bumpless() {
    const cfg::LegCfg& L = cfg::LEGS[0];
    Pid pid;
    pid.configure(cfg::PIDS[0], L);
    pid.update(20, 0);
    int a = pid.update(20, 0);
    // A target step changes the output only by the P term.
    int b = pid.update(40, 0);
    int32_t dp = (pid.kp_q12() * 20 + 2048) >> 12;
    CHECK(b - a >= dp - 1 && b - a <= dp + 1);

    // Gain change: the output stays where it was (as long as the change of
    // the P term fits inside the integral limit, which absorbs it).
    int before = pid.update(40, 0);
    cfg::PidCfg g = cfg::PIDS[0];
    g.kp *= 1.25f;
    pid.configure(g, L);
    int after = pid.update(40, 0);
    CHECK(after - before >= -1 && after - before <= 1);
}

static void clamps() {
    const cfg::LegCfg& L = cfg::LEGS[0];
    Pid pid;
    pid.configure(cfg::PIDS[0], L);
    CHECK_EQ(pid.clamp_target(100000), L.max_counts);
    CHECK_EQ(pid.clamp_target(-100000), L.min_counts);
    // Output limit is the smaller of the parameter and DUTY_LIMIT_PWM.
    cfg::PidCfg g = cfg::PIDS[0];
    g.output_limit = 0.1f;
    pid.configure(g, L);
    CHECK_EQ(pid.output_limit(), 26);
    g.output_limit = 1.0f;
    pid.configure(g, L);
    CHECK_EQ(pid.output_limit(), cfg::DUTY_LIMIT_PWM);
    // Extreme gains and errors never overflow (UBSan watches this).
    g.kp = 2.0f;
    g.ki = 5.0f;
    g.kd = 0.1f;
    g.integral_limit = 1.0f;
    pid.configure(g, L);
    for (int i = 0; i < 100; ++i) {
        int d = pid.update(L.max_counts, (i & 1) ? -2000000000L : 2000000000L);
        CHECK(d >= -pid.output_limit() && d <= pid.output_limit());
    }
}

int main() {
    step_response(600);
    step_response(1227);
    step_response(-273);
    no_windup_while_saturated();
    derivative_on_measurement_and_bumpless();
    clamps();
    return test_report("pid");
}
