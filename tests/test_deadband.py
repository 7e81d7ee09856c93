"""The PID deadband (pid.<leg>.deadband_deg) through the real command line:
set at power-up over the link (`w2r-hil run --set`, the param frames a
robot owner's `w2r-host set` sends), range-checked on the device, and in the
twin a leg holding inside its band draws no duty. The firmware's side in
detail: firmware/test/test_pid.cpp (band edges, the held integral, the
reference PID)."""

import os

import pytest

from cli_runs import hil, rows
from codegen_runs import codegen

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SPEC = os.path.join(ROOT, "gait.yaml")
REC = os.path.join(ROOT, "hil", "recordings", "roll.csv")
BAND_DEG = 1.5
# 1.5 deg is floor(1.5 x 13.636 + 0.5) = 20 counts = 1.467 deg; the log's
# angles are centidegrees of the counts at the frame's instant, so rows
# well inside it (one count, 0.07 deg, and more to spare) are inside the
# band for the PID too.
INSIDE_DEG = 1.3


def holding_rows(path, leg):
    """Rows of the gait (after homing) with the leg within INSIDE_DEG of its target."""
    return [r for r in rows(path) if r["mode"] != "stop"
            and abs(float(r[f"{leg}_deg"]) - float(r[f"{leg}_target_deg"])) <= INSIDE_DEG]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("deadband")
    out = {}
    for name, sets in (("off", []), ("band", ["--set", f"pid.front.deadband_deg={BAND_DEG}",
                                               "--set", f"pid.rear.deadband_deg={BAND_DEG}"])):
        r = hil("run", "--physics", "--gait", SPEC, "--mode", "roll@0.1", "--duration", "4",
                "--csv", d / f"{name}.csv", *sets)
        assert r.returncode == 0, r.stderr
        out[name] = (d / f"{name}.csv", r)
    return out


@pytest.mark.parametrize("leg", ["front", "rear"])
def test_a_holding_leg_draws_no_duty_inside_the_band(runs, leg):
    band = holding_rows(runs["band"][0], leg)
    assert len(band) > 50, "the legs should hold inside the band for a good part of a roll"
    assert [r["t_s"] for r in band if float(r[f"{leg}_duty"]) != 0] == []
    # Without the band the same holding draws duty (the default spec, byte
    # for byte the figures documented before the band existed).
    off = holding_rows(runs["off"][0], leg)
    assert sum(float(r[f"{leg}_duty"]) != 0 for r in off) > len(off) // 2


def test_with_the_band_the_robot_still_rolls_without_a_fault(runs):
    last = rows(runs["band"][0])[-1]
    assert int(last["rolls"]) >= 2 and int(last["recoveries"]) == 0 and last["fault"] == "none"


def test_a_band_beyond_the_tolerance_is_refused_by_the_device(tmp_path):
    out = tmp_path / "x.csv"
    r = hil("run", "--imu", REC, "--gait", SPEC, "--csv", out, "--set", "pid.front.deadband_deg=2.5")
    assert r.returncode == 2
    assert r.stderr.strip() == ("w2r-hil: --set pid.front.deadband_deg=2.5: the device refused it as out of range; "
                                "it stays 0")
    assert not out.exists()


def test_codegen_reports_the_band_in_counts_as_the_device_converts_it(tmp_path, default_spec_text):
    text = default_spec_text.replace("integral_limit: 0.2, deadband_deg: 0}\n  rear",
                                     "integral_limit: 0.2, deadband_deg: 1.5}\n  rear", 1)
    assert text != default_spec_text
    spec = tmp_path / "gait.yaml"
    spec.write_text(text)
    r = codegen(spec, "-o", tmp_path / "gen")
    assert r.returncode == 0, r.stderr
    # floorf(1.5 x 13.636111 + 0.5) = 20 counts, as Pid::configure computes it
    assert "    pid.front.deadband_deg: 1.5 -> 20 counts (= 1.46669, -2.220 %)" in r.stdout.splitlines()
    assert "pid.rear.deadband_deg" not in r.stdout   # 0: exact, nothing to report
    tables = (tmp_path / "gen" / "w2r_tables.cpp").read_text()
    assert "0.2f, 1.5f },  // front: deadband 20 counts" in tables
    assert "0.2f, 0.0f },  // rear\n" in tables
