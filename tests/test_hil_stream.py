"""Issue 27: `w2r-hil run --imu` on an hour of the 833 Hz roll recording
held 374 MiB, the hour's samples twice (the loader's and the HIL
library's). A recording of recording.STREAM_MIN bytes or more is checked
whole, then read again a block at a time as the replay goes (the library
lets go of the samples it has passed): the same run, byte for byte, as
the recording handed over whole (as a looping one still is), and every
defect still said before anything runs."""
import os

import pytest

from cli_runs import hil_run
from test_host_helpers import ROOT
from w2r.hil import recording

ROLL = os.path.join(ROOT, "hil", "recordings", "roll.csv")


@pytest.fixture(scope="module")
def long_recording(tmp_path_factory):
    """roll.csv's samples end to end, time going on, past STREAM_MIN bytes."""
    with open(ROLL) as f:
        lines = [x for x in f.read().splitlines() if x and not x.startswith("#")]
    header, body = lines[0], [x.split(",", 1) for x in lines[1:]]
    t = [float(a) for a, _ in body]
    lap = t[-1] + (t[1] - t[0])
    out, size, k = [], 0, 0
    while size < recording.STREAM_MIN + (1 << 20):
        for tt, (_, rest) in zip(t, body):
            out.append("%.6f,%s\n" % (k * lap + tt, rest))
            size += len(out[-1])
        k += 1
    path = tmp_path_factory.mktemp("rec") / "long.csv"
    path.write_text("# modes: roll@0\n" + header + "\n" + "".join(out))
    return path


def _peak_rss_mib(*args):
    """Peak RSS (MiB) of one whole `w2r-hil run ARGS` process."""
    import subprocess
    import sys
    probe = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
             "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.stderr.write(r.stderr); "
             "sys.exit(r.returncode)")
    r = subprocess.run([sys.executable, "-c", probe, sys.executable, "-m", "w2r.hil.cli", "run",
                        *map(str, args)], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return int(r.stdout) / 1024.0


@pytest.mark.slow
def test_a_replay_takes_the_same_memory_however_long_its_recording(tmp_path, long_recording):
    # three times the recording, three times the replay: before, each
    # minute of 833 Hz samples held ~5.6 MB (the loader's copy and the
    # library's), 34 MB more for the longer one; now a block of them
    text = long_recording.read_text()
    head, body = text.split("\n", 2)[:2], text.split("\n", 2)[2]
    rows = body.splitlines()
    lap = float(rows[-1].split(",", 1)[0]) + (float(rows[1].split(",", 1)[0]) - float(rows[0].split(",", 1)[0]))
    longer = tmp_path / "longer.csv"
    with open(longer, "w") as f:
        f.write("\n".join(head) + "\n")
        for k in range(3):
            for row in rows:
                t, rest = row.split(",", 1)
                f.write("%.6f,%s\n" % (float(t) + k * lap, rest))
    short = _peak_rss_mib("--imu", long_recording, "--csv", tmp_path / "a.csv", "--quiet")
    long = _peak_rss_mib("--imu", longer, "--csv", tmp_path / "b.csv", "--quiet")
    assert long - short < 10.0, (short, long)


@pytest.mark.slow
def test_a_streamed_replay_is_the_replay_of_the_whole_recording(tmp_path, long_recording):
    assert recording.load(str(long_recording), stream=True).streamed
    assert not recording.load(str(long_recording)).streamed
    # --loop hands the library the whole lap; within the first lap it is
    # the same replay
    for name, extra in (("streamed.csv", []), ("whole.csv", ["--loop"])):
        r = hil_run("--imu", long_recording, "--csv", tmp_path / name, "--duration", "150", "--quiet", *extra)
        assert r.returncode == 0, r.stderr
    assert (tmp_path / "streamed.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()


@pytest.mark.slow
def test_a_streamed_replay_runs_to_the_recordings_end(tmp_path, long_recording):
    whole = recording.load(str(long_recording))
    r = hil_run("--imu", long_recording, "--csv", tmp_path / "o.csv")
    assert r.returncode == 0, r.stderr
    assert "%.3f s virtual" % whole.duration_s in r.stdout, r.stdout


def test_a_defect_at_the_end_of_a_long_recording_is_said_before_the_run(tmp_path, long_recording):
    text = long_recording.read_text()
    bad = tmp_path / "bad.csv"
    n = text.count("\n")
    bad.write_text(text + "1e9x,0,0,1,0,0,0\n")
    r = hil_run("--imu", bad, "--csv", tmp_path / "o.csv")
    assert r.returncode == 2 and r.stderr == f"w2r-hil: {bad}:{n + 1}: t_s value '1e9x' is not a number\n", r.stderr
    assert sorted(os.listdir(tmp_path)) == ["bad.csv"]


@pytest.mark.slow
@pytest.mark.parametrize("segment", ["1", "2"])
def test_a_streamed_segment_of_a_long_monitor_log_is_that_segment(tmp_path, long_recording, segment):
    # a monitor log (seq and state columns) whose device restarted half-way:
    # the samples read again are the chosen segment's, wherever it starts
    header, *rows = [x for x in long_recording.read_text().splitlines() if not x.startswith("#")]
    half = len(rows) // 2
    t0 = float(rows[half].split(",", 1)[0])
    out = [header + ",seq,state"]
    for k, row in enumerate(rows):
        t, rest = row.split(",", 1)
        if k >= half:
            t = "%.6f" % (float(t) - t0)
        out.append("%s,%s,%d,STOP" % (t, rest, k % 256))
    log = tmp_path / "monitor.csv"
    log.write_text("# modes: roll@0\n" + "\n".join(out) + "\n")
    assert recording.load(str(log), segment=int(segment), stream=True).streamed
    for name, extra in (("streamed.csv", []), ("whole.csv", ["--loop"])):
        r = hil_run("--imu", log, "--segment", segment, "--csv", tmp_path / name, "--duration", "60", "--quiet",
                    *extra)
        assert r.returncode == 0, r.stderr
    assert (tmp_path / "streamed.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
