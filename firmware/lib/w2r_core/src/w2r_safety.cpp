#include "w2r_safety.h"

namespace w2r {

bool Safety::trip(uint8_t f) {
    if (faulted() || f == proto::FAULT_NONE) return false;
    fault_ = f;
    return true;
}

void Safety::clear() {
    fault_ = proto::FAULT_NONE;
    for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) {
        watch_[i].on = false;
        watch_[i].pushing = false;
        watch_[i].stalled_ticks = 0;
        watch_[i].push_ticks = 0;
        watch_[i].ref_counts = 0;
        watch_[i].ref_target = 0;
        watch_[i].asked = false;
        watch_[i].idle_effort = 0;
    }
}

// Out of line: inlined into the inner step's loop over the legs it was
// +384 B, and the 328P proxy had 16 B left; a call costs a few cycles a leg.
bool Safety::check_stall(uint8_t leg, int16_t duty, int16_t limit, int32_t counts, int32_t target) {
    return stall_step(leg, duty, limit, counts, target);
}

}  // namespace w2r
