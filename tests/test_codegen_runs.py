"""codegen_runs.codegen, the in-process `w2r-codegen` most generator tests
use, gives what the real process gives: for the same argv (so the same paths
in the messages), cwd and environment, the same exit status, stdout and
stderr, byte for byte, and the same files, as `python -m w2r.codegen.cli`
and as the installed `w2r-codegen` console script. So does
cli_runs.hil_run, the in-process `w2r-hil run` of the HIL and twin tests,
as `python -m w2r.hil.cli run`, and it leaves the test process as it found
it. Both go through tests/inproc.run_main."""
import os
import re
import shutil
import subprocess
import sys

import pytest

from codegen_runs import codegen

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _console_script():
    # installed beside the interpreter (pip install -e . into .venv)
    path = os.path.join(os.path.dirname(sys.executable), "w2r-codegen")
    if not os.path.exists(path):
        path = shutil.which("w2r-codegen")
    if not path:
        pytest.fail("the w2r-codegen console script is not installed beside " + sys.executable)
    return path


# id: expected exit status (so no case compares two empty outcomes and passes)
CASES = {
    "valid": 0,                  # files written, the summary with its roundings on stdout
    "valid-with-warnings": 0,    # warnings on stderr and the summary on stdout
    "several-errors": 2,
    "yaml-syntax": 2,
    "non-ascii-name": 2,         # an echoed source line that is not ASCII
    "missing-file": 2,
    "bad-option": 2,             # argparse: usage and exit 2 through SystemExit
    "no-arguments": 2,
    "check-stale": 1,
    "version": 0,                # argparse's parser.exit(0) after printing
    "relative-in-cwd-env": 0,    # cwd= and env= as a call site passes them
}


# The console script is the same main behind another argv[0]: a success, an
# error and argparse's usage (which names the program) show it; every case
# through it would cost a fresh interpreter each for nothing more.
CONSOLE_SCRIPT_TOO = ("valid", "several-errors", "bad-option")


def _case(name, tmp_path, text):
    """(argv, cwd, env, prepare): prepare() puts the folder back into the
    state the run starts from (each runner gets the same one)."""
    spec, out = tmp_path / "gait.yaml", tmp_path / "gen"
    cwd, env = None, None
    argv = [str(spec), "-o", str(out)]
    if name == "valid-with-warnings":
        text = text.replace("entry: [{inc: rolls}]", "entry: [{inc: rols}]", 1)
    elif name == "several-errors":
        text = text.replace("  duty_limit: 0.59", "  duty_limit: 1.5").replace("  odr_hz: 208", "  odr_hz: 200")
        text = text.replace('"theta_G < theta_S3"', '"theta < theta_S3"')
    elif name == "yaml-syntax":
        text = text.replace("  battery_v: 7.4", "  battery_v: [7.4")
    elif name == "non-ascii-name":
        text = re.sub(r"\bC\b", "Zustand_ä", text)
    elif name == "missing-file":
        argv = [str(tmp_path / "nope.yaml"), "-o", str(out)]
    elif name == "bad-option":
        argv = [str(spec), "--frobnicate"]
    elif name == "no-arguments":
        argv = []
    elif name == "check-stale":
        argv = [str(spec), "-o", str(out), "--check"]
    elif name == "version":
        argv = ["--version"]
    elif name == "relative-in-cwd-env":
        cwd = tmp_path
        env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"))
        argv = ["gait.yaml", "--diagram", "d.mmd"]
        # a PlatformIO project: without -o the files go to its src_dir's generated/
        (tmp_path / "platformio.ini").write_text("[platformio]\nsrc_dir = firmware/src\n", encoding="utf-8")
    spec.write_text(text, encoding="utf-8")

    def prepare():
        for made in (out, tmp_path / "firmware", tmp_path / "cache"):
            shutil.rmtree(made, ignore_errors=True)
        for made in (tmp_path / "d.mmd",):
            if made.exists():
                made.unlink()
        if name == "check-stale":
            out.mkdir()
            (out / "w2r_gait.h").write_text("// stale\n")
    return argv, cwd, env, prepare


def _files(tmp_path):
    """Every file under tmp_path but the spec: what the run wrote."""
    found = {}
    for folder, _, names in os.walk(tmp_path):
        for n in names:
            path = os.path.join(folder, n)
            rel = os.path.relpath(path, tmp_path)
            if rel != "gait.yaml":
                with open(path, "rb") as fh:
                    found[rel] = fh.read()
    return found


def _process(cmd, argv, cwd, env):
    # bytes decoded as they are, no newline translation: what was printed
    p = subprocess.run(cmd + argv, capture_output=True, cwd=cwd, env=env, timeout=120)
    return p.returncode, p.stdout.decode("utf-8"), p.stderr.decode("utf-8")


