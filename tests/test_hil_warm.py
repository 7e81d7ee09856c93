"""The warm path of `w2r-hil run` (hil/specview.py and the bulk telemetry
path) changes nothing a user sees: a run that reads the spec's plain-data
view writes the bytes a run with the validated model writes, imports none
of the generator's model to do so, and the bulk decoder and row formatter
give what the frame-by-frame ones give."""

import os
import random
import shutil
import struct
import subprocess
import sys

import pytest

from w2r.codegen import load_spec
from w2r.codegen.protocol import layout_dict
from w2r.hil import device, session, specview
from w2r.hil.recording import load
from w2r.host.framing import Encoder, FrameDecoder
from w2r.host.rows import TAIL_TEXTS, RowMaker

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SPEC = os.path.join(ROOT, "gait.yaml")
ROLL = os.path.join(ROOT, "hil", "recordings", "roll.csv")

# Run the CLI in this interpreter and report which modules it imported.
PROBE = """
import runpy, sys
sys.argv = ["w2r-hil"] + sys.argv[1:]
try:
    runpy.run_module("w2r.hil.cli", run_name="__main__", alter_sys=True)
except SystemExit as e:
    code = e.code
else:
    code = 0
print("MODULES " + " ".join(sorted(sys.modules)))
sys.exit(code)
"""

# What unpickling the validated model imported: the generator's model and
# guard compiler and what they stand on.
HEAVY = ("w2r.codegen.model", "w2r.codegen.guards", "w2r.codegen.validate", "dataclasses", "pickle", "typing",
         "numpy")


