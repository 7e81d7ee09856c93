"""The generated C++ compiles on its own, natively and for the AVR."""
import os
import subprocess

import pytest

from toolchains import require_tool
from w2r.codegen import load_spec
from w2r.codegen.render import render_all

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Uses every header and table so that unused-symbol warnings cannot hide
# anything, and checks sizes the protocol depends on.
PROBE = r"""
#include "w2r_config.h"
#include "w2r_gait.h"
#include "w2r_protocol.h"
using namespace w2r;
static_assert(proto::TELEMETRY_SIZE + proto::HEADER_BYTES + proto::CRC_BYTES <= 63,
              "a telemetry frame must fit the 63-byte transmit ring");
static_assert(gait::STATE_COUNT < 255, "state ids are bytes");
int probe() {
    proto::Telemetry t = proto::Telemetry();
    uint8_t buf[proto::MAX_FRAME];
    uint8_t n = proto::encode(t, buf);
    proto::Telemetry back;
    gait::Signals s = gait::Signals();
    gait::derive(s);
    int hits = 0;
    for (uint8_t i = 0; i < gait::TRANSITION_COUNT; ++i) hits += gait::TRANSITIONS[i].guard(s);
    return hits + proto::decode(buf, n, back) + cfg::LEGS[0].pwm_pin + (int)cfg::PARAMS[0].hi +
           gait::STATES[gait::INITIAL_STATE].n_transitions + gait::UPRIGHT[0] + gait::ACTIONS[0].op;
}
"""


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    files, _, _ = render_all(load_spec(os.path.join(ROOT, "gait.yaml")), "gait.yaml")
    for name, text in files.items():
        (out / name).write_text(text)
    (out / "probe.cpp").write_text(PROBE)
    return out


def test_native_gpp_pedantic(generated):
    gxx = require_tool("g++")
    for src in ("w2r_tables.cpp", "probe.cpp"):
        r = subprocess.run([gxx, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", src,
                            "-o", src + ".o"], cwd=generated, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr


def test_avr_gpp(generated):
    avr = require_tool("avr-g++")
    for src in ("w2r_tables.cpp", "probe.cpp"):
        r = subprocess.run([avr, "-mmcu=atmega328p", "-std=gnu++11", "-Os", "-Wall", "-Wextra", "-Werror", "-c", src,
                            "-o", src + ".avr.o"], cwd=generated, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
