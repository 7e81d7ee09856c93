// PID: the step response on a simple leg plant converges without overshoot
// beyond the spec's tolerance; the integral does not wind up under
// saturation; gain changes are bumpless; the deadband idles a leg near its
// target with the integral held.
#include <string.h>

#include <new>

#include "check.h"
#include "w2r_config.h"
#include "w2r_estimator.h"  // round_to_i32, for the reference
#include "w2r_pid.h"

using namespace w2r;

// ---- reference: the PID as first written (plain int32 arithmetic, 32x32
// multiplies), kept to prove that the AVR-sized update() computes exactly
// the same outputs and integral for any gains, targets and measurements.
class RefPid {
public:
    RefPid();
    void configure(const cfg::PidCfg& g, const cfg::LegCfg& leg);
    void reset();
    int16_t update(int32_t target_counts, int32_t measured_counts);
    int32_t clamp_target(int32_t target_counts) const;
    int16_t output_limit() const { return out_lim_; }
    int32_t integral_q20() const { return i_q20_; }
    int32_t kp_q12() const { return kp_q12_; }
    int32_t ki_q20() const { return ki_q20_; }
    int32_t kd_q12() const { return kd_q12_; }
    int32_t deadband() const { return db_; }

private:
    int32_t kp_q12_, ki_q20_, kd_q12_;
    int32_t e_cap_p_, e_cap_i_, d_cap_;
    int32_t i_q20_, i_lim_q20_;
    int32_t min_counts_, max_counts_;
    int32_t prev_meas_;
    int32_t steps_[64];  // per-tick differences, newest last (the derivative window)
    int32_t n_;
    int32_t last_err_;
    int32_t db_;
    int16_t out_lim_;
    int16_t out_;
    bool primed_;
};
namespace ref {
// Any term beyond twice full scale saturates the output anyway; capping the
// factors so products stay below this keeps the sum inside int32.
const int32_t TERM_CAP_Q12 = (int32_t)cfg::PWM_MAX * 2L * 4096L;
const int32_t ERR_CAP = 8191;   // counts; several times any leg's travel
const int32_t K_CAP = 1L << 24;  // largest native gain we keep
// A count this far out is a broken encoder, not a position; clamping it
// keeps target - measured and the derivative difference inside int32.
const int32_t MEAS_CAP = 1L << 24;
// Per-tick measured difference cap: 32 ticks (the longest window the spec
// allows) of it still sum inside int16.
const int32_t D_STEP_CAP = 1023;

int32_t clamp32(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : v > hi ? hi : v; }

int32_t native(float v) {
    if (!(v > 0)) return 0;  // also NaN
    int32_t k = round_to_i32(v);
    return k > K_CAP ? K_CAP : k;
}

int32_t cap_for(int32_t k, int32_t term_cap) {
    if (k <= 0) return ERR_CAP;
    int32_t c = term_cap / k + 1;
    return c > ERR_CAP ? ERR_CAP : c;
}
}  // namespace ref
using namespace ref;

RefPid::RefPid()
    : kp_q12_(0), ki_q20_(0), kd_q12_(0), e_cap_p_(ERR_CAP), e_cap_i_(ERR_CAP), d_cap_(ERR_CAP),
      i_q20_(0), i_lim_q20_(0), min_counts_(0), max_counts_(0), prev_meas_(0), n_(1), last_err_(0),
      db_(0), out_lim_(0), out_(0), primed_(false) {}

