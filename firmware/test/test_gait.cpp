// Gait engine: a scripted walk -> roll -> stop sequence over the generated
// tables, the stop preemption, entry actions, HOLD targets, and the trace
// hook. Guards are the generated ones; the script only supplies signals.
#include <string.h>

#include "check.h"
#include "w2r_gait_engine.h"
#include "w2r_units.h"

using namespace w2r;
using namespace w2r::gait;

static int g_traces = 0;
static uint8_t g_last_before = 0xFF, g_last_after = 0xFF;
static void trace(uint32_t, const Signals&, uint8_t before, uint8_t after) {
    ++g_traces;
    g_last_before = before;
    g_last_after = after;
}

struct Script {
    GaitEngine eng;
    uint32_t now = 1000;
    int32_t counts[cfg::LEG_COUNT] = {0, 0};
    Signals s;
    // One outer step with the given body angle/rate (degrees) and mode.
    bool step(double theta_deg, double omega_dps, uint8_t mode, bool legs_reached, uint32_t dt_ms = 5) {
        now += dt_ms;
        eng.sense((int32_t)(theta_deg * 100), (int32_t)(omega_dps * 100), counts, mode, s);
        if (legs_reached) {
            for (int i = 0; i < cfg::LEG_COUNT; ++i) counts[i] = eng.target((uint8_t)i);
            eng.sense((int32_t)(theta_deg * 100), (int32_t)(omega_dps * 100), counts, mode, s);
        }
        return eng.step(now, s, counts);
    }
    // Step until the state changes or the limit passes; returns the new state.
    uint8_t run_until_change(double th, double om, uint8_t mode, bool reached, int limit = 1000) {
        uint8_t st = eng.state();
        for (int i = 0; i < limit && eng.state() == st; ++i) step(th, om, mode, reached);
        return eng.state();
    }
};

static Script sc;

// Every target is inside the leg's range, whatever the legs' counts (a
// leg pushed past its stop, a corrupted count): the PID's update() takes
// the target as it is.
static void targets_clamped_to_range() {
    GaitEngine eng;
    for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) {
        CHECK(eng.target(i) >= cfg::LEGS[i].min_counts && eng.target(i) <= cfg::LEGS[i].max_counts);
    }
    int32_t wild[cfg::LEG_COUNT] = {cfg::LEGS[0].max_counts + 5000, cfg::LEGS[1].min_counts - 5000};
    eng.start(0, wild);  // STOP holds the legs where they are: clamped
    CHECK_EQ(eng.target(0), cfg::LEGS[0].max_counts);
    CHECK_EQ(eng.target(1), cfg::LEGS[1].min_counts);
    int32_t wild2[cfg::LEG_COUNT] = {-2000000000L, 2000000000L};
    eng.rehold(wild2);
    CHECK_EQ(eng.target(0), cfg::LEGS[0].min_counts);
    CHECK_EQ(eng.target(1), cfg::LEGS[1].max_counts);
    // the tunable targets' K slots: whatever they hold, entry clamps it
    for (uint8_t k = 0; k < K_COUNT; ++k) eng.set_k(k, (k & 1) ? 2000000000L : -2000000000L);
    for (uint8_t st = 0; st < STATE_COUNT; ++st) {
        eng.enter(st, 0, wild2);
        for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) {
            CHECK(eng.target(i) >= cfg::LEGS[i].min_counts && eng.target(i) <= cfg::LEGS[i].max_counts);
        }
    }
}

// Leg angles for the guards: floor(counts * cdeg_per_count_q16 / 2^16)
// with counts clamped to +-32767, for every count and several factors
// (the spec's, small, large).
static void counts_to_cdeg_exact() {
    const int32_t q16s[] = {cfg::LEGS[0].cdeg_per_count_q16, cfg::LEGS[1].cdeg_per_count_q16, 1, 65535, 65536,
                            240303, 7 * 65536 + 12345, 32767L * 65536 + 65535};
    long bad = 0;
    for (int32_t q : q16s) {
        for (int32_t c = -40000; c <= 40000; ++c) {
            int64_t cc = c < -32767 ? -32767 : c > 32767 ? 32767 : c;
            int64_t p = cc * (int64_t)q;
            int64_t expect = p >= 0 ? p / 65536 : -((-p + 65535) / 65536);
            if (w2r::counts_to_cdeg(c, q) != expect) ++bad;
        }
    }
    CHECK_EQ(bad, 0);
}