def probe(tmp_path, *args):
    r = subprocess.run([sys.executable, "-c", PROBE] + [str(a) for a in args], capture_output=True, text=True,
                       timeout=300, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    mods = set(r.stdout.rsplit("MODULES ", 1)[1].split())
    return r, mods


@pytest.fixture
def own_spec(tmp_path):
    # The spec under another path: its own model and view entries (keyed by
    # the path as given), the same firmware build (keyed by its bytes and
    # file name), so the first run here is a cold one without a rebuild.
    path = tmp_path / "gait.yaml"
    shutil.copyfile(SPEC, path)
    return str(path)


def test_a_warm_twin_run_imports_no_spec_model_and_writes_the_cold_runs_bytes(tmp_path, own_spec):
    outs, mods = [], []
    for k in range(2):
        out = tmp_path / ("run%d.csv" % k)
        r, m = probe(tmp_path, "run", "--physics", "--gait", own_spec, "--mode", "roll", "--duration", "2",
                     "--csv", out)
        outs.append((out.read_bytes(), r.stdout.split("MODULES ")[0].replace("run%d.csv" % k, "run.csv")))
        mods.append(m)
    # the first run validated the spec and built the MJCF (numpy) ...
    assert "w2r.codegen.model" in mods[0] and "numpy" in mods[0]
    # ... the second took its view and the MJCF from the cache
    assert not [m for m in HEAVY if m in mods[1]], sorted(m for m in HEAVY if m in mods[1])
    assert outs[0] == outs[1]
    assert "twin: from " in outs[1][1]


def test_a_warm_replay_imports_no_spec_model(tmp_path, own_spec):
    outs = []
    for k in range(2):
        out = tmp_path / ("out%d.csv" % k)
        r, mods = probe(tmp_path, "run", "--imu", ROLL, "--gait", own_spec, "--csv", out)
        outs.append(out.read_bytes())
    # numpy parses a long recording; the bundled one is short
    assert not [m for m in HEAVY if m in mods]
    assert outs[0] == outs[1]


def test_the_view_gives_the_run_what_the_model_gives(tmp_path, monkeypatch):
    monkeypatch.setenv("W2R_HIL_CACHE", str(tmp_path))
    model = load_spec(SPEC)
    for view in (specview.load_view(SPEC), specview.load_view(SPEC)):   # made, then read back
        assert isinstance(view, specview.SpecView)
        assert view.layout == layout_dict(model)
        assert bytes(device.config_from_spec(view, initial_deg=(3.0, -2.0))) == \
            bytes(device.config_from_spec(model, initial_deg=(3.0, -2.0)))
        assert device.config_from_spec(view)._port_pins == device.config_from_spec(model)._port_pins
        physics = device.Physics("<mujoco/>", {"pitch_sign": -1, "init_z_m": 0.05}, noise_scale=2.0, seed=9)
        assert bytes(physics.config(view)) == bytes(physics.config(model))
        assert session.check_leg_start(view, {"front": 10.0}) == session.check_leg_start(model, {"front": 10.0})
        assert view.robot == model.robot and view.uprights == model.uprights and view.spec_hash == model.spec_hash
        assert [(s.name, s.mode) for s in view.states] == [(s.name, s.mode) for s in model.states]
        assert view.state_names == model.state_names
        # what the view does not hold comes from the model
        assert view.tunables == model.tunables
    assert len(list((tmp_path / "models").glob("*.view"))) == 1


def test_replays_with_the_view_and_with_the_model_write_the_same_bytes(monkeypatch, tmp_path):
    rec = load(ROLL)
    view, _ = session.load_model(SPEC, view=True)
    model = load_spec(SPEC)
    a = session.replay(session.Emulator(rec, view, SPEC), rec.modes, rec.duration_s)
    b = session.replay(session.Emulator(rec, model, SPEC), rec.modes, rec.duration_s)
    assert a.csv_text() == b.csv_text() and a.transitions == b.transitions and a.rows > 0


def test_an_edited_spec_gets_a_new_view(tmp_path, monkeypatch, default_spec_text):
    monkeypatch.setenv("W2R_HIL_CACHE", str(tmp_path / "cache"))
    spec = tmp_path / "gait.yaml"
    spec.write_text(default_spec_text)
    before = specview.load_view(str(spec))
    assert "battery_v: 7.4" in default_spec_text
    spec.write_text(default_spec_text.replace("battery_v: 7.4", "battery_v: 8.1"))
    after = specview.load_view(str(spec))
    assert before.robot["battery_v"] == 7.4 and after.robot["battery_v"] == 8.1
    assert after.key != before.key


def test_a_damaged_view_entry_is_made_again(tmp_path, monkeypatch):
    monkeypatch.setenv("W2R_HIL_CACHE", str(tmp_path))
    good = specview.load_view(SPEC)
    (entry,) = (tmp_path / "models").glob("*.view")
    entry.write_bytes(b"not marshal data")
    again = specview.load_view(SPEC)
    assert again.layout == good.layout and again.robot == good.robot


# -- bulk telemetry


def _layout():
    return layout_dict(load_spec(SPEC))


def test_bulk_lines_equal_the_row_columns_for_any_payload():
    layout = _layout()
    rm = RowMaker(layout)
    fmt = layout["messages"]["telemetry"]["format"]
    st = struct.Struct(fmt)
    rnd = random.Random(11)
    limits = {"B": (0, 255), "H": (0, 65535), "h": (-32768, 32767), "I": (0, 2**32 - 1)}
    # more distinct trailing-integer combinations than are kept: the texts
    # made once the memo is full are the same
    n = TAIL_TEXTS + 500
    payloads = [st.pack(*[rnd.randint(*limits[c]) for c in fmt[1:]]) for _ in range(n)]
    seqs = [rnd.randint(0, 255) for _ in range(n)]
    want = [",".join(rm.row(s, p)) for s, p in zip(seqs, payloads)]
    got = rm.lines(seqs, list(st.iter_unpack(b"".join(payloads))))
    assert got == want
    assert [rm.line(s, p) for s, p in zip(seqs[:200], payloads[:200])] == want[:200]


def test_the_decoders_split_gives_the_frames_and_statistics_of_feed():
    layout = _layout()
    enc = Encoder(layout)
    tel = layout["messages"]["telemetry"]
    st = struct.Struct(tel["format"])
    rnd = random.Random(3)
    stream = bytearray()
    for k in range(400):
        if k % 7 == 3:
            stream += enc.encode("heartbeat")
            continue
        frame = bytearray(enc.encode("telemetry", *[0] * len(tel["fields"])))
        frame[4:4 + st.size] = bytes(rnd.randrange(256) for _ in range(st.size))
        frame[-2:] = struct.pack("<H", __import__("binascii").crc_hqx(bytes(frame[1:-2]), 0xFFFF))
        if k % 50 == 7:
            frame[6] ^= 0xFF      # a CRC error
        if k % 61 == 9:
            continue              # a lost frame
        stream += frame
        if k % 13 == 5:
            stream += b"\xa5\x01garbage"
    whole = bytes(stream)
    plain, split = FrameDecoder(layout, directions=("device", "host")), FrameDecoder(layout, directions=("device", "host"))
    frames, others, seqs, payloads = [], [], [], []
    for i in range(0, len(whole), 97):   # in chunks that cut frames
        frames += plain.feed(whole[i:i + 97])
        others += split.feed(whole[i:i + 97], split=(tel["id"], seqs, payloads))
    assert [f for f in frames if f.name != "telemetry"] == others and others
    assert [(f.seq, f.payload) for f in frames if f.name == "telemetry"] == list(zip(seqs, payloads))
    assert plain.stats.as_dict() == split.stats.as_dict()
    assert plain.stats.crc_errors > 0 and plain.stats.lost > 0 and plain.stats.skipped > 0


def test_a_recording_with_crlf_or_cr_line_ends_loads_as_with_lf(tmp_path):
    text = open(ROLL, encoding="utf-8").read()
    ref = load(ROLL)
    for end in ("\r\n", "\r"):
        path = tmp_path / "rec.csv"
        path.write_bytes(text.replace("\n", end).encode())
        rec = load(str(path))
        assert rec.modes == ref.modes and bytes(rec.buffers()[0]) == bytes(ref.buffers()[0])
        assert bytes(rec.buffers()[1]) == bytes(ref.buffers()[1])


def test_the_view_is_plain_data():
    # what the cache stores must round-trip through marshal (builtins only)
    import marshal
    data = specview.view_data(load_spec(SPEC))
    assert marshal.loads(marshal.dumps(data)) == data


# -- polling once nothing is left to send


@pytest.mark.parametrize("physics", [False, True])
def test_reading_the_link_less_often_once_nothing_is_left_to_send_changes_no_byte(monkeypatch, physics):
    from types import SimpleNamespace
    view, _ = session.load_model(SPEC, view=True)
    rec = None if physics else load(os.path.join(ROOT, "hil", "recordings", "walk_to_roll.csv"))

    def once():
        if physics:
            ns = SimpleNamespace(friction=None, slope_deg=None, step=None, imu_noise=None, seed=1)
            emu = session.Emulator(None, view, SPEC, physics=session.twin_physics(view, ns, True))
            return session.replay(emu, [(0.0, "walk"), (1.5, "roll")], 4.0)
        return session.replay(session.Emulator(rec, view, SPEC), rec.modes, rec.duration_s)

    coarse = once()
    monkeypatch.setattr(session, "QUIET_CHUNK_US", session.CHUNK_US)   # the fixed grid all the way
    fine = once()
    assert coarse.csv_text() == fine.csv_text() and coarse.rows > 0
    assert coarse.transitions == fine.transitions and coarse.identify == fine.identify
    assert (coarse.link.frames, coarse.link.lost, coarse.link.crc_errors) == \
        (fine.link.frames, fine.link.lost, fine.link.crc_errors)


# -- the rows of a long streamed replay are written on a second thread


def test_rows_written_on_the_second_thread_are_the_in_memory_log(monkeypatch, tmp_path):
    import threading
    rec = load(os.path.join(ROOT, "hil", "recordings", "walk_to_roll.csv"))
    view, _ = session.load_model(SPEC, view=True)
    held = session.replay(session.Emulator(rec, view, SPEC), rec.modes, rec.duration_s)
    monkeypatch.setattr(session, "THREADED_MIN_S", 0.0)
    monkeypatch.setattr(session, "QUIET_CHUNK_US", 300000)   # many batches through the queue
    seen = []
    real = session._Writer._run
    monkeypatch.setattr(session._Writer, "_run", lambda self: (seen.append(threading.current_thread().name),
                                                              real(self)))
    out = tmp_path / "out.csv"
    with session.AtomicCsv(str(out)) as sink:
        streamed = session.replay(session.Emulator(rec, view, SPEC), rec.modes, rec.duration_s, sink=sink)
    assert seen == ["w2r-hil rows"]
    assert out.read_text(encoding="utf-8") == held.csv_text()
    assert streamed.rows == held.rows and streamed.transitions == held.transitions


def test_a_write_error_on_the_second_thread_fails_the_run_and_leaves_no_file(monkeypatch, tmp_path):
    rec = load(os.path.join(ROOT, "hil", "recordings", "walk_to_roll.csv"))
    view, _ = session.load_model(SPEC, view=True)
    monkeypatch.setattr(session, "THREADED_MIN_S", 0.0)
    monkeypatch.setattr(session, "QUIET_CHUNK_US", 300000)
    out = tmp_path / "out.csv"
    calls = []

    class Full(session.AtomicCsv):
        def write(self, text):
            calls.append(len(text))
            if len(calls) > 3:
                raise session.EmulationError("cannot write %s: No space left on device" % self.path)
            super().write(text)

    with pytest.raises(session.EmulationError, match="No space left on device"):
        with Full(str(out)) as sink:
            session.replay(session.Emulator(rec, view, SPEC), rec.modes, rec.duration_s, sink=sink)
    assert not out.exists() and os.listdir(tmp_path) == []
    assert len(calls) == 4, "nothing is written after the error"


def test_a_threaded_replay_started_while_an_exception_is_handled_writes_every_row(monkeypatch, tmp_path):
    # The writer drops what is queued only when the replay itself fails,
    # not because its caller happens to be in an except block.
    rec = load(os.path.join(ROOT, "hil", "recordings", "walk_to_roll.csv"))
    view, _ = session.load_model(SPEC, view=True)
    held = session.replay(session.Emulator(rec, view, SPEC), rec.modes, rec.duration_s)
    monkeypatch.setattr(session, "THREADED_MIN_S", 0.0)
    out = tmp_path / "out.csv"
    try:
        raise KeyError("handled")
    except KeyError:
        with session.AtomicCsv(str(out)) as sink:
            session.replay(session.Emulator(rec, view, SPEC), rec.modes, rec.duration_s, sink=sink)
    assert out.read_text(encoding="utf-8") == held.csv_text()
