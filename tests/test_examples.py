"""examples/ (issue 24): every spec there generates and runs in the physics
twin, doing what its README line says."""
import os
import re

import pytest

from cli_runs import hil_run, rows
from codegen_runs import codegen
from test_host_helpers import ROOT

EX = os.path.join(ROOT, "examples")
SPECS = sorted(f for f in os.listdir(EX) if f.endswith(".yaml"))


def test_the_readme_lists_every_example():
    readme = open(os.path.join(EX, "README.md"), encoding="utf-8").read()
    assert SPECS == ["heavy.yaml", "robust-roll-back-tuned.yaml", "robust-roll-back.yaml", "robust-roll-tuned.yaml",
                     "robust-roll.yaml", "untethered.yaml", "walking.yaml"]
    for name in SPECS + ["../gait.yaml"]:
        assert f"[`{name}`]({name})" in readme, name
    for name in SPECS:
        head = open(os.path.join(EX, name), encoding="utf-8").read().split("\n\n")[0]
        assert head.startswith("# ") and len(head.splitlines()) >= 3, name    # each says what it is for


@pytest.mark.parametrize("name", SPECS)
def test_each_example_generates(name, tmp_path):
    r = codegen(os.path.join(EX, name), "-o", tmp_path, "--quiet", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["w2r_config.h", "w2r_gait.h", "w2r_protocol.h", "w2r_protocol.py",
                                          "w2r_tables.cpp"]


@pytest.mark.slow
def test_walking_robot_walks_and_holds_on_a_roll_request(tmp_path):
    out = tmp_path / "walk.csv"
    r = hil_run("--physics", "--gait", os.path.join(EX, "walking.yaml"), "--mode", "walk", "--mode", "roll@5",
                "--duration", "6", "--csv", out, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    data = rows(out)
    assert {x["state"] for x in data} <= {"STOP", "A", "B", "C", "HOLD"}
    cycles = int(re.search(r"(\d+) walk cycles", r.stdout).group(1))
    assert cycles >= 3, r.stdout
    assert data[-1]["state"] == "HOLD" and "no recoveries counter" in r.stdout


@pytest.mark.slow
def test_heavy_robot_rolls_with_its_own_gait(tmp_path):
    out = tmp_path / "heavy.csv"
    r = hil_run("--physics", "--gait", os.path.join(EX, "heavy.yaml"), "--mode", "roll", "--duration", "6",
                "--csv", out, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    revs = float(re.search(r"(\d+\.\d+) revolutions", r.stdout).group(1))
    assert revs >= 3, r.stdout
    assert "# robot: walk2roll-heavy\n" in out.read_text()       # the log says which robot


@pytest.mark.slow
def test_the_state_over_the_back_rolls_on_a_member_robust_roll_loses(tmp_path):
    """robust-roll-back.yaml's S4 (the rear leg past nominal over the back):
    seed 1's member 9 stops on its back with robust-roll.yaml's S1 and needs
    a recovery; with S4 it rolls on. Of the first 10 members S4 loses none
    that robust-roll.yaml rolls on (both lose 6 and 7: the CoM 7.2-7.6 mm
    forward and 9.3-9.6 mm up, 0.21-0.22 N m of stall torque)."""
    import csv
    ok = {}
    for name in ("robust-roll.yaml", "robust-roll-back.yaml"):
        out = tmp_path / f"{name}.csv"
        r = hil_run("--physics", "--gait", os.path.join(EX, name), "--mode", "roll@0.1", "--ensemble", "10",
                    "--seed", "1", "--duration", "10", "--workers", "1", "--csv", out, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        ok[name] = {int(row["member"]) for row in csv.DictReader(open(out)) if row["ok"] == "1"}
    assert 9 not in ok["robust-roll.yaml"] and 9 in ok["robust-roll-back.yaml"], ok
    assert ok["robust-roll.yaml"] <= ok["robust-roll-back.yaml"], ok
