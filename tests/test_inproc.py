"""inproc.run_main, the in-process runner the host tests use for `w2r-host
decode`, `analyze` and `plot`, gives what the process gives: for the same
argv and cwd, the same exit status, stdout and stderr, byte for byte, and
the same files, as `python -m w2r.host.cli`; on a real log, on logs and
captures with errors, with a wrong --spec and on usage errors. A probe main
shows the same for what a capture of sys.stdout alone would miss (fd 2,
sys.__stderr__, a child process, exit codes that are not small integers,
warnings), and that an exception escaping main fails the test."""
import json
import os
import subprocess
import sys

import pytest

from inproc import run_main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TESTS = os.path.join(ROOT, "tests")
SPEC = os.path.join(ROOT, "gait.yaml")
REC = os.path.join(ROOT, "hil", "recordings", "roll.csv")
PROBE = os.path.join(TESTS, "inproc_probe.py")


def _process(cmd, argv, cwd, env=None, stdin=None):
    return subprocess.run(cmd + argv, capture_output=True, text=True, cwd=cwd, env=env, timeout=120,
                          **({"input": stdin} if stdin is not None else {"stdin": subprocess.DEVNULL}))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A folder with a real telemetry log (the firmware on the HIL replaying
    the bundled roll recording), it cut off mid-row, a physics-twin log, a
    raw capture whole, cut off and damaged, and a spec that does not
    validate."""
    from test_host_rawlog import write_capture
    from test_host_twin import roll_rows, write_csv

    from cli_runs import hil_run      # w2r-hil's entry point here: the log is an input, not the point
    d = tmp_path_factory.mktemp("faithful")
    log = d / "roll.csv"
    r = hil_run("--imu", REC, "--csv", log, "--quiet")
    assert r.returncode == 0, r.stderr
    text = log.read_text()
    (d / "cut.csv").write_text(text[:-7])
    write_csv(d / "twin.csv", roll_rows())
    offsets = write_capture(d / "run.raw")
    blob = (d / "run.raw").read_bytes()
    (d / "cut.raw").write_bytes(blob[:-5])
    (d / "damaged.raw").write_bytes(blob[:offsets[100]] + b"\x07junk" + blob[offsets[100]:])
    with open(SPEC, encoding="utf-8") as fh:
        spec = fh.read()
    assert "  duty_limit: 0.59" in spec
    (d / "bad.yaml").write_text(spec.replace("  duty_limit: 0.59", "  duty_limit: 1.5"))
    (d / "out").mkdir()
    return d


# id: (argv, with {d} for the folder above, the exit status expected, the
# output file compared); the status is checked too, so no case passes by
# comparing two outcomes that both went wrong the same way
CASES = {
    "analyze": (["analyze", "{d}/roll.csv", "--spec", SPEC], 0, None),
    "analyze-json": (["analyze", "{d}/roll.csv", "--spec", SPEC, "--json", "--distance-m", "0.4"], 0, None),
    "analyze-cut-off-last-line": (["analyze", "{d}/cut.csv", "--spec", SPEC], 0, None),
    "analyze-bundled-imu-recording": (["analyze", REC, "--spec", SPEC], 2, None),   # not a telemetry log
    "analyze-missing-log": (["analyze", "{d}/nope.csv", "--spec", SPEC], 2, None),
    "analyze-wrong-spec": (["analyze", "{d}/roll.csv", "--spec", "{d}/bad.yaml"], 2, None),
    "analyze-missing-spec": (["analyze", "{d}/roll.csv", "--spec", "{d}/none.yaml"], 2, None),
    "analyze-usage": (["analyze", "{d}/roll.csv", "--distance-m", "far"], 2, None),
    "plot": (["plot", "{d}/roll.csv", "-o", "{d}/out/p.png", "--spec", SPEC], 0, "out/p.png"),
    "plot-trajectory": (["plot", "--trajectory", "{d}/twin.csv", "-o", "{d}/out/t.png"], 0, "out/t.png"),
    "plot-trajectory-of-a-robot-log": (["plot", "--trajectory", "{d}/roll.csv", "-o", "{d}/out/t.png"], 2, None),
    "plot-missing-spec": (["plot", "{d}/roll.csv", "-o", "{d}/out/p.png", "--spec", "{d}/none.yaml"], 2, None),
    "plot-missing-folder": (["plot", "{d}/roll.csv", "-o", "{d}/nowhere/p.png"], 2, None),
    "plot-usage": (["plot", "{d}/roll.csv"], 2, None),
    "plot-help": (["plot", "--help"], 0, None),
    "decode": (["decode", "{d}/run.raw", "--csv", "{d}/out/d.csv"], 0, "out/d.csv"),
    "decode-cut-off": (["decode", "{d}/cut.raw", "--csv", "{d}/out/d.csv"], 0, "out/d.csv"),
    "decode-damaged": (["decode", "{d}/damaged.raw", "--csv", "{d}/out/d.csv"], 1, "out/d.csv"),
    "decode-missing-capture": (["decode", "{d}/nope.raw", "--csv", "{d}/out/d.csv"], 2, None),
    "decode-not-a-capture": (["decode", "{d}/roll.csv", "--csv", "{d}/out/d.csv"], 2, None),
    "decode-usage": (["decode", "{d}/run.raw"], 2, None),
    "no-verb": ([], 2, None),
}


def _outcome(r, folder, out):
    made = None
    if out is not None:
        path = folder / out
        made = path.read_bytes() if path.exists() else None
    left = sorted(p.name for p in (folder / "out").iterdir())
    for p in (folder / "out").iterdir():
        p.unlink()
    return r.returncode, r.stdout, r.stderr, made, left


def _figures_open():
    if "matplotlib.pyplot" not in sys.modules:
        return []
    return sys.modules["matplotlib.pyplot"].get_fignums()


# The plots, drawn twice each (in this process and as the process): over
# 1 s of CPU, the slow tier's.
@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.slow) if c in ("plot", "plot-trajectory") else c
                                  for c in CASES])
def test_same_outcome_as_the_process(files, case):
    from w2r.host.cli import main
    template, status, out = CASES[case]
    argv = [a.replace("{d}", str(files)) for a in template]
    real = _outcome(_process([sys.executable, "-m", "w2r.host.cli"], argv, ROOT), files, out)
    here = _outcome(run_main(main, argv, cwd=ROOT, prog="w2r-host"), files, out)
    assert real[0] == status, real[2]
    if status == 0:
        assert real[1] or real[3], "the case should print or write something"
    else:
        assert real[2].strip(), "an error should say something on stderr"
    if out is not None:
        assert real[3] is not None, f"{out} was not written"
    assert here[0] == real[0], here[2]
    assert here[1] == real[1]
    assert here[2] == real[2]
    assert here[3] == real[3], f"{out} differs"       # the PNG and CSV files, byte for byte
    assert here[4] == real[4]                          # and nothing else left behind
    assert _figures_open() == []


@pytest.mark.slow
def test_plots_in_one_process_leave_no_state_behind(files):
    """One pytest worker draws many plots: each must come out as from a
    fresh process (no figure left open, matplotlib's settings untouched),
    so the same log drawn after other plots gives the same PNG bytes."""
    from w2r.host.cli import main

    def plot(*argv, out):
        r = run_main(main, [*argv, "-o", str(files / "out" / out)], cwd=ROOT)
        assert r.returncode == 0, r.stderr
        assert _figures_open() == []
        return (files / "out" / out).read_bytes()

    first = plot("plot", files / "roll.csv", "--spec", SPEC, out="a.png")
    import matplotlib
    settings = dict(matplotlib.rcParams)
    plot("plot", "--trajectory", files / "twin.csv", out="t.png")
    plot("plot", files / "cut.csv", out="c.png")
    again = plot("plot", files / "roll.csv", "--spec", SPEC, out="b.png")
    assert dict(matplotlib.rcParams) == settings
    # (that the in-process plot is the fresh process's, byte for byte, is
    # test_same_outcome_as_the_process[plot])
    assert first == again
    for p in (files / "out").iterdir():
        p.unlink()


# ---------------------------------------------------------------- the runner itself, on a probe main

def _both(argv, cwd=ROOT, env=None, stdin=None):
    from inproc_probe import probe
    real = _process([sys.executable, PROBE], argv, cwd, env, stdin)
    here = run_main(probe, argv, cwd=cwd, env=env, stdin=stdin, prog=PROBE)
    return real, here


def _same(real, here):
    assert (here.returncode, here.stdout, here.stderr) == (real.returncode, real.stdout, real.stderr)


def test_fds_dunder_streams_children_and_newlines_are_captured_as_by_the_process():
    real, here = _both(["streams"])
    assert real.returncode == 0, real.stderr
    assert "straight to fd 2" in real.stderr and "child stderr" in real.stderr and "\u20ac\nend" in real.stdout
    assert "stdout False False False False False\n" in real.stdout
    _same(real, here)


@pytest.mark.parametrize("unbuffered", ["", "1"])
def test_stdout_is_buffered_as_on_a_pipe(unbuffered):
    # block-buffered stdout: the fd's and the child's lines come first
    # unless PYTHONUNBUFFERED is set (as it is in some CI images)
    env = dict(os.environ, PYTHONUNBUFFERED=unbuffered)
    real, here = _both(["streams"], env=env)
    first = "stdout False" if unbuffered else "straight to fd 1\nchild stdout\nstdout False"
    assert real.stdout.startswith(first)
    _same(real, here)


@pytest.mark.parametrize("how", ["return", "raise"])
@pytest.mark.parametrize("code, status", [(None, 0), (0, 0), (3, 3), (258, 2), (-1, 255), (True, 1),
                                          ("a message as the exit code", 1), ([1, 2], 1)])
def test_exit_status_is_what_sys_exit_gives(how, code, status):
    real, here = _both([how, json.dumps(code)])
    assert real.returncode == status
    _same(real, here)


def test_warnings_are_a_fresh_interpreters_on_stderr_each_run():
    real, here = _both(["warn"])
    assert "UserWarning: a user warning" in real.stderr and "DeprecationWarning" in real.stderr
    assert "Pending" not in real.stderr and real.stderr.count("UserWarning: a user warning") == 1
    _same(real, here)
    _same(real, _both(["warn"])[1])       # shown again: the next run is another process


def test_cwd_env_and_stdin_are_the_runs_and_are_restored(tmp_path):
    cwd, environ = os.getcwd(), dict(os.environ)
    env = {"PATH": os.environ.get("PATH", ""), "W2R_PROBE": "set"}
    os.environ["W2R_ABSENT"] = "the run's env replaces this one"
    try:
        real, here = _both(["where"], cwd=tmp_path, env=env)
        assert real.stdout == f"{tmp_path} set False inproc_probe.py\n"
        _same(real, here)
        _same(*_both(["stdin"], stdin="read from stdin\n"))
        _same(*_both(["stdin"]))          # no stdin given: empty, as /dev/null
    finally:
        del os.environ["W2R_ABSENT"]
    assert os.getcwd() == cwd and dict(os.environ) == environ


def test_an_exception_escaping_main_fails_the_test_and_everything_is_restored(tmp_path):
    from inproc_probe import probe
    cwd, environ, streams, argv = os.getcwd(), dict(os.environ), (sys.stdout, sys.stderr, sys.stdin), sys.argv
    with pytest.raises(ValueError, match="a bug in the tool") as info:
        run_main(probe, ["crash"], cwd=tmp_path, env={"W2R_PROBE": "x"})
    notes = "".join(getattr(info.value, "__notes__", []))
    assert "half the output" in notes and "and a message" in notes
    assert (os.getcwd(), dict(os.environ), (sys.stdout, sys.stderr, sys.stdin), sys.argv) == \
        (cwd, environ, streams, argv)
    # the process says the same with a traceback and status 1
    real = _process([sys.executable, PROBE], ["crash"], ROOT)
    assert real.returncode == 1 and "ValueError: a bug in the tool" in real.stderr
