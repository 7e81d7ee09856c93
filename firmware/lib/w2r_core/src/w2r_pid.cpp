#include "w2r_pid.h"

#include "w2r_estimator.h"  // round_to_i32
#include "w2r_units.h"      // mul_su

namespace w2r {

namespace {
// Any term beyond twice full scale saturates the output anyway; capping the
// factors so products stay below this keeps the sum inside int32.
const int32_t TERM_CAP_Q12 = (int32_t)cfg::PWM_MAX * 2L * 4096L;
const int32_t ERR_CAP = 8191;   // counts; several times any leg's travel
const int32_t K_CAP = 1L << 24;  // largest native gain we keep
// A count this far out is a broken encoder, not a position; clamping it
// keeps target - measured and the derivative difference inside int32.
const int32_t MEAS_CAP = 1L << 24;

int32_t clamp32(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : v > hi ? hi : v; }

// v to the nearest integer, at most cap; 0 (then at most cap) for v <= 0
// or NaN. Every float of configure() goes through this one: gains, output
// and integral limits, deadband.
int32_t native(float v, int32_t cap) {
    int32_t k = v > 0 ? round_to_i32(v) : 0;
    return k > cap ? cap : k;
}

int16_t cap_for(int32_t k, int32_t term_cap) {
    if (k <= 0) return (int16_t)ERR_CAP;
    int32_t c = term_cap / k + 1;
    return (int16_t)(c > ERR_CAP ? ERR_CAP : c);
}

inline int16_t clamp16(int16_t v, int16_t cap) { return v < -cap ? (int16_t)-cap : v > cap ? cap : v; }

// k * x for a native gain k in [0, K_CAP] and an x its cap keeps the
// product inside int32. Split k into 16-bit halves: the low half is one
// unsigned x signed 16x16->32 multiply (a few MULs on AVR). The high half
// (hi <= K_CAP >> 16 = 256; zero for most gains, 3 for the spec's kd) times
// x fits int16: lo and hi have the same sign, so |hi * x| <= |k * x| / 65536
// <= (1e9 + K_CAP) / 65536 < 15600 under the caps (TERM_CAP_Q12 for kp and
// kd, the integral limit <= 1e9 for ki). So it is a 16-bit product, inline
// on AVR, placed in the high word: no second libgcc call. The unsigned
// detour keeps the shift defined for negative products; the result is the
// same int32 k * x either way. The low half through w2r_units.h's mul_su:
// inline MULs on the AVR, where (int32_t)x * k.lo was a call into libgcc's
// __usmulhisi3 (and on into __umulhisi3), six a tick, about 30 cycles each
// more than the inline product (the 4809 simulation's inner step).
__attribute__((always_inline)) inline int32_t mul_gain(const Pid::Gain& k, int16_t x) {
    int32_t r = mul_su(x, k.lo);
    if (k.hi) r += (int32_t)((uint32_t)(uint16_t)(int16_t)(x * k.hi) << 16);
    return r;
}
}  // namespace

// Unconfigured (w2r_pid.h: all zero), update() is defined and gives 0: the
// gains and the error caps are 0 (clamp16 to [0, 0] gives 0), so every
// term is 0; the window d_n_ = 0 wraps the ring index to 0 (slot 0 exists);
// a sum of 0 is >= sat_q12_ = 0 and gives out_lim_ = 0; the band span 0
// never matches. The first configure() sets a window of 1 or more, which
// clears the ring.
void Pid::configure(const cfg::PidCfg& g, const cfg::LegCfg& leg) {
    const float pwm_per_deg = (float)cfg::PWM_MAX / leg.counts_per_deg;  // duty 1.0 = PWM_MAX
    const float tick_s = (float)cfg::INNER_PERIOD_US * 1e-6f;
    int32_t old_p = kp_q12() * clamp32(last_err_, -e_cap_p_, e_cap_p_);

    kp_.set(native(g.kp * pwm_per_deg * 4096.0f, K_CAP));
    ki_.set(native(g.ki * pwm_per_deg * tick_s * 1048576.0f, K_CAP));
    uint8_t n = leg.d_window_ticks;
    n = n < 1 ? 1 : n > cfg::PID_D_WINDOW_MAX ? (uint8_t)cfg::PID_D_WINDOW_MAX : n;
    if (n != d_n_) {
        // A new window starts empty: no stale differences in the sum.
        d_n_ = n;
        d_idx_ = 0;
        d_sum_ = 0;
        for (uint8_t i = 0; i < cfg::PID_D_WINDOW_MAX; ++i) d_hist_[i] = 0;
    }
    // kd per count of the N-tick difference: the rate is that difference / N ticks.
    kd_.set(native(g.kd * pwm_per_deg / (tick_s * (float)n) * 4096.0f, K_CAP));
    e_cap_p_ = cap_for(kp_q12(), TERM_CAP_Q12);
    d_cap_ = cap_for(kd_q12(), TERM_CAP_Q12);

    out_lim_ = (int16_t)native(g.output_limit * (float)cfg::PWM_MAX, cfg::DUTY_LIMIT_PWM);
    lim_q12_ = (int32_t)out_lim_ * 4096L;
    sat_q12_ = lim_q12_ - 2048;
    neg_lim_q12_ = -lim_q12_;
    neg_sat_q12_ = -sat_q12_;
    // at most 1e9: headroom for i + step
    i_lim_q20_ = native(g.integral_limit * (float)cfg::PWM_MAX * 1048576.0f, 1000000000L);
    // A limit of 0 gives a cap of 1 (0 / ki + 1): the integral stays 0 anyway.
    e_cap_i_ = cap_for(ki_q20(), i_lim_q20_);
    neg_i_lim_q20_ = -i_lim_q20_;

    // Degrees to counts as w2r-codegen reports the default's conversion,
    // floorf(v * scale + 0.5f) (Params::to_native): round_to_i32 of the
    // product is that for a positive one, and native() rounds no other
    // (it gives 0 for a band <= 0 or NaN, as before). At most the leg's
    // tolerance, so a leg idle inside the band counts as reached (the spec
    // and the parameter's range already say so; this holds it for any value).
    int32_t dbc = native(g.deadband_deg * leg.counts_per_deg, leg.tolerance_counts);
    if (dbc > ERR_CAP) dbc = ERR_CAP;
    db_ = (int16_t)dbc;
    db_span_ = dbc > 0 ? (uint16_t)(2 * dbc + 1) : 0;

    if (primed_) {
        // Bumpless: whatever the proportional term gained or lost with the
        // new kp, the integral gives back (as far as its limit allows).
        int32_t new_p = kp_q12() * clamp32(last_err_, -e_cap_p_, e_cap_p_);
        int32_t shift = clamp32(old_p - new_p, -TERM_CAP_Q12, TERM_CAP_Q12);
        i_q20_ = clamp32(i_q20_ + shift * 256L, -i_lim_q20_, i_lim_q20_);
    } else {
        i_q20_ = clamp32(i_q20_, -i_lim_q20_, i_lim_q20_);
    }
}

// last_err_ is not cleared: configure() uses it only while primed (the
// bumpless shift), and update(), which primes, sets it every call.
void Pid::reset() {
    i_q20_ = 0;
    out_ = 0;
    primed_ = false;
}

int16_t Pid::update(int32_t target_counts, int32_t measured) {
    // clamp32(measured, +-MEAS_CAP) with one unsigned range test on the
    // common (in range) path instead of two signed compares.
    if ((uint32_t)measured + (uint32_t)MEAS_CAP > 2UL * (uint32_t)MEAS_CAP) {
        measured = measured < 0 ? -MEAS_CAP : MEAS_CAP;
    }
    if (!primed_) {
        prev_meas_ = measured;  // no derivative kick on the first tick
        // An empty window: the ring's slot d_idx_ may stay where it is, all
        // of them are 0.
        d_sum_ = 0;
        for (uint8_t i = 0; i < d_n_; ++i) d_hist_[i] = 0;
        primed_ = true;
    }
    // The target is in the leg's range already: GaitEngine::set_target,
    // its one source, clamps it once per state entry, not here every tick.
    int16_t e = (int16_t)clamp32(target_counts - measured, -ERR_CAP, ERR_CAP);
    int16_t step = (int16_t)clamp32(measured - prev_meas_, -D_STEP_CAP, D_STEP_CAP);
    prev_meas_ = measured;
    // measured now - measured d_n_ ticks ago (each tick's share capped).
    d_sum_ = (int16_t)(d_sum_ + step - d_hist_[d_idx_]);
    d_hist_[d_idx_] = step;
    if (++d_idx_ >= d_n_) d_idx_ = 0;
    int16_t dm = clamp16(d_sum_, d_cap_);
    last_err_ = e;
    // |e| <= db_: idle, the integral held (w2r_pid.h says why).
    if ((uint16_t)(e + db_) < db_span_) {
        out_ = 0;
        return 0;
    }

    int32_t base = mul_gain(kp_, clamp16(e, e_cap_p_)) - mul_gain(kd_, dm);

    // Integral step with anti-windup. di != 0 has the sign of e (ki > 0),
    // and i_q20_ always lies inside +-i_lim_q20_, so only the limit on the
    // side of the step can bind, and "the step winds up" reduces to "the
    // output with it passes the limit on that side": when the step is
    // clamped to nothing (i already at its limit) keeping or taking it is
    // the same. Bit for bit the symmetric formulation (test_pid.cpp's
    // reference); with no step there is nothing to decide.
    int32_t di = mul_gain(ki_, clamp16(e, e_cap_i_));
    int32_t sum;
    if (di > 0) {
        int32_t i_next = i_q20_ + di;  // < 2^31: |i| <= 1e9, |di| <= 1e9 + K_CAP
        if (i_next > i_lim_q20_) i_next = i_lim_q20_;
        sum = base + (i_next >> 8);
        if (sum <= lim_q12_) {
            i_q20_ = i_next;
        } else {
            sum = base + (i_q20_ >> 8);
        }
    } else if (di < 0) {
        int32_t i_next = i_q20_ + di;
        if (i_next < neg_i_lim_q20_) i_next = neg_i_lim_q20_;
        sum = base + (i_next >> 8);
        if (sum >= neg_lim_q12_) {
            i_q20_ = i_next;
        } else {
            sum = base + (i_q20_ >> 8);
        }
    } else {
        sum = base + (i_q20_ >> 8);
    }

    // out = clamp((sum + 2048) >> 12, +-out_lim), rounding to PWM steps;
    // inside the limits |sum| < 2^23, so the shift can go through int16.
    int16_t out;
    if (sum >= sat_q12_) {
        out = out_lim_;
    } else if (sum < neg_sat_q12_) {
        out = (int16_t)-out_lim_;
    } else {
        out = (int16_t)((int16_t)((sum + 2048) >> 8) >> 4);
    }
    out_ = out;
    return out;
}

}  // namespace w2r