void RefPid::configure(const cfg::PidCfg& g, const cfg::LegCfg& leg) {
    const float pwm_per_deg = (float)cfg::PWM_MAX / leg.counts_per_deg;  // duty 1.0 = PWM_MAX
    const float tick_s = (float)cfg::INNER_PERIOD_US * 1e-6f;
    int32_t old_p = kp_q12_ * clamp32(last_err_, -e_cap_p_, e_cap_p_);

    kp_q12_ = native(g.kp * pwm_per_deg * 4096.0f);
    ki_q20_ = native(g.ki * pwm_per_deg * tick_s * 1048576.0f);
    int32_t n = leg.d_window_ticks < 1 ? 1 : leg.d_window_ticks;
    if (n != n_) {
        n_ = n;
        for (int i = 0; i < 64; ++i) steps_[i] = 0;
    }
    kd_q12_ = native(g.kd * pwm_per_deg / (tick_s * (float)n) * 4096.0f);
    e_cap_p_ = cap_for(kp_q12_, TERM_CAP_Q12);
    d_cap_ = cap_for(kd_q12_, TERM_CAP_Q12);

    float lim = g.output_limit * (float)cfg::PWM_MAX;
    int32_t ol = lim > 0 ? round_to_i32(lim) : 0;
    out_lim_ = (int16_t)(ol > cfg::DUTY_LIMIT_PWM ? cfg::DUTY_LIMIT_PWM : ol);
    float il = g.integral_limit * (float)cfg::PWM_MAX * 1048576.0f;
    i_lim_q20_ = il > 0 ? (il > 1.0e9f ? 1000000000L : round_to_i32(il)) : 0;  // headroom for i + step
    e_cap_i_ = cap_for(ki_q20_, i_lim_q20_ > 0 ? i_lim_q20_ : 1);

    min_counts_ = leg.min_counts;
    max_counts_ = leg.max_counts;
    // deadband: round half up in float, at most the leg's tolerance
    float db = g.deadband_deg * leg.counts_per_deg + 0.5f;
    db_ = db >= 1.0f ? (int32_t)floorf(db) : 0;
    if (db_ > leg.tolerance_counts) db_ = leg.tolerance_counts;

    if (primed_) {
        // Bumpless: whatever the proportional term gained or lost with the
        // new kp, the integral gives back (as far as its limit allows).
        int32_t new_p = kp_q12_ * clamp32(last_err_, -e_cap_p_, e_cap_p_);
        int32_t shift = clamp32(old_p - new_p, -TERM_CAP_Q12, TERM_CAP_Q12);
        i_q20_ = clamp32(i_q20_ + shift * 256L, -i_lim_q20_, i_lim_q20_);
    } else {
        i_q20_ = clamp32(i_q20_, -i_lim_q20_, i_lim_q20_);
    }
}

void RefPid::reset() {
    i_q20_ = 0;
    last_err_ = 0;
    out_ = 0;
    primed_ = false;
}

int32_t RefPid::clamp_target(int32_t t) const { return clamp32(t, min_counts_, max_counts_); }

