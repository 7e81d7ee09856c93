"""The Quick-start main job (`make demo`) end to end, sped up."""
import csv
import os
import signal
import stat
import subprocess
import sys
import time

import pytest


# The Quick start's main job, whole (~9 s of CPU beyond the native build):
# the slow tier's, like the other two demo runs here.
@pytest.mark.slow
def test_demo_leaves_csv_and_plot(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "w2r.hil.demo", "--speed", "8", "--plain", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    assert r.stdout.startswith("demo: generated the firmware's tables")
    assert "rounding (" not in r.stdout and "files written to" not in r.stdout   # codegen is quiet in the demo
    assert "serial device: /dev/pts/" in r.stdout
    with open(out / "roll.csv", newline="") as fh:
        rows = list(csv.DictReader(l for l in fh if not l.startswith("#")))
    assert len(rows) >= 700          # ~8.4 s of robot time at 100 Hz
    states = {row["state"] for row in rows}
    assert {"S1", "S2", "S3"} <= states
    assert os.path.getsize(out / "roll.png") > 10_000
    # Issue 22: the demo's `send roll` right after power-up waits for the
    # legs to home instead of collecting refusals: no command was rejected.
    with open(out / "live.csv", newline="") as fh:
        live = list(csv.DictReader(l for l in fh if not l.startswith("#")))
    assert live and {row["rx_errors"] for row in live} == {"0"}
    # Issue 23: watched untethered, over the NINA model's UDP socket: the
    # roll's states in the live log, the WiFi link up, its figures printed
    assert "demo: the robot on WiFi at udp://127.0.0.1:" in r.stdout
    assert {"S1", "S2"} <= {row["state"] for row in live}
    assert {row["wifi"] for row in live} == {"up"}
    link = [ln for ln in r.stderr.splitlines() if ln.startswith("wifi link: wifi up, RSSI -52 dBm, ")]
    assert len(link) == 1 and "frames per packet" in link[0] and "RTT median" in link[0], r.stderr
    assert "rolls" in r.stdout and "forward" in r.stdout
    names = sorted(p.name for p in out.iterdir())
    assert names == ["film.png", "live.csv", "roll.csv", "roll.gif", "roll.mcap", "roll.png", "trajectory.png"]
    modes = {stat.S_IMODE(os.stat(out / n).st_mode) for n in names}
    assert len(modes) == 1, modes                # one mode for every file (roll.csv was 0600)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]    # no staging folder left


@pytest.mark.slow
def test_demo_ctrl_c_is_one_line_and_leaves_the_output_as_it_was(tmp_path):
    out = tmp_path / "demo"
    out.mkdir()
    (out / "roll.csv").write_text("an earlier run\n")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # The terminal's Ctrl-C goes to its foreground process group: the demo's.
    p = subprocess.Popen([sys.executable, "-m", "w2r.hil.demo", "--speed", "2", "--plain", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    seen = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        seen.append(line)
        if not line or line.startswith("tel "):     # the monitor is watching
            break
    assert seen[-1].startswith("tel "), "".join(seen)
    os.killpg(p.pid, signal.SIGINT)
    rest, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    # stderr: what `w2r-host send` said before (homing), then the one line
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("roll: ")]
    assert lines == [f"w2r-demo: interrupted; {out} left as it was"], err
    assert "Traceback" not in rest
    assert {q.name: q.read_bytes() for q in out.iterdir()} == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["demo"]


@pytest.mark.slow
def test_demo_of_another_spec_leaves_the_robots_tables_alone(tmp_path):
    """`--gait examples/walking.yaml`: firmware/src/generated holds gait.yaml's
    tables (tracked); the demo says it does not replace them and runs on."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    gen = os.path.join(root, "firmware", "src", "generated")

    def tables():
        return {n: open(os.path.join(gen, n), "rb").read() for n in sorted(os.listdir(gen))
                if os.path.isfile(os.path.join(gen, n))}
    before = tables()
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "w2r.hil.demo", "--gait", os.path.join(root, "examples", "walking.yaml"),
                        "--speed", "8", "--duration", "3", "--plain", "--out", str(out)],
                       capture_output=True, text=True, timeout=300, cwd=root)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    assert r.stdout.splitlines()[0] == (
        "demo: not writing the firmware's tables: firmware/src/generated holds the files generated from gait.yaml, "
        "which the firmware in this project builds; to replace them with walking.yaml's give -o "
        "firmware/src/generated, or -o another folder")
    assert tables() == before
    assert (out / "roll.csv").exists()