int main() {
    targets_clamped_to_range();
    w2r_gait_trace = trace;
    sc.counts[0] = 123;
    sc.counts[1] = -45;
    sc.eng.start(sc.now, sc.counts);
    CHECK_EQ(sc.eng.state(), INITIAL_STATE);
    CHECK_EQ(sc.eng.mode(), INITIAL_MODE);
    // STOP holds the legs where they are.
    CHECK_EQ(sc.eng.target(0), 123);
    CHECK_EQ(sc.eng.target(1), -45);

    // Stay stopped while stop is requested.
    CHECK(!sc.step(0, 0, MODE_STOP, false));
    CHECK_EQ(sc.eng.state(), STATE_STOP);
    CHECK_EQ(g_traces, 1);
    CHECK_EQ(g_last_before, STATE_STOP);
    CHECK_EQ(g_last_after, STATE_STOP);

    // Walk: STOP -> A (steps counted on entry), then the A -> B -> C -> A
    // cycle, driven by reached flags and the state timers.
    CHECK(sc.step(0, 0, MODE_WALK, false));
    CHECK_EQ(sc.eng.state(), STATE_A);
    CHECK_EQ(sc.eng.counter(COUNTER_STEPS), 1);
    CHECK_EQ(sc.eng.target(0), STATES[STATE_A].target_counts[0]);
    CHECK_EQ(g_last_before, STATE_STOP);
    CHECK_EQ(g_last_after, STATE_A);
    // A needs t_state > 0.5 s and both legs there.
    uint32_t entered = sc.eng.entry_ms();
    CHECK_EQ(sc.run_until_change(0, 0, MODE_WALK, true), STATE_B);
    CHECK(sc.eng.entry_ms() - entered > 500);
    CHECK(sc.eng.entry_ms() - entered <= 510);
    // B -> C on rear_reached (immediately when reached).
    CHECK_EQ(sc.run_until_change(0, 0, MODE_WALK, true), STATE_C);
    CHECK_EQ(sc.run_until_change(0, 0, MODE_WALK, true), STATE_A);
    CHECK_EQ(sc.eng.counter(COUNTER_STEPS), 2);
    // Without reaching, B and C time out after 0.4 s.
    CHECK_EQ(sc.run_until_change(0, 0, MODE_WALK, true), STATE_B);
    entered = sc.eng.entry_ms();
    CHECK_EQ(sc.run_until_change(0, 0, MODE_WALK, false), STATE_C);
    CHECK(sc.eng.entry_ms() - entered > 400);

    // Roll requested from the walk: C -> A first, then A -> S1 once the legs
    // are there.
    CHECK_EQ(sc.run_until_change(0, 0, MODE_ROLL, true), STATE_A);
    CHECK_EQ(sc.run_until_change(0, 0, MODE_ROLL, true), STATE_S1);
    // Falling forward: S1 -> S2 below -30 degrees, S2 -> S3 below -75.
    CHECK_EQ(sc.run_until_change(-40, -200, MODE_ROLL, false), STATE_S2);
    CHECK_EQ(sc.run_until_change(-100, -300, MODE_ROLL, false), STATE_S3);
    CHECK_EQ(sc.eng.counter(COUNTER_ROLLS), 1);
    // Past the bottom (theta wraps to positive): S3 -> S1.
    CHECK_EQ(sc.run_until_change(120, -300, MODE_ROLL, false), STATE_S1);
    // Rolling back in S1 -> recovery R1 (counted), which times out to S1.
    CHECK_EQ(sc.run_until_change(-50, 60, MODE_ROLL, false), STATE_R1);
    CHECK_EQ(sc.eng.counter(COUNTER_RECOVERIES), 1);
    CHECK_EQ(sc.run_until_change(-50, 0, MODE_ROLL, false), STATE_S1);

    // Stop preempts from any state of another mode, at once.
    CHECK(sc.step(-40, -200, MODE_ROLL, false));
    CHECK_EQ(sc.eng.state(), STATE_S2);
    sc.counts[0] = 300;
    sc.counts[1] = 200;
    CHECK(sc.step(-40, -200, MODE_STOP, false));
    CHECK_EQ(sc.eng.state(), STOP_STATE);
    CHECK_EQ(sc.eng.target(0), 300);
    CHECK_EQ(sc.eng.target(1), 200);

    // t_state and the derived signal as the guards saw them.
    sc.step(0, 50, MODE_STOP, false, 7);
    CHECK_EQ(sc.s.t_state, 7);
    CHECK(sc.s.rolling_back == (5000 > cfg::ROLLBACK_CDPS));
    CHECK_EQ(sc.s.counters[COUNTER_STEPS], sc.eng.counter(COUNTER_STEPS));

    // Forced entry (faults) bypasses the trace.
    int traces = g_traces;
    sc.eng.enter(STATE_S1, sc.now, sc.counts);
    CHECK_EQ(g_traces, traces);
    CHECK_EQ(sc.eng.from(), STOP_STATE);

    // leg_deg is counts * cdeg_per_count_q16 >> 16 (floor).
    int32_t c[2] = {1000, -7};
    sc.eng.sense(0, 0, c, MODE_STOP, sc.s);
    CHECK_EQ(sc.s.leg_deg[0], (int32_t)((1000LL * cfg::LEGS[0].cdeg_per_count_q16) >> 16));
    CHECK_EQ(sc.s.leg_deg[1], (int32_t)((-7LL * cfg::LEGS[1].cdeg_per_count_q16) >> 16));
    w2r_gait_trace = 0;
    counts_to_cdeg_exact();
    return test_report("gait");
}