@pytest.mark.parametrize("name", list(CASES))
def test_in_process_run_is_the_process(tmp_path, default_spec_text, name):
    argv, cwd, env, prepare = _case(name, tmp_path, default_spec_text)
    runners = {"python -m w2r.codegen.cli": lambda: _process([sys.executable, "-m", "w2r.codegen.cli"], argv, cwd, env)}
    if name in CONSOLE_SCRIPT_TOO:
        runners["w2r-codegen"] = lambda: _process([_console_script()], argv, cwd, env)
    here, environ = os.getcwd(), dict(os.environ)
    prepare()
    r = codegen(*argv, cwd=cwd, env=env)
    assert os.getcwd() == here and dict(os.environ) == environ, "cwd or environment not restored"
    got = (r.returncode, r.stdout, r.stderr)
    wrote = _files(tmp_path)
    assert r.returncode == CASES[name], r.stderr
    if r.returncode:
        assert r.stderr, "a failing run says why"
    for label, run in runners.items():
        prepare()
        want = run()
        assert got == want, f"in-process {got!r}\n{label} {want!r}"
        assert _files(tmp_path) == wrote, label
    if name in ("valid", "relative-in-cwd-env"):
        assert len(wrote) >= 5 and r.stdout and r.stderr == ""
    if name == "relative-in-cwd-env":
        assert any(p.startswith(os.path.join("cache", "w2r", "layouts")) for p in wrote), wrote


# ------------------------------------------------------------ w2r-hil run

REC = os.path.join(ROOT, "hil", "recordings", "roll.csv")

# id: expected exit status (as above: no case compares two empty outcomes)
HIL_CASES = {
    "replay": 0,                 # the transitions and the summary on stdout, the CSV
    "physics": 0,                # the twin's summary lines, ground-truth columns, the film (matplotlib)
    "req-mode-log": 0,           # exit 0 with a note on stderr (modes from the req_mode column)
    "relative-in-cwd-env": 0,    # relative paths under cwd=, env= as a call site passes them
    "missing-recording": 2,
    "bad-option": 2,             # argparse: one line and exit 2 through SystemExit
    "bad-gait": 2,               # the spec's diagnostics
    "unwritable-csv": 2,         # a missing folder: a bad argument, said before the run
}


def _hil_case(name, tmp_path, spec_text):
    """(argv after `run`, cwd, env, prepare) as _case gives them."""
    out = tmp_path / "out.csv"
    cwd, env = None, None
    argv = ["--imu", REC, "--csv", out]
    if name == "physics":
        # a strip of two frames: the default eight cost each run 0.7 s of
        # CPU in drawing for nothing a second frame does not show
        argv = ["--physics", "--mode", "roll", "--duration", "1", "--csv", out, "--film", tmp_path / "film.png",
                "--film-every", "0.2"]
    elif name == "req-mode-log":
        # the bundled recording without its '# modes:' line, the requests in a column instead
        log = tmp_path / "log.csv"
        lines = [x for x in open(REC, encoding="utf-8").read().splitlines() if not x.startswith("# modes:")]
        head = next(i for i, x in enumerate(lines) if x.startswith("t_s,"))
        body = [x + "," + ("stop" if float(x.split(",", 1)[0]) < 1 else "roll") for x in lines[head + 1:]]
        log.write_text("\n".join(lines[:head] + [lines[head] + ",req_mode"] + body) + "\n", encoding="utf-8")
        argv = ["--imu", log, "--csv", out]
    elif name == "relative-in-cwd-env":
        shutil.copyfile(REC, tmp_path / "rec.csv")
        cwd, env = tmp_path, dict(os.environ, W2R_MJCF_CACHE=str(tmp_path / "mjcf"))
        argv = ["--imu", "rec.csv", "--csv", "out.csv", "--quiet"]
    elif name == "missing-recording":
        argv = ["--imu", tmp_path / "nope.csv", "--csv", out]
    elif name == "bad-option":
        argv = ["--imu", REC, "--csv", out, "--frobnicate"]
    elif name == "bad-gait":
        spec = tmp_path / "gait.yaml"
        spec.write_text(spec_text.replace("  duty_limit: 0.59", "  duty_limit: 1.5"), encoding="utf-8")
        argv = ["--imu", REC, "--gait", spec, "--csv", out]
    elif name == "unwritable-csv":
        argv = ["--imu", REC, "--csv", tmp_path / "no" / "such" / "dir" / "out.csv"]
    argv = [str(a) for a in argv]

    def prepare():
        for made in os.listdir(tmp_path):
            if made not in ("log.csv", "rec.csv", "gait.yaml"):
                path = tmp_path / made
                shutil.rmtree(path) if path.is_dir() else path.unlink()
    return argv, cwd, env, prepare


