"""codegen_runs.codegen, the in-process `w2r-codegen` most generator tests
use, gives what the real process gives: for the same argv (so the same paths
in the messages), cwd and environment, the same exit status, stdout and
stderr, byte for byte, and the same files, as `python -m w2r.codegen.cli`
and as the installed `w2r-codegen` console script."""
import io
import os
import re
import shutil
import subprocess
import sys

import pytest

from codegen_runs import codegen, exit_status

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


@pytest.mark.parametrize("code", [None, 0, 3, 256, 257, -1, True, "w2r-codegen: bye", [1]],
                         ids=lambda c: repr(c))
def test_exit_status_is_the_interpreters(code):
    # what sys.exit(code) at the end of a real process reports to its parent
    p = subprocess.run([sys.executable, "-S", "-c", f"import sys; sys.exit({code!r})"], capture_output=True, text=True)
    err = io.StringIO()
    assert (exit_status(code, err), err.getvalue()) == (p.returncode, p.stderr)
