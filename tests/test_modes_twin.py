"""The mode program on the firmware, through the real `w2r-hil run`: the
untethered example walks three cycles then rolls with no host request (the
paper's combined sketch), and a host request ends the program."""
import os

import pytest

from cli_runs import hil_run, rows

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "untethered.yaml")
ROLL_STATES = ("S1", "S2", "S3", "R1", "R2")


def changes(data, *cols):
    """(t_s, values) each time the tuple of columns changes."""
    out, prev = [], None
    for r in data:
        v = tuple(r[c] for c in cols)
        if v != prev:
            out.append((float(r["t_s"]), v))
            prev = v
    return out


@pytest.fixture(scope="module")
def untethered(tmp_path_factory):
    out = tmp_path_factory.mktemp("untethered") / "run.csv"
    r = hil_run("--physics", "--gait", EXAMPLE, "--duration", "12", "--csv", out)
    assert r.returncode == 0, r.stderr
    return rows(out), r.stdout


@pytest.mark.slow
def test_untethered_example_walks_three_cycles_then_rolls(untethered):
    data, stdout = untethered
    # No --mode: every request came from the firmware's own program.
    assert data[0]["req_mode"] == "stop" and data[0]["state"] == "STOP"
    states = [v[0] for _, v in changes(data, "state")]
    first_roll = next(i for i, s in enumerate(states) if s in ROLL_STATES)
    walked = states[1:first_roll]
    assert walked == ["A", "B", "C"] * 3 + ["A"], states[:first_roll + 1]
    # The request to roll came when A was entered the fourth time (steps 4).
    req = changes(data, "req_mode", "steps")
    to_roll = next(v for _, v in req if v[0] == "roll")
    assert to_roll == ("roll", "4")
    assert [v[0] for _, v in changes(data, "req_mode")] == ["stop", "walk", "roll"]
    # ... and it rolled, forward, for the rest of the run: whole revolutions.
    after = data[[float(r["t_s"]) for r in data].index(next(t for t, v in changes(data, "state")
                                                            if v[0] in ROLL_STATES)):]
    assert int(data[-1]["rolls"]) >= 3
    assert min(float(r["world_pitch_deg"]) for r in after) < -2 * 360
    assert all(r["fault"] == "none" for r in data)
    assert "3 walk cycles" in stdout


@pytest.mark.slow
def test_host_request_ends_the_program(tmp_path):
    # The host asks for walk (the mode the program is in): from then on the
    # host decides, so the robot walks past the fourth step and never rolls.
    out = tmp_path / "host.csv"
    r = hil_run("--physics", "--gait", EXAMPLE, "--mode", "walk@1.0", "--duration", "7", "--csv", out)
    assert r.returncode == 0, r.stderr
    data = rows(out)
    assert int(data[-1]["steps"]) >= 6
    assert {r["state"] for r in data}.isdisjoint(ROLL_STATES)
    assert {r["req_mode"] for r in data} == {"stop", "walk"}
