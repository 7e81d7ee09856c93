"""WiFi faults in the HIL (issue 23), in virtual time: the owner is a UDP
socket in this process that seals its commands with host/wifi.py, the
robot's answers are read from its serial line (which carries every frame
the WiFi does).

wifi-drop while rolling: the commands came over WiFi, so the link watchdog
(safety.link_timeout_s) stops the robot within the spec's bound.
nina-hang: the module's ready line never comes back; the driver's own
time-out resets it and the control loop keeps its rate throughout.
"""
import os
import socket

import pytest

from w2r.codegen.protocol import FAULTS, layout_dict
from w2r.hil.recording import load
from w2r.hil.session import Emulator, load_model
from w2r.host import wifi
from w2r.host.framing import Encoder, FrameDecoder

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REC = os.path.join(ROOT, "hil", "recordings")
TIMEOUT_S = 1.0
STEP_US = 10000


@pytest.fixture(scope="module")
def watchdog_spec(tmp_path_factory):
    with open(os.path.join(ROOT, "gait.yaml"), encoding="utf-8") as f:
        text = f.read()
    spec = text.replace("  stall_effort_s: 1.0\n", "  stall_effort_s: 1.0\n  link_timeout_s: %g\n" % TIMEOUT_S, 1)
    assert "link_timeout_s" in spec, "gait.yaml's safety section changed; update this test's insertion point"
    path = tmp_path_factory.mktemp("wifi") / "gait.yaml"
    path.write_text(spec)
    return str(path)


class Owner:
    """The robot's owner over WiFi: sealed commands, heartbeats every
    heartbeat_s; the robot's frames as (name, values) from its serial line."""

    def __init__(self, emu, layout):
        self.emu = emu
        self.enc = Encoder(layout)
        self.dec = FrameDecoder(layout)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.counter = 0
        self.frames = []

    def send(self, name, *args):
        port = self.emu.dev.wifi_state()["bound_port"]
        self.counter += 1
        self.sock.sendto(wifi.seal(wifi.TWIN_KEY, self.counter, self.enc.encode(name, *args)), ("127.0.0.1", port))

    def advance(self, t_us):
        for f in self.dec.feed(self.emu.advance(t_us)):
            self.frames.append((f.name, self.dec.values(f)))

    def close(self):
        self.sock.close()


@pytest.mark.slow
def test_wifi_drop_while_rolling_stops_the_robot_within_the_link_timeout(watchdog_spec):
    model, path = load_model(watchdog_spec)
    layout = layout_dict(model)
    t_drop = 9.0
    emu = Emulator(load(os.path.join(REC, "roll.csv")), model, path, loop=True,
                   wifi=("127.0.0.1", 0), faults=[("wifi-drop", None, t_drop)])
    emu.setup()
    owner = Owner(emu, layout)
    roll = layout["modes"].index("roll")
    acked = None
    try:
        for i in range(1, 1401):   # 14 s
            t_us = i * STEP_US
            if t_us >= 3_000_000 and i % 25 == 0:
                owner.send("heartbeat")
                if acked is None:
                    owner.send("set_mode", roll)
            owner.advance(t_us)
            for name, v in owner.frames:
                if acked is None and name == "ack" and v["cmd_type"] == 0x81 and v["status"] == 0:
                    acked = v
        st = emu.dev.wifi_state()
    finally:
        owner.close()
    assert acked is not None, "set_mode roll over WiFi was never acknowledged"
    tel = [v for n, v in owner.frames if n == "telemetry"]
    before = [v for v in tel if 6.0 <= v["t_ms"] / 1000 < t_drop]
    assert before and all(v["fault"] == 0 and v["req_mode"] == roll for v in before)
    states = {layout["states"][v["state"]] for v in before}
    assert states & {"S1", "S2", "S3", "R1", "R2"}, states
    hit = next(v for v in tel if v["fault"] != 0)
    assert FAULTS[hit["fault"]] == "link_lost"
    t = hit["t_ms"] / 1000
    # the last heartbeat came at most 0.25 s before the drop; the trip comes
    # within the timeout of it (one telemetry period to show it)
    assert t_drop + TIMEOUT_S - 0.25 - 0.01 <= t <= t_drop + TIMEOUT_S + 0.02, t
    after = [v for v in tel if v["t_ms"] / 1000 >= t + 0.1]
    assert after and all(v["front_duty"] == 0 and v["rear_duty"] == 0 for v in after)
    # the module saw the owner's datagrams lost once the access point was gone
    assert st["rx_lost"] > 0 and st["status"] != 3


def test_nina_hang_resets_the_module_and_the_loop_keeps_its_rate():
    model, path = load_model(None)
    layout = layout_dict(model)
    t_hang = 5.0
    emu = Emulator(load(os.path.join(REC, "upright.csv")), model, path, loop=True,
                   wifi=("127.0.0.1", 0), faults=[("nina-hang", None, t_hang)])
    emu.setup()
    owner = Owner(emu, layout)
    hung = False
    try:
        for i in range(1, 1201):   # 12 s
            owner.advance(i * STEP_US)
            hung = hung or emu.dev.wifi_state()["hung"] == 1
            if i % 50 == 0 and i >= 300:
                owner.send("heartbeat")
        st = emu.dev.wifi_state()
    finally:
        owner.close()
    assert hung, "the fault never took effect"
    tel = [v for n, v in owner.frames if n == "telemetry"]
    t = [v["t_ms"] for v in tel if v["t_ms"] >= 1000]
    # every 10 ms telemetry period has its frame, across the hang and the reset
    assert t and all(b - a == 10 for a, b in zip(t, t[1:])), [(a, b) for a, b in zip(t, t[1:]) if b - a != 10][:5]
    assert all(v["overruns"] == 0 for v in tel)
    # the driver's time-out reset the module (a second boot) and it came back up
    assert st["resets"] >= 2 and st["hung"] == 0
    assert st["status"] == 3 and st["bound_port"] > 0