def _open_files():
    """fd: what it is open on. Not the fonts matplotlib has drawn with: its
    font cache keeps them open, once per process (the first film opens them)."""
    out = {}
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(os.path.join("/proc/self/fd", fd))
        except FileNotFoundError:    # listdir's own, closed again
            continue
        if not target.endswith((".ttf", ".otf")):
            out[fd] = target
    return out


def _process_state():
    """What a run in this process must leave as it found it."""
    import gc
    import signal
    state = {"gc": (gc.isenabled(), gc.get_freeze_count()), "cwd": os.getcwd(), "env": dict(os.environ),
             "argv": list(sys.argv), "fds": _open_files(),
             "signals": {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGPIPE)}}
    if "matplotlib" in sys.modules:
        import matplotlib
        import matplotlib.pyplot as plt
        state["figures"] = plt.get_fignums()
        # the backend is chosen once (Agg, files only) by whichever draws first
        state["rc"] = {k: v for k, v in matplotlib.rcParams.items() if k != "backend"}
    return state


# physics: the twin's run and its film, twice (over 1 s of CPU): the slow tier's.
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "physics" else n
                                  for n in HIL_CASES])
def test_in_process_hil_run_is_the_process(tmp_path, default_spec_text, name):
    from cli_runs import hil_run
    argv, cwd, env, prepare = _hil_case(name, tmp_path, default_spec_text)
    before = _process_state()
    prepare()
    r = hil_run(*argv, cwd=cwd, env=env)
    after = _process_state()
    if "rc" in after and "rc" not in before:
        before.update(figures=[], rc=after["rc"])   # matplotlib imported by this run: nothing open
    assert after == before, "the run left the test process changed"
    got = (r.returncode, r.stdout, r.stderr)
    wrote = _files(tmp_path)
    assert r.returncode == HIL_CASES[name], r.stderr
    if r.returncode:
        assert r.stderr.startswith("w2r-hil") and "Traceback" not in r.stderr, r.stderr
        assert r.stdout == "" and not [p for p in wrote if p.endswith("out.csv")]
    else:
        assert r.stdout.count("\n") >= (0 if "--quiet" in argv else 1)
        out = wrote[next(p for p in wrote if p.endswith("out.csv"))]
        assert out.startswith(b"# format: walk2roll-log") and b"\nt_s," in out   # the record, the header
    assert bool(r.stderr) == (name not in ("replay", "physics", "relative-in-cwd-env")), r.stderr
    prepare()
    want = _process([sys.executable, "-m", "w2r.hil.cli", "run"], argv, cwd, env)
    assert got == want, f"in-process {got!r}\npython -m w2r.hil.cli {want!r}"
    assert _files(tmp_path) == wrote
    if name == "physics":
        assert "twin: from " in r.stdout and b"world_x_m" in wrote["out.csv"]
        assert wrote["film.png"][:8] == b"\x89PNG\r\n\x1a\n"


def test_hil_run_refuses_sanitize():
    # main would exec the interpreter under the ASan runtime: over the test process
    from cli_runs import hil_run
    with pytest.raises(ValueError, match="--sanitize"):
        hil_run("--sanitize", "--imu", REC, "--csv", "/dev/null")


# ------------------------------------------------------------ w2r-design, bad input

@pytest.mark.parametrize("argv", [
    ["tune", "gait.yaml", "--trials", "8", "--tune", "nosuch", "-o", "{tmp}/t.yaml"],
    ["search", "-n", "3", "--simulate-top", "5", "-o", "{tmp}/d.csv"],
    # a refused connection after distributed's import (over 1 s): slow
    pytest.param(["tune", "gait.yaml", "--scheduler", "tcp://127.0.0.1:9", "-o", "{tmp}/t.yaml"],
                 marks=pytest.mark.slow),
    ["tune"],
], ids=["unknown-tunable", "simulate-more-than-searched", "unreachable-scheduler", "usage"])
def test_in_process_design_run_is_the_process(tmp_path, argv):
    from cli_runs import design_run
    argv = [a.format(tmp=tmp_path) for a in argv]
    here = design_run(*argv, cwd=ROOT)
    assert here.returncode == 2 and here.stderr.startswith(("w2r-design: ", "usage: w2r-design")), here.stderr
    assert list(tmp_path.iterdir()) == []
    real = _process([sys.executable, "-m", "w2r.codegen.design.cli"], argv, ROOT, None)
    assert (here.returncode, here.stdout, here.stderr) == real
    assert list(tmp_path.iterdir()) == []
