// Differential-test probes into the firmware's gait engine (built only with
// the real firmware, not the shim self-test sketch):
//  * a trace of every outer step of the running firmware, through the
//    engine's w2r_gait_trace observer (the signals its guards saw, the state
//    before and after);
//  * a standalone GaitEngine over the same generated tables, stepped with
//    caller-given signals (randomised sequences from hypothesis).
#include <string.h>

#include <vector>

#include "w2r_gait_engine.h"

extern "C" {

typedef struct {
    uint32_t now_ms;
    int32_t theta_G, omega_G;
    int32_t leg_deg[2];
    uint8_t reached[2];
    uint8_t mode;
    uint8_t state_before, state_after;
    int32_t t_state;
} HilGaitStep;

uint64_t hil_gait_trace_count(void);
uint64_t hil_gait_trace_read(HilGaitStep* out, uint64_t max);
void hil_gait_trace_enable(int on);
void hil_gait_reset(uint32_t now_ms);
int hil_gait_step(HilGaitStep* io);

}  // extern "C"

namespace {

std::vector<HilGaitStep> trace_buf;
size_t trace_head = 0;

void record(uint32_t now_ms, const w2r::gait::Signals& s, uint8_t before, uint8_t after) {
    HilGaitStep r;
    memset(&r, 0, sizeof r);
    r.now_ms = now_ms;
    r.theta_G = s.theta_G;
    r.omega_G = s.omega_G;
    for (int i = 0; i < 2; ++i) {
        r.leg_deg[i] = s.leg_deg[i];
        r.reached[i] = s.reached[i] ? 1 : 0;
    }
    r.mode = s.mode;
    r.t_state = s.t_state;
    r.state_before = before;
    r.state_after = after;
    trace_buf.push_back(r);
}

w2r::GaitEngine standalone;

}  // namespace

extern "C" {

void hil_gait_trace_enable(int on) { w2r_gait_trace = on ? record : 0; }

uint64_t hil_gait_trace_count(void) { return trace_buf.size() - trace_head; }

uint64_t hil_gait_trace_read(HilGaitStep* out, uint64_t max) {
    uint64_t n = 0;
    while (n < max && trace_head < trace_buf.size()) out[n++] = trace_buf[trace_head++];
    if (trace_head == trace_buf.size()) {
        trace_buf.clear();
        trace_head = 0;
    }
    return n;
}

void hil_gait_reset(uint32_t now_ms) { standalone.start(now_ms, 0); }

// One step of the standalone engine: io holds the inputs; on return
// state_before/state_after and t_state are filled in.
int hil_gait_step(HilGaitStep* io) {
    w2r::gait::Signals s;
    memset(&s, 0, sizeof s);
    s.theta_G = io->theta_G;
    s.omega_G = io->omega_G;
    for (int i = 0; i < 2; ++i) {
        s.leg_deg[i] = io->leg_deg[i];
        s.reached[i] = io->reached[i] != 0;
    }
    s.mode = io->mode;
    io->state_before = standalone.state();
    const bool entered = standalone.step(io->now_ms, s, 0);
    io->state_after = standalone.state();
    io->t_state = s.t_state;
    return entered ? 1 : 0;
}

}  // extern "C"
