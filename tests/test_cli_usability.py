"""What a person sees first: --version, help texts, `w2r-host ports`, shell
completion. Through the real command lines (as processes, but for the one
test of what a run says of its fault, in this process)."""
import os
import subprocess
import sys

import pytest

from toolchains import skip_unless
from w2r.codegen import load_spec

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "gait.yaml")
MODULES = {"w2r-codegen": "w2r.codegen.cli", "w2r-host": "w2r.host.cli", "w2r-hil": "w2r.hil.cli",
           "w2r-design": "w2r.codegen.design.cli"}


def tool(name, *args, cwd=ROOT, env=None):
    return subprocess.run([sys.executable, "-m", MODULES[name], *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=120, env=env)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_version(name):
    from importlib.metadata import version
    r = tool(name, "--version")
    assert r.returncode == 0, r.stderr
    first = r.stdout.splitlines()[0]
    assert first.startswith(f"{name} {version('walk2roll')} ")
    if name != "w2r-design":   # the tools that build from, or decode with, a spec
        assert f"hash 0x{load_spec(SPEC).spec_hash:08x}" in r.stdout


def test_get_set_help_list_parameters_with_ranges():
    layout_params = load_spec(SPEC).params
    for verb in ("get", "set"):
        r = tool("w2r-host", verb, "--help")
        assert r.returncode == 0
        for p in layout_params:
            line = next(ln for ln in r.stdout.splitlines() if ln.strip().startswith(p.name + " "))
            assert f"{p.lo:g} .. {p.hi:g}" in line and (p.unit in line)


def test_decode_has_a_description_and_options_say_defaults():
    r = tool("w2r-host", "decode", "--help")
    assert "Rebuild the telemetry log CSV from a raw capture" in " ".join(r.stdout.split())
    r = tool("w2r-host", "monitor", "--help")
    text = " ".join(r.stdout.split())
    assert "(default 1 s)" in text and "bit/s" in text and "default: run until q or Ctrl-C" in text


def test_ports_lists_and_marks():
    from w2r.host.ports import Port
    uno = Port("/dev/ttyACM0", 0x03EB, 0x2145, "mEDBG CMSIS-DAP")
    other = Port("/dev/ttyUSB0", 0x0403, 0x6001, "FT232R USB UART")
    assert uno.is_robot_board and "03eb:2145" in uno.line() and uno.line().endswith("<- UNO WiFi Rev2")
    assert not other.is_robot_board and "<-" not in other.line()
    r = tool("w2r-host", "ports")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("port") or r.stdout.startswith("no serial ports")


def test_monitor_without_port_says_what_it_found():
    from w2r.host.ports import list_ports, robot_ports
    skip_unless(not robot_ports(list_ports()), "a real UNO WiFi Rev2 is plugged in here")
    r = tool("w2r-host", "monitor", "--duration", "1")
    assert r.returncode == 2
    assert r.stderr.startswith("w2r-host monitor: no UNO WiFi Rev2 found (USB 03eb:2145)")
    assert r.stderr.strip().count("\n") == 0


@pytest.mark.parametrize("name,line,want", [
    ("w2r-host", "w2r-host mon", "monitor"),
    ("w2r-hil", "w2r-hil run --fa", "--fault"),
    ("w2r-design", "w2r-design sea", "search"),
    ("w2r-codegen", "w2r-codegen gait.yaml --dia", "--diagram"),
])
def test_shell_completion(name, line, want, tmp_path):
    # argcomplete's protocol: the shell sets these and reads fd 8
    out = tmp_path / "completions"
    env = dict(os.environ, _ARGCOMPLETE="1", _ARGCOMPLETE_IFS="\n", COMP_LINE=line, COMP_POINT=str(len(line)),
               _ARGCOMPLETE_SUPPRESS_SPACE="1")
    with open(out, "w") as fh:
        saved = os.dup(8) if _is_open(8) else None
        os.dup2(fh.fileno(), 8)
        try:
            subprocess.run([sys.executable, "-m", MODULES[name]], cwd=ROOT, env=env, pass_fds=(8,),
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=60)
        finally:
            if saved is None:
                os.close(8)
            else:
                os.dup2(saved, 8)
                os.close(saved)
    assert want in [w.strip() for w in out.read_text().split("\n")]


def _is_open(fd):
    try:
        os.fstat(fd)
        return True
    except OSError:
        return False


def test_hil_run_names_the_fault_and_its_time(tmp_path):
    # the run's and analyze's outcome, through their entry points in this
    # process (cli_runs.hil_run, test_host_helpers.run: the process's status
    # and output, tests/test_codegen_runs.py and tests/test_inproc.py); the
    # next test runs `w2r-hil run` as the process
    from cli_runs import hil_run
    from test_host_helpers import run as host
    log = tmp_path / "f.csv"
    r = hil_run("--imu", os.path.join(ROOT, "hil", "recordings", "roll.csv"), "--fault", "imu-freeze@2",
                "--csv", log)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    summary = lines[-1]
    assert summary.startswith("w2r-hil run: ")
    # Where the firmware's telemetry first shows the fault, and the state it struck in.
    import csv
    rows = list(csv.DictReader(x for x in open(log) if not x.startswith("#")))
    k = next(i for i, row in enumerate(rows) if row["fault"] != "none")
    name, t, state = rows[k]["fault"], float(rows[k]["t_s"]), rows[k - 1]["state"]
    assert name == "imu_timeout"
    injected = "    2.000 s  fault imu-freeze injected (--fault imu-freeze@2)"
    reported = f"{t:9.3f} s  fault {name} reported by the firmware (in {state})"
    stop = next(ln for ln in lines if ln.endswith("-> STOP"))
    # in time order among the transitions
    assert lines.index(injected) < lines.index(stop) and injected in lines and reported in lines
    times = [float(ln.split()[0]) for ln in lines[:-1] if not ln.startswith("device: ")]
    assert times == sorted(times)
    assert f"faults: injected imu-freeze at 2.000 s; reported {name} at {t:.3f} s (in {state});" in summary
    # analyze says the same of the log
    a = host("analyze", log)
    assert f"faults        {name} at {t:.3f} s (in {state})" in a.stdout.splitlines()


def test_hil_run_without_a_fault_says_none(tmp_path):
    r = tool("w2r-hil", "run", "--imu", os.path.join(ROOT, "hil", "recordings", "roll.csv"), "--csv",
             tmp_path / "ok.csv")
    assert r.returncode == 0, r.stderr
    assert "; faults: none; " in r.stdout.splitlines()[-1]
    assert not [ln for ln in r.stdout.splitlines() if "fault" in ln and not ln.startswith("w2r-hil run:")]


@pytest.mark.slow
def test_plot_names_the_run_and_every_axis_has_its_unit(tmp_path):
    import datetime
    import re

    from w2r.host import logfile, plot
    log = tmp_path / "walk.csv"
    r = tool("w2r-hil", "run", "--imu", os.path.join(ROOT, "hil", "recordings", "walk.csv"), "--mode", "walk",
             "--csv", log, "--quiet")
    assert r.returncode == 0, r.stderr
    p = tool("w2r-host", "plot", log, "-o", tmp_path / "walk.png", "--spec", SPEC)
    assert p.returncode == 0, p.stderr
    model = load_spec(SPEC)
    data = logfile.load(str(log))
    drawn = plot.plot(data, str(tmp_path / "again.png"), model.state_names, model.robot["name"], SPEC)
    title = drawn["title"]
    day = datetime.datetime.fromtimestamp(os.path.getmtime(log)).strftime("%Y-%m-%d")
    assert model.robot["name"] in title and "mode " in title and "walk" in title and day in title
    labels = [label for label, _ in drawn["axes"][:3]] + [drawn["xlabel"]]
    assert all(re.search(r"\((deg|%|s)\)", label) for label in labels), labels
    assert "duty (%)" in labels
    # walking: theta_G is scaled to the data, not to the whole circle
    body = data.cols["body_deg"]
    lo, hi = drawn["axes"][0][1]
    assert lo <= min(body) and hi >= max(body) and hi - lo < 0.5 * 370
