#include "w2r_params.h"

#include <math.h>

#include "w2r_protocol.h"

namespace w2r {

Params::Params() {
    for (uint8_t i = 0; i < cfg::PARAM_COUNT; ++i) v_[i] = cfg::param_cfg(i).def;
}

uint8_t Params::set(uint8_t id, float value) {
    if (!known(id)) return proto::ACK_UNKNOWN_PARAM;
    const cfg::ParamCfg P = cfg::param_cfg(id);
    // Written so that NaN fails the test.
    if (!(value >= P.lo && value <= P.hi)) return proto::ACK_OUT_OF_RANGE;
    v_[id] = value;
    return proto::ACK_OK;
}

int32_t Params::to_native(float v, float scale) {
    // Neither target (AVR, x86-64 without -march) has a fused multiply-add,
    // so each operation rounds to float as the Python mirror assumes.
    return (int32_t)floorf(v * scale + 0.5f);
}

int8_t Params::pid_leg(uint8_t id) {
    switch (id) {
        case cfg::PARAM_PID_FRONT_KP:
        case cfg::PARAM_PID_FRONT_KI:
        case cfg::PARAM_PID_FRONT_KD:
        case cfg::PARAM_PID_FRONT_OUTPUT_LIMIT:
        case cfg::PARAM_PID_FRONT_INTEGRAL_LIMIT:
        case cfg::PARAM_PID_FRONT_DEADBAND_DEG:
            return cfg::LEG_FRONT;
        case cfg::PARAM_PID_REAR_KP:
        case cfg::PARAM_PID_REAR_KI:
        case cfg::PARAM_PID_REAR_KD:
        case cfg::PARAM_PID_REAR_OUTPUT_LIMIT:
        case cfg::PARAM_PID_REAR_INTEGRAL_LIMIT:
        case cfg::PARAM_PID_REAR_DEADBAND_DEG:
            return cfg::LEG_REAR;
        default:
            return -1;
    }
}

cfg::PidCfg Params::pid(uint8_t leg) const {
    cfg::PidCfg g;
    if (leg == cfg::LEG_FRONT) {
        g.kp = v_[cfg::PARAM_PID_FRONT_KP];
        g.ki = v_[cfg::PARAM_PID_FRONT_KI];
        g.kd = v_[cfg::PARAM_PID_FRONT_KD];
        g.output_limit = v_[cfg::PARAM_PID_FRONT_OUTPUT_LIMIT];
        g.integral_limit = v_[cfg::PARAM_PID_FRONT_INTEGRAL_LIMIT];
        g.deadband_deg = v_[cfg::PARAM_PID_FRONT_DEADBAND_DEG];
    } else {
        g.kp = v_[cfg::PARAM_PID_REAR_KP];
        g.ki = v_[cfg::PARAM_PID_REAR_KI];
        g.kd = v_[cfg::PARAM_PID_REAR_KD];
        g.output_limit = v_[cfg::PARAM_PID_REAR_OUTPUT_LIMIT];
        g.integral_limit = v_[cfg::PARAM_PID_REAR_INTEGRAL_LIMIT];
        g.deadband_deg = v_[cfg::PARAM_PID_REAR_DEADBAND_DEG];
    }
    return g;
}

}  // namespace w2r
