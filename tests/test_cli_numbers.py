"""Every numeric argument of w2r-hil and w2r-host is checked before anything
runs (issue 13): nan, inf, huge, negative and zero values, and times past the
end of the run, are one sentence on stderr naming the argument, exit 2, and
no output file."""
import os
import subprocess
import sys

import pytest

from cli_runs import hil_run

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REC = os.path.join(ROOT, "hil", "recordings", "roll.csv")   # 8.449 s long


def run(module, *args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


HIL = [
    (["run", "--duration", "nan"], "argument --duration: nan is not a finite number"),
    (["run", "--duration", "inf"], "argument --duration: inf is not a finite number"),
    (["run", "--duration", "1e12"], "argument --duration: 1e12 s is outside (0, 3600]"),
    (["run", "--duration", "-1"], "argument --duration: -1 s is outside (0, 3600]"),
    (["run", "--duration", "0"], "argument --duration: 0 s is outside (0, 3600]"),
    (["run", "--duration", "ten"], "argument --duration: 'ten' is not a number"),
    (["run", "--serial-noise", "nan"], "argument --serial-noise: nan is not a finite number"),
    (["run", "--serial-noise", "1.5"], "argument --serial-noise: 1.5 is outside 0..1"),
    (["run", "--fault", "imu-freeze@99999999999999999999"], "argument --fault: @99999999999999999999 is past any run"),
    (["run", "--fault", "imu-freeze@nan"], "argument --fault: 'imu-freeze@nan' is not a fault"),
    (["run", "--fault", "encoder-stuck:rear@-1"], "argument --fault: 'encoder-stuck:rear@-1' is not a fault"),
    (["run", "--fault", "encoder-stuck:front@9"], "--fault encoder-stuck:front@9 is past the end of the run at 8.449 s "
                                                  "(the recording's length)"),
    (["run", "--fault", "imu-freeze@3", "--duration", "2"], "--fault imu-freeze@3 is past the end of the run at 2.000 s "
                                                             "(--duration)"),
    (["run", "--mode", "roll@9"], "--mode roll@9 is past the end of the run at 8.449 s"),
    (["run", "--mode", "roll@1e3"], "argument --mode: 'roll@1e3' is not a mode"),
    (["serve", "--speed", "inf"], "argument --speed: inf is not a finite number"),
    (["serve", "--speed", "nan"], "argument --speed: nan is not a finite number"),
    (["serve", "--speed", "-2"], "argument --speed: the speed must be positive, not -2"),
    (["serve", "--fault", "imu-freeze@8.5"], "--fault imu-freeze@8.5 is past the end of the run at 8.449 s"),
]


@pytest.mark.parametrize("args,fragment", HIL, ids=[" ".join(a) for a, _ in HIL])
def test_hil_numbers(tmp_path, args, fragment):
    out = tmp_path / "out.csv"
    if args[0] == "run":
        r = hil_run("--imu", REC, "--csv", out, *args[1:], cwd=ROOT)
    else:   # serve stays a process (it would serve on a pty)
        r = run("w2r.hil.cli", args[0], "--imu", REC, *args[1:])
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and fragment in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert r.stdout == "" and not out.exists()


def test_hil_fault_time_with_loop_has_no_end(tmp_path):
    # serve --loop never ends, so a late fault is legitimate: the argument
    # check passes and the only failure left is the missing link directory
    r = run("w2r.hil.cli", "serve", "--imu", REC, "--loop", "--fault", "imu-freeze@100",
            "--link", tmp_path / "no" / "such" / "dir" / "tty")
    assert r.returncode == 2 and "cannot create the link" in r.stderr, r.stderr


HOST = [
    (["monitor", "/dev/null", "--timeout", "nan"], "argument --timeout: nan is outside (0, 60]"),
    (["monitor", "/dev/null", "--timeout", "-1"], "argument --timeout: -1 is outside (0, 60]"),
    (["get", "/dev/null", "pid.front.kp", "--timeout", "1e12"], "argument --timeout: 1e12 is outside (0, 60]"),
    (["send", "/dev/null", "roll", "--timeout", "0"], "argument --timeout: 0 is outside (0, 60]"),
    (["monitor", "/dev/null", "--duration", "inf"], "argument --duration: inf is outside (0, 604800]"),
    (["monitor", "/dev/null", "--duration", "-1"], "argument --duration: -1 is outside (0, 604800]"),
    (["monitor", "/dev/null", "--duration", "1e12"], "argument --duration: 1e12 is outside (0, 604800]"),
    (["monitor", "/dev/null", "--baud", "0"], "argument --baud: 0 is not one of the baud rates"),
    (["set", "/dev/null", "pid.front.kp", "1", "--baud", "115200.5"], "argument --baud: '115200.5' is not a baud rate"),
    (["analyze", "x.csv", "--distance-m", "nan"], "argument --distance-m: nan is outside (0, 1e+06]"),
    (["analyze", "x.csv", "--distance-m", "-3"], "argument --distance-m: -3 is outside (0, 1e+06]"),
    (["set", "/dev/null", "pid.front.kp", "nan"], "value 'nan' for pid.front.kp is not a finite number"),
    (["set", "/dev/null", "pid.front.kp", "1e999"], "value '1e999' for pid.front.kp is not a finite number"),
]


@pytest.mark.parametrize("args,fragment", HOST, ids=[" ".join(a) for a, _ in HOST])
def test_host_numbers(args, fragment):
    r = run("w2r.host.cli", *args)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and fragment in r.stderr and "Traceback" not in r.stderr, r.stderr


PHYSICS = [
    (["--friction", "nan"], "argument --friction: nan must be a positive number"),
    (["--friction", "inf"], "argument --friction: inf must be a positive number"),
    (["--friction", "1e300"], "friction 1e+300 must be in (0, 5]"),
    (["--slope-deg", "nan"], "argument --slope-deg: nan is outside -30..30 degrees"),
    (["--step-mm", "10@100000000000000000000"], "step position 1e+20 m must be in [0.1, 100]"),
    (["--imu-noise", "nan"], "argument --imu-noise: nan is outside 0..100"),
    (["--imu-noise", "1e300"], "argument --imu-noise: 1e300 is outside 0..100"),
    (["--duration", "inf"], "argument --duration: inf is not a finite number"),
]


@pytest.mark.parametrize("args,fragment", PHYSICS, ids=[" ".join(a) for a, _ in PHYSICS])
def test_hil_physics_numbers(tmp_path, args, fragment):
    out = tmp_path / "out.csv"
    r = hil_run("--physics", "--csv", out, *args, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and fragment in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not out.exists()