int16_t RefPid::update(int32_t target_counts, int32_t measured) {
    measured = clamp32(measured, -MEAS_CAP, MEAS_CAP);
    if (!primed_) {
        prev_meas_ = measured;  // no derivative kick on the first tick
        for (int i = 0; i < 64; ++i) steps_[i] = 0;
        primed_ = true;
    }
    int32_t e = clamp32(clamp_target(target_counts) - measured, -ERR_CAP, ERR_CAP);
    // The measured motion over the last n_ ticks, each tick's share capped.
    for (int i = 0; i < 63; ++i) steps_[i] = steps_[i + 1];
    steps_[63] = clamp32(measured - prev_meas_, -D_STEP_CAP, D_STEP_CAP);
    int32_t moved = 0;
    for (int i = 64 - n_; i < 64; ++i) moved += steps_[i];
    int32_t dm = clamp32(moved, -d_cap_, d_cap_);
    prev_meas_ = measured;
    last_err_ = e;
    if (db_ > 0 && e >= -db_ && e <= db_) {  // idle; the integral as it was
        out_ = 0;
        return 0;
    }

    int32_t p = kp_q12_ * clamp32(e, -e_cap_p_, e_cap_p_);
    int32_t d = kd_q12_ * dm;
    int32_t base = p - d;
    int32_t lim_q12 = (int32_t)out_lim_ * 4096L;

    int32_t i_next = clamp32(i_q20_ + ki_q20_ * clamp32(e, -e_cap_i_, e_cap_i_), -i_lim_q20_, i_lim_q20_);
    int32_t u_next = base + (i_next >> 8);
    bool winds_up = (e > 0 && u_next > lim_q12 && i_next > i_q20_) || (e < 0 && u_next < -lim_q12 && i_next < i_q20_);
    if (!winds_up) i_q20_ = i_next;

    int32_t u = (base + (i_q20_ >> 8) + 2048) >> 12;  // round to PWM steps
    out_ = (int16_t)clamp32(u, -out_lim_, out_lim_);
    return out_;
}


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
    const int32_t far = (int32_t)(30.0f * L.counts_per_deg);  // inside the range: update() takes it as it is
    for (int i = 0; i < 2000; ++i) {
        int dd = r.update(far, p.counts(L));
        p.step(dd, DT);
    }
    p.blocked = false;
    int32_t peak = 0;
    for (int i = 0; i < 3000; ++i) {
        int32_t c = p.counts(L);
        if (c - far > peak) peak = c - far;
        p.step(r.update(far, c), DT);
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

// Before configure() a Pid is a motor off: no gains, no limit, no output
// and no band, whatever is asked of it, reset included. Its window reads 0:
// the Pid is all zero until configure() (w2r_pid.h), which sets 1 or more;
// the Controller configures each leg's Pid when it is built, so the link
// never reads the 0 back. A local one (not zeroed static storage) too:
// filled with garbage first, then built in it.
static void unconfigured_is_off() {
    alignas(Pid) unsigned char raw[sizeof(Pid)];
    memset(raw, 0xA5, sizeof raw);
    Pid& pid = *new (raw) Pid;
    CHECK_EQ(pid.last_output(), 0);
    CHECK_EQ(pid.integral_q20(), 0);
    CHECK_EQ(pid.output_limit(), 0);
    CHECK_EQ(pid.kp_q12(), 0);
    CHECK_EQ(pid.ki_q20(), 0);
    CHECK_EQ(pid.kd_q12(), 0);
    CHECK_EQ(pid.d_window(), 0);
    CHECK_EQ(pid.deadband_counts(), 0);
    CHECK_EQ(pid.update(3000, 0), 0);
    CHECK_EQ(pid.update(-3000, 100), 0);
    CHECK_EQ(pid.integral_q20(), 0);
    pid.reset();
    CHECK_EQ(pid.update(3000, -5000), 0);
    CHECK_EQ(pid.update(-3000, 5000), 0);
    CHECK_EQ(pid.last_output(), 0);
    CHECK_EQ(pid.integral_q20(), 0);
    CHECK_EQ(pid.d_window(), 0);
}

// Native gains are the nearest count: 0.6 of one is one, 0.4 is none.
static void gains_round_to_the_nearest_count() {
    const cfg::LegCfg& L = cfg::LEGS[0];
    const float per_q12 = (float)cfg::PWM_MAX / L.counts_per_deg * 4096.0f;
    const float per_q20 = (float)cfg::PWM_MAX / L.counts_per_deg * ((float)cfg::INNER_PERIOD_US * 1e-6f) * 1048576.0f;
    const float v[4] = {0.4f, 0.6f, 1.4f, 1.6f};
    const int32_t want[4] = {0, 1, 1, 2};
    for (int j = 0; j < 4; ++j) {
        cfg::PidCfg g = cfg::PIDS[0];
        g.kp = v[j] / per_q12;
        g.ki = v[j] / per_q20;
        Pid pid;
        pid.configure(g, L);
        CHECK_EQ(pid.kp_q12(), want[j]);
        CHECK_EQ(pid.ki_q20(), want[j]);
    }
}

// Saturation is decided on the unrounded sum, half a PWM step below the
// limit: one Q12 count further down, the output rounds to one step less.
// P only, kp 171 (Q12) x e 3581 = 150 x 4096 - 2049; 128 x 4784 = - 2048.
static void saturation_edge() {
    const cfg::LegCfg& L = cfg::LEGS[0];
    cfg::PidCfg g = cfg::PIDS[0];
    g.ki = 0;
    g.kd = 0;
    g.deadband_deg = 0;
    g.output_limit = 150.0f / (float)cfg::PWM_MAX;
    const float per_q12 = (float)cfg::PWM_MAX / L.counts_per_deg * 4096.0f;
    const int32_t kp[2] = {171, 128}, e[2] = {3581, 4784}, want[2] = {149, 150};
    for (int j = 0; j < 2; ++j) {
        g.kp = ((float)kp[j] + 0.25f) / per_q12;
        Pid pid;
        pid.configure(g, L);
        CHECK_EQ(pid.kp_q12(), kp[j]);
        CHECK_EQ(pid.output_limit(), 150);
        CHECK_EQ(kp[j] * e[j] - 150L * 4096L, j == 0 ? -2049 : -2048);
        pid.update(0, 0);
        CHECK_EQ(pid.update(e[j], 0), want[j]);
        pid.reset();
        pid.update(0, 0);
        CHECK_EQ(pid.update(-e[j], 0), -149);  // below zero the tie rounds up too
    }
}

// Anti-windup keeps an integral step that brings the output exactly to its
// limit, and refuses the next one; both sides. I only: ki 1024 (Q20) x e 1024
// is 2^20 a tick, so after 150 ticks i >> 8 is 150 x 4096, the limit in Q12.
// The smallest step, ki 1 x e 1, counts too.
static void integral_to_the_limit_exactly() {
    const cfg::LegCfg& L = cfg::LEGS[0];
    const float per_q20 = (float)cfg::PWM_MAX / L.counts_per_deg * ((float)cfg::INNER_PERIOD_US * 1e-6f) * 1048576.0f;
    cfg::PidCfg g = cfg::PIDS[0];
    g.kp = 0;
    g.kd = 0;
    g.deadband_deg = 0;
    g.integral_limit = 1.0f;
    g.output_limit = 150.0f / (float)cfg::PWM_MAX;
    for (int32_t sign = -1; sign <= 1; sign += 2) {
        g.ki = 1024.25f / per_q20;
        Pid pid;
        pid.configure(g, L);
        CHECK_EQ(pid.ki_q20(), 1024);
        int16_t out = 0;
        for (int t = 1; t <= 150; ++t) out = pid.update(sign * 1024, 0);
        CHECK_EQ(pid.integral_q20(), sign * 150L * 1048576L);
        CHECK_EQ(out, sign * 150);
        CHECK_EQ(pid.update(sign * 1024, 0), sign * 150);
        CHECK_EQ(pid.integral_q20(), sign * 150L * 1048576L);  // the 151st would wind up
        pid.reset();
        CHECK_EQ(pid.last_output(), 0);
        CHECK_EQ(pid.integral_q20(), 0);
        g.ki = 1.25f / per_q20;
        pid.configure(g, L);
        CHECK_EQ(pid.ki_q20(), 1);
        pid.update(sign, 0);
        CHECK_EQ(pid.integral_q20(), sign);
    }
    // an integral limit of one count (0.75 of one, rounded) still holds one
    g.ki = 1024.25f / per_q20;
    g.integral_limit = 0.75f / ((float)cfg::PWM_MAX * 1048576.0f);
    Pid tiny;
    tiny.configure(g, L);
    tiny.update(1024, 0);
    CHECK_EQ(tiny.integral_q20(), 1);
    // One tick's integral step is capped at the limit plus one gain step
    // (the error cap that keeps ki x e inside int32), for every ki, the
    // least (1 in Q20) included: from the negative limit a full-scale error
    // brings the integral to at most ki above zero, never across to the
    // other limit in one tick. The reference agrees.
    g.integral_limit = 100.25f / ((float)cfg::PWM_MAX * 1048576.0f);
    const int32_t kis[] = {1, 2, 7, 100};
    for (uint8_t i = 0; i < 4; ++i) {
        g.ki = ((float)kis[i] + 0.25f) / per_q20;
        Pid pid;
        RefPid ref;
        pid.configure(g, L);
        ref.configure(g, L);
        CHECK_EQ(pid.ki_q20(), kis[i]);
        for (int t = 0; t < 200; ++t) {
            pid.update(-1000, 0);
            ref.update(-1000, 0);
        }
        CHECK_EQ(pid.integral_q20(), -100);
        CHECK_EQ(pid.update(8191, 0), ref.update(8191, 0));
        CHECK(pid.integral_q20() > 0 && pid.integral_q20() <= kis[i]);
        CHECK_EQ(pid.integral_q20(), ref.integral_q20());
    }
}

static void clamps() {
    const cfg::LegCfg& L = cfg::LEGS[0];
    Pid pid;
    pid.configure(cfg::PIDS[0], L);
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

// A leg creeping toward its target: the encoder steps one count every 12
// ticks (~6 deg/s at the spec's decoding), a quantised slow ramp. Returns
// the largest tick-to-tick duty change and the mean duty over the creep.
static int creep(const cfg::LegCfg& L, double* mean_duty) {
    Pid pid;
    pid.configure(cfg::PIDS[0], L);
    const int32_t target = 300, start = 280;
    int prev = 0, worst = 0;
    long sum = 0, n = 0;
    for (int i = 0; i < 20 * 12; ++i) {
        int32_t meas = start + i / 12;
        int d = pid.update(target, meas);
        if (i >= 40) {  // past the first window: the rate is established
            int step = d > prev ? d - prev : prev - d;
            if (step > worst) worst = step;
            sum += d;
            ++n;
        }
        prev = d;
    }
    *mean_duty = (double)sum / (double)n;
    return worst;
}

static void creeping_leg_is_smooth() {
    const cfg::LegCfg& L = cfg::LEGS[0];
    CHECK(L.d_window_ticks > 1);
    double mean_w = 0, mean_1 = 0;
    int smooth = creep(L, &mean_w);
    cfg::LegCfg one = L;
    one.d_window_ticks = 1;  // differencing over one tick: the unfiltered rate
    int raw = creep(one, &mean_1);
    Pid pid;
    pid.configure(cfg::PIDS[0], L);
    Pid pid1;
    pid1.configure(cfg::PIDS[0], one);
    // A count moves P by kp and the windowed D by kd / N (+1 for rounding).
    int bound = (int)((pid.kp_q12() + pid.kd_q12()) / 4096) + 2;
    printf("  creeping leg (1 count / 12 ticks): largest duty step %d PWM with a %u-tick derivative window "
           "(bound %d), %d over one tick; mean duty %.1f vs %.1f\n",
           smooth, (unsigned)L.d_window_ticks, bound, raw, mean_w, mean_1);
    CHECK(smooth <= bound);
    // The one-tick difference is the chatter the window removes.
    CHECK(raw >= (int)(pid1.kd_q12() / 4096) - 1);
    CHECK(smooth * 3 <= raw);
    // Smoothing keeps the damping: the mean duty over the creep (P and the
    // D of the mean rate) is the same as without the window.
    CHECK(mean_w - mean_1 < 1.0 && mean_1 - mean_w < 1.0);
}

// The AVR-sized update() against the reference, step for step: random
// gains (across and beyond the parameter ranges, so both multiply paths
// and every cap are exercised), targets, measurements (up to broken-encoder
// extremes), gain changes mid-run (bumpless paths) and resets.
static uint32_t rng_state = 12345u;
static uint32_t rnd() {
    rng_state = rng_state * 1664525u + 1013904223u;
    return rng_state >> 8;
}
static float rnd_f(float lo, float hi) { return lo + (hi - lo) * (float)(rnd() & 0xFFFF) / 65535.0f; }
static int32_t rnd_i(int32_t lo, int32_t hi) { return lo + (int32_t)(rnd() % (uint32_t)(hi - lo + 1)); }

static cfg::PidCfg rnd_gains() {
    cfg::PidCfg g;
    bool wild = (rnd() & 3) == 0;  // beyond the parameter ranges too
    g.kp = rnd_f(0, wild ? 50.0f : 2.0f);
    g.ki = rnd_f(0, wild ? 200.0f : 5.0f);
    g.kd = rnd_f(0, wild ? 5.0f : 0.1f);
    g.output_limit = rnd_f(0, wild ? 1.0f : 0.59f);
    g.integral_limit = rnd_f(0, 1.0f);
    // half the runs without a band; beyond the tolerance too (clamped to it)
    g.deadband_deg = (rnd() & 1) ? 0.0f : rnd_f(0, wild ? 5.0f : 2.0f);
    switch (rnd() % 8) {
        case 0: g.kp = 0; break;
        case 1: g.ki = 0; break;
        case 2: g.kd = 0; break;
        case 3: g.output_limit = 0; break;
        case 4: g.integral_limit = 0; break;
        default: break;
    }
    return g;
}

static void matches_reference() {
    long steps = 0, saturated = 0, inside = 0, banded = 0;
    for (int run = 0; run < 400; ++run) {
        // The spec's legs first, then derivative windows from 1 tick to the longest kept.
        cfg::LegCfg L = cfg::LEGS[run % cfg::LEG_COUNT];
        // (0, which the spec never gives, is one tick)
        if (run >= 4) L.d_window_ticks = (uint8_t)rnd_i(0, cfg::PID_D_WINDOW_MAX);
        cfg::PidCfg g = run < 4 ? cfg::PIDS[run % cfg::LEG_COUNT] : rnd_gains();
        Pid pid;
        RefPid ref;
        pid.configure(g, L);
        ref.configure(g, L);
        CHECK_EQ(pid.kp_q12(), ref.kp_q12());
        CHECK_EQ(pid.ki_q20(), ref.ki_q20());
        CHECK_EQ(pid.kd_q12(), ref.kd_q12());
        CHECK_EQ(pid.output_limit(), ref.output_limit());
        CHECK_EQ(pid.deadband_counts(), ref.deadband());
        int32_t meas = rnd_i(L.min_counts, L.max_counts), target = rnd_i(L.min_counts, L.max_counts);
        for (int i = 0; i < 1500; ++i) {
            uint32_t r = rnd() % 1000;
            if (r < 5) target = rnd_i(L.min_counts - 500, L.max_counts + 500);
            else if (r < 7) target = (int32_t)(rnd() << 8) ^ (int32_t)rnd();  // anything
            // A leg that moves a few counts per tick, sometimes jumps, now
            // and then a broken encoder.
            if (r < 3) meas = (int32_t)(rnd() << 8) ^ (int32_t)rnd();
            else if (r < 10) meas = rnd_i(-20000, 20000);
            else meas += rnd_i(-6, 6) + (target > meas ? 2 : -2);
            if (r >= 990) {
                // new gains, now and then a new window (it starts empty)
                if (r >= 996 && run >= 4) L.d_window_ticks = (uint8_t)rnd_i(0, cfg::PID_D_WINDOW_MAX);
                cfg::PidCfg g2 = rnd_gains();
                pid.configure(g2, L);
                ref.configure(g2, L);
            } else if (r == 989) {
                pid.reset();
                ref.reset();
            }
            // the gait engine's clamp (its targets are in range), the reference's own
            int16_t a = pid.update(ref.clamp_target(target), meas), b = ref.update(target, meas);
            CHECK_EQ(a, b);
            CHECK_EQ(pid.integral_q20(), ref.integral_q20());
            if (a != b || pid.integral_q20() != ref.integral_q20()) {
                fprintf(stderr, "  run %d step %d: target %ld meas %ld\n", run, i, (long)target, (long)meas);
                return;
            }
            ++steps;
            if (a == pid.output_limit() || a == -pid.output_limit()) ++saturated;
            else ++inside;
            int32_t e = ref.clamp_target(target) - meas;
            if (pid.deadband_counts() > 0 && e >= -pid.deadband_counts() && e <= pid.deadband_counts()) ++banded;
        }
    }
    printf("  matches the reference: %ld steps (%ld saturated, %ld inside the limits, %ld in a deadband)\n", steps,
           saturated, inside, banded);
    CHECK(saturated > 1000 && inside > 1000 && banded > 1000);
}

// P only, every error from -ERR_CAP to +ERR_CAP: hits the rounding ties
// ((sum + 2048) a multiple of 4096) and both saturation edges exactly.
static void rounding_sweep() {
    int ties = 0;
    for (int k = 0; k < 60; ++k) {
        const cfg::LegCfg& L = cfg::LEGS[0];
        cfg::PidCfg g = cfg::PIDS[0];
        g.ki = 0;
        g.kd = 0;
        g.kp = k < 20 ? 0.002f * (float)(k + 1) : rnd_f(0, 2.0f);
        g.output_limit = k % 3 == 0 ? 0.59f : rnd_f(0, 0.59f);
        Pid pid;
        RefPid ref;
        pid.configure(g, L);
        ref.configure(g, L);
        for (int32_t m = -8300; m <= 8300; ++m) {
            int16_t a = pid.update(0, m), b = ref.update(0, m);
            if (a != b) {
                CHECK_EQ(a, b);
                fprintf(stderr, "  kp_q12 %ld meas %ld\n", (long)pid.kp_q12(), (long)m);
                return;
            }
            if (((pid.kp_q12() * (int64_t)m) & 4095) == 2048) ++ties;
        }
    }
    printf("  rounding sweep matches the reference (%d exact ties)\n", ties);
    CHECK(ties > 100);
}

// The deadband (pid.<leg>.deadband_deg): converted to counts as w2r-codegen
// reports it; within it the output is 0 and the integral neither grows nor
// is cleared; outside it the PID is the one without a band, integral and
// all; a band of 0 is no band (zero error still outputs the integral).
static void deadband() {
    const cfg::LegCfg& L = cfg::LEGS[0];
    cfg::PidCfg g = cfg::PIDS[0];
    g.kd = 0;  // the derivative term left out, so each output below is P + I
    g.deadband_deg = 1.5f;
    Pid pid;
    pid.configure(g, L);
    const int32_t db = (int32_t)floorf(1.5f * L.counts_per_deg + 0.5f);
    CHECK_EQ(pid.deadband_counts(), db);
    CHECK(db > 1 && db <= L.tolerance_counts);
    // A load the P term cannot hold: half a band outside it, below the
    // clamp, so the integral builds up.
    const int32_t target = 300;
    for (int i = 0; i < 400; ++i) pid.update(target, target - (db + db / 2));
    int32_t held = pid.integral_q20();
    CHECK(held > 0);
    // Inside the band, both edges included: idle, the integral held.
    for (int32_t e = -db; e <= db; ++e) {
        for (int k = 0; k < 50; ++k) CHECK_EQ(pid.update(target, target - e), 0);
        CHECK_EQ(pid.last_output(), 0);
        CHECK_EQ(pid.integral_q20(), held);
    }
    // One count outside: P + the held integral (plus this tick's step).
    int d = pid.update(target, target - (db + 1));
    CHECK(d > 0);
    int32_t expect = (pid.kp_q12() * (db + 1) + (pid.integral_q20() >> 8) + 2048) >> 12;
    CHECK_EQ(d, expect > pid.output_limit() ? pid.output_limit() : expect);
    CHECK(pid.integral_q20() >= held);
    int dn = pid.update(target, target + db + 1);
    CHECK(dn != 0);
    // At most the leg's tolerance: an idle leg inside the band is reached.
    g.deadband_deg = 20.0f;
    pid.configure(g, L);
    CHECK_EQ(pid.deadband_counts(), L.tolerance_counts);
    // Below half a count: no band.
    g.deadband_deg = 0.4f / L.counts_per_deg;
    pid.configure(g, L);
    CHECK_EQ(pid.deadband_counts(), 0);
    // Off: zero error still outputs the integral a load needs.
    g.deadband_deg = 0;
    Pid off;
    off.configure(g, L);
    for (int i = 0; i < 400; ++i) off.update(target, target - (db + db / 2));
    CHECK(off.update(target, target) > 0);
    // A band set at run time on a running leg: idle at once (a configure
    // keeps the integral), and back off it drives again.
    g.deadband_deg = 1.5f;
    off.configure(g, L);
    CHECK_EQ(off.update(target, target), 0);
    g.deadband_deg = 0;
    off.configure(g, L);
    CHECK(off.update(target, target) > 0);
    printf("  deadband 1.5 deg = %ld counts: idle inside, integral held at %ld\n", (long)db, (long)held);
}

// A step response with the band: the leg settles inside it and the motor
// is left idle, where without a band it holds with a small duty.
static void deadband_step_response() {
    const cfg::LegCfg& L = cfg::LEGS[0];
    cfg::PidCfg g = cfg::PIDS[0];
    g.deadband_deg = 1.5f;
    Pid pid;
    pid.configure(g, L);
    Plant p;
    const int32_t target = (int32_t)(22.0f * L.counts_per_deg);
    int d = 0;
    for (int i = 0; i < (int)(3.0 / DT); ++i) {
        d = pid.update(target, p.counts(L));
        p.step(d, DT);
    }
    int32_t e = target - p.counts(L);
    CHECK(e <= pid.deadband_counts() && e >= -pid.deadband_counts());
    CHECK_EQ(d, 0);
}

// A jump of more than 1023 counts in one tick is a broken or glitching
// encoder: the derivative takes 1023 of it (the cap that keeps 32 ticks'
// sum inside int16). ID with a one-tick window, the leg far from its target
// so the error sits at its cap whatever the jump (the integral the same
// after any jump): the output is (i >> 8) - kd 1023 in Q12, over gains that
// move the rounding point so one count of the derivative shows, inside the
// output limit.
static int16_t id_out(int32_t i_q20, int32_t kd_q12, int32_t moved) {
    return (int16_t)(((i_q20 >> 8) - kd_q12 * moved + 2048) >> 12);
}

static void derivative_step_cap() {
    cfg::LegCfg L = cfg::LEGS[0];
    L.d_window_ticks = 1;
    const float pwm_per_deg = (float)cfg::PWM_MAX / L.counts_per_deg;
    const float tick_s = (float)cfg::INNER_PERIOD_US * 1e-6f;
    const int32_t far = 20000;  // counts past the target: e = -8191 (its cap) before and after any jump
    int seen = 0, resolved = 0;
    for (int32_t q = 1; q <= 200; ++q) {
        for (int32_t k = 97; k <= 113; k += 4) {
            cfg::PidCfg g = cfg::PIDS[0];
            g.kp = 0;
            g.ki = ((float)q + 0.25f) / (pwm_per_deg * tick_s * 1048576.0f);
            g.kd = ((float)k + 0.25f) * tick_s / (pwm_per_deg * 4096.0f);
            g.output_limit = 0.59f;
            g.integral_limit = 1.0f;
            g.deadband_deg = 0;
            const int32_t jumps[3] = {1022, 1023, 5000};
            int32_t i_q20 = 0;
            for (int j = 0; j < 3; ++j) {
                Pid pid;
                pid.configure(g, L);
                CHECK_EQ(pid.ki_q20(), q);
                CHECK_EQ(pid.kd_q12(), k);
                pid.update(0, far);
                int16_t out = pid.update(0, far + jumps[j]);
                i_q20 = pid.integral_q20();
                CHECK_EQ(i_q20, -2 * 8191 * q);
                CHECK_EQ(out, id_out(i_q20, k, jumps[j] > 1023 ? 1023 : jumps[j]));
            }
            CHECK(id_out(i_q20, k, 1024) > -(int16_t)(0.59f * cfg::PWM_MAX));  // inside the output limit
            ++seen;
            resolved += id_out(i_q20, k, 1023) != id_out(i_q20, k, 1024);
        }
    }
    printf("  derivative step cap: %d gains, %d of them tell 1023 counts from 1024\n", seen, resolved);
    CHECK(seen == 1000 && resolved > 5);
}

// The orders a user can call a Pid in, not only configure-then-update: the
// gait engine updates every leg each tick, the link's parameter set
// configures a running (primed) or a just-reset (unprimed) leg, a fault
// resets it, and a Pid can be updated before its first configure. Every
// order of up to five calls of configure (two gain sets, the second with
// another derivative window and band), reset and a burst of updates, from a
// fresh Pid, step for step against the reference: the outputs, the integral
// and the parameter readback (the gains, window, band and output limit the
// link reads back) agree after every call.
static bool readback_matches(const Pid& pid, const RefPid& ref, uint8_t window, int16_t last_out) {
    return pid.kp_q12() == ref.kp_q12() && pid.ki_q20() == ref.ki_q20() && pid.kd_q12() == ref.kd_q12() &&
           pid.output_limit() == ref.output_limit() && pid.deadband_counts() == ref.deadband() &&
           pid.integral_q20() == ref.integral_q20() && pid.d_window() == window && pid.last_output() == last_out;
}

static void any_call_order_matches_reference() {
    cfg::LegCfg leg[2] = {cfg::LEGS[0], cfg::LEGS[0]};
    // another window the spec allows (1..PID_D_WINDOW_MAX, the longest kept)
    leg[1].d_window_ticks = (uint8_t)(cfg::LEGS[0].d_window_ticks > 1 ? cfg::LEGS[0].d_window_ticks - 1 : 2);
    CHECK(leg[1].d_window_ticks >= 1 && leg[1].d_window_ticks <= cfg::PID_D_WINDOW_MAX);
    cfg::PidCfg gains[2] = {cfg::PIDS[0], cfg::PIDS[0]};
    gains[1].kp *= 1.5f;
    gains[1].ki *= 2.0f;
    gains[1].kd *= 0.5f;
    gains[1].deadband_deg = 1.0f;
    gains[1].output_limit *= 0.5f;
    const int32_t span = cfg::LEGS[0].max_counts - cfg::LEGS[0].min_counts;
    long orders = 0, calls = 0, nonzero = 0;
    for (int len = 0; len <= 5; ++len) {
        int n = 1;
        for (int k = 0; k < len; ++k) n *= 4;
        for (int code = 0; code < n; ++code) {
            Pid pid;
            RefPid ref;
            uint8_t window = 0;  // before any configure (unconfigured_is_off says why)
            int16_t last = 0;
            bool ok = readback_matches(pid, ref, window, last);
            int c = code;
            for (int k = 0; k < len && ok; ++k, c /= 4) {
                int op = c % 4;
                if (op < 2) {
                    pid.configure(gains[op], leg[op]);
                    ref.configure(gains[op], leg[op]);
                    window = leg[op].d_window_ticks;
                } else if (op == 2) {
                    pid.reset();
                    ref.reset();
                    last = 0;
                } else {
                    // a leg moving toward a target in its range, a few ticks
                    for (int t = 0; t < 4 && ok; ++t) {
                        int32_t target = cfg::LEGS[0].min_counts + span * (code % 7 + 1) / 9;
                        int32_t meas = cfg::LEGS[0].min_counts + span * (k + 2) / 9 + 3 * t;
                        // the gait engine's clamp to the configured range, as above
                        last = pid.update(ref.clamp_target(target), meas);
                        ok = last == ref.update(target, meas);
                        nonzero += last != 0;
                    }
                }
                ok = ok && readback_matches(pid, ref, window, last);
                ++calls;
            }
            ++orders;
            if (!ok) {
                CHECK(ok);
                fprintf(stderr, "  call order %d of length %d (0/1 configure, 2 reset, 3 update; first call lowest)\n",
                        code, len);
                return;
            }
        }
    }
    printf("  %ld call orders (%ld calls) match the reference, %ld nonzero outputs\n", orders, calls, nonzero);
    CHECK(orders == 1365 && nonzero > 1000);
}

int main() {
    // 22 deg, the open stop, the closed stop (in the spec's counts: they
    // depend on its encoder decoding)
    step_response((int32_t)(22.0f * cfg::LEGS[0].counts_per_deg));
    step_response(cfg::LEGS[0].max_counts);
    step_response(cfg::LEGS[0].min_counts);
    no_windup_while_saturated();
    derivative_on_measurement_and_bumpless();
    derivative_step_cap();
    unconfigured_is_off();
    gains_round_to_the_nearest_count();
    saturation_edge();
    integral_to_the_limit_exactly();
    clamps();
    creeping_leg_is_smooth();
    deadband();
    deadband_step_response();
    matches_reference();
    any_call_order_matches_reference();
    rounding_sweep();
    return test_report("pid");
}
