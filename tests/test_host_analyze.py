"""analyze (eq. 4 energy, eq. 5 CoT, rolls, walk cycles), plot, bad logs."""
import json

import pytest

from test_host_helpers import SPEC, run
from w2r.codegen import load_spec
from w2r.codegen.protocol import layout_dict
from w2r.host.rows import columns

LAYOUT = layout_dict(load_spec(SPEC))


def write_log(path, rows):
    """rows: dicts of the columns that matter; the rest are zeros."""
    cols = columns(LAYOUT)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(cols) + "\n")
        for r in rows:
            full = {c: "0" for c in cols}
            full.update(mode="roll", req_mode="roll", fault="none")
            full.update({k: str(v) for k, v in r.items()})
            fh.write(",".join(full[c] for c in cols) + "\n")


ROLL_ROWS = [
    # t_s irregular on purpose: T is the real period from the log
    dict(t_s=0.00, state="S1", front_duty=0.5, rear_duty=0.2, unwrapped_deg=0, body_deg=0),
    dict(t_s=0.01, state="S1", front_duty=-0.25, rear_duty=0.2, unwrapped_deg=-100, body_deg=-100),
    dict(t_s=0.02, state="S2", front_duty=0.0, rear_duty=0.2, unwrapped_deg=-200, body_deg=160),
    dict(t_s=0.04, state="S3", front_duty=0.1, rear_duty=-0.2, unwrapped_deg=-355, body_deg=5),
    dict(t_s=0.05, state="S1", front_duty=0.3, rear_duty=0.9, unwrapped_deg=-365, body_deg=-5),
]


def test_standing_and_homing_before_the_first_request_are_not_measured(tmp_path):
    # The same roll preceded by 0.3 s in stop with the legs driven (homing
    # against the stops): the experiment is measured from the first roll
    # row, so every figure is the bare roll's, and the report says so.
    before = [dict(t_s=-0.3 + 0.1 * k, mode="stop", req_mode="roll", state="STOP", front_duty=-0.35,
                   rear_duty=0.35, unwrapped_deg=0, body_deg=0) for k in range(3)]
    log = tmp_path / "homed.csv"
    write_log(log, [dict(r, t_s=round(r["t_s"] + 0.3, 2)) for r in before + ROLL_ROWS])
    bare = tmp_path / "roll.csv"
    write_log(bare, ROLL_ROWS)
    a = json.loads(run("analyze", log, "--spec", SPEC, "--json", "--distance-m", 0.02).stdout)
    b = json.loads(run("analyze", bare, "--spec", SPEC, "--json", "--distance-m", 0.02).stdout)
    assert a["rows"] == 8 and a["rows_before_start"] == 3 and a["measured_from_s"] == pytest.approx(0.3)
    for key in ("energy_total_j", "duration_s", "cost_of_transport", "speed_m_s", "transitions"):
        assert a[key] == pytest.approx(b[key]), key
    assert "stop" not in a["time_per_mode_s"]
    text = run("analyze", log, "--spec", SPEC, "--distance-m", 0.02).stdout
    assert "measured from 0.300 s, the first row in walk or roll mode (3 rows before it" in text


def test_energy_and_cot_equal_hand_computation(tmp_path):
    log = tmp_path / "roll.csv"
    write_log(log, ROLL_ROWS)
    r = run("analyze", log, "--spec", SPEC, "--json", "--distance-m", 0.02)
    assert r.returncode == 0, r.stderr
    a = json.loads(r.stdout)
    # By hand (gait.yaml: 7.4 V, 0.55 A stall, 2 motors per leg, 0.373 kg,
    # 0.11 m), duty of row k held for T_k = t_{k+1} - t_k = .01 .01 .02 .01:
    #   front sum |d| T = .5*.01 + .25*.01 + 0*.02 + .1*.01 = .0085
    #   rear  sum |d| T = .2*.01 + .2*.01 + .2*.02 + .2*.01  = .0100
    #   E per motor = 7.4 * .55 * sum = .034595 / .0407; per leg x2
    assert a["energy_per_motor_j"]["front"] == pytest.approx(0.034595)
    assert a["energy_per_motor_j"]["rear"] == pytest.approx(0.0407)
    assert a["energy_per_leg_j"]["front"] == pytest.approx(0.06919)
    assert a["energy_per_leg_j"]["rear"] == pytest.approx(0.0814)
    assert a["energy_total_j"] == pytest.approx(0.15059)
    assert a["duration_s"] == pytest.approx(0.05)
    assert a["average_power_w"] == pytest.approx(3.0118)
    # eq. (5): 0.15059 / (0.373 * 9.81 * 0.02) = 2.05786...
    assert a["cost_of_transport"] == pytest.approx(0.15059 / 0.0731826)
    assert a["speed_m_s"] == pytest.approx(0.4)
    assert a["body_lengths_per_s"] == pytest.approx(0.4 / 0.11)
    assert a["time_per_state_s"] == pytest.approx({"S1": 0.02, "S2": 0.02, "S3": 0.01})
    assert a["transitions"] == 3
    assert a["rolls_forward"] == 1 and a["rolls_backward"] == 0


def test_walk_cycles_and_text_output(tmp_path):
    states = ["A", "A", "B", "C", "A", "B", "B", "C", "A", "STOP"]
    rows = [dict(t_s=0.1 * i, state=s, mode="walk" if s != "STOP" else "stop") for i, s in enumerate(states)]
    log = tmp_path / "walk.csv"
    write_log(log, rows)
    a = json.loads(run("analyze", log, "--spec", SPEC, "--json").stdout)
    assert a["walk_cycles"] == 2
    assert a["rolls_forward"] == 0 and a["energy_total_j"] == 0
    assert "cost_of_transport" not in a
    r = run("analyze", log, "--spec", SPEC)
    assert r.returncode == 0 and "walk cycles   2" in r.stdout


def test_device_restart_splits_segments(tmp_path):
    rows = [dict(t_s=t, state="S1", front_duty=0.5) for t in (0.0, 0.01, 0.02, 0.0, 0.01)]
    log = tmp_path / "seg.csv"
    write_log(log, rows)
    a = json.loads(run("analyze", log, "--spec", SPEC, "--json").stdout)
    assert a["segments"] == 2 and a["duration_s"] == pytest.approx(0.03)


def test_plot_writes_png(tmp_path):
    log = tmp_path / "roll.csv"
    write_log(log, ROLL_ROWS)
    out = tmp_path / "out.png"
    r = run("plot", log, "-o", out)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 10000


@pytest.mark.parametrize("body, needle", [
    ("", "the log is empty"),
    ("t_s,x\n1,2\n", ":1: missing column(s) mode, state"),
    (None, ":3: column t_s: 'abc' is not a number"),
    (None, ":4: expected"),
    (None, "header but no telemetry rows"),
])
def test_bad_csv_is_one_sentence_with_line(tmp_path, body, needle):
    log = tmp_path / "bad.csv"
    if body is None:
        write_log(log, ROLL_ROWS[:3])
        lines = log.read_text().splitlines()
        if "abc" in needle:
            lines[2] = "abc" + lines[2][lines[2].index(","):]
        elif "expected" in needle:
            lines[3] = lines[3] + ",extra"
        else:
            lines = lines[:1]
        log.write_text("\n".join(lines) + "\n")
    else:
        log.write_text(body)
    out = tmp_path / "o.png"
    for verb in (("analyze", log, "--spec", SPEC), ("plot", log, "-o", out)):
        r = run(*verb)
        assert r.returncode == 2
        assert needle in r.stderr and str(log) in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and r.stdout == ""
    assert not out.exists()


def test_missing_log_and_bad_distance(tmp_path):
    r = run("analyze", tmp_path / "nope.csv", "--spec", SPEC)
    assert r.returncode == 2 and "nope.csv not found" in r.stderr
    log = tmp_path / "roll.csv"
    write_log(log, ROLL_ROWS)
    r = run("analyze", log, "--spec", SPEC, "--distance-m", "-1")
    assert r.returncode == 2 and "--distance-m" in r.stderr


def _hil_run(tmp_path, name, rec, *extra):
    import os
    import subprocess
    import sys

    from test_host_helpers import ROOT
    out = tmp_path / f"{name}.csv"
    r = subprocess.run([sys.executable, "-m", "w2r.hil.cli", "run", "--imu",
                        os.path.join(ROOT, "hil", "recordings", rec), "--csv", str(out), "--quiet", *extra],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def restarted_log(tmp_path_factory):
    """A real log spanning a device restart: a rolling run that faults
    (IMU frozen at 2 s), then the device starts again and walks."""
    tmp = tmp_path_factory.mktemp("restart")
    roll = _hil_run(tmp, "roll", "roll.csv", "--mode", "roll", "--fault", "imu-freeze@2")
    walk = _hil_run(tmp, "walk", "walk.csv", "--mode", "walk")
    log = tmp / "both.csv"
    log.write_text(roll.read_text() + "".join([x for x in walk.read_text().splitlines(keepends=True) if not x.startswith("#")][1:]))
    return log


@pytest.mark.slow
def test_plot_places_segments_end_to_end_with_spec_colours(restarted_log, tmp_path):
    from w2r.host import logfile, plot
    log = logfile.load(str(restarted_log))
    drawn = plot.plot(log, str(tmp_path / "p.png"), load_spec(SPEC).state_names)
    x = drawn["x"]
    assert all(b > a for a, b in zip(x, x[1:])), "the time axis never runs back"
    assert len(drawn["restarts"]) == 1
    # the fault is marked where the log's fault column turns from none
    assert [name for _, name in drawn["faults"]] == ["imu_timeout"]
    # a state's colour comes from the spec's order, not the run's
    from w2r.host.states import state_colors
    spec_colors = state_colors(load_spec(SPEC).state_names)
    assert all(spec_colors[s] == c for s, c in drawn["state_colors"].items())
    walk_only = logfile.load(str(restarted_log.parent / "walk.csv"))
    again = plot.plot(walk_only, str(tmp_path / "w.png"), load_spec(SPEC).state_names)
    assert again["state_colors"]["A"] == drawn["state_colors"]["A"]


@pytest.mark.slow
def test_plot_and_analyze_cli_on_a_restarted_log(restarted_log, tmp_path):
    out = tmp_path / "p.png"
    r = run("plot", restarted_log, "-o", out, "--spec", SPEC)
    assert r.returncode == 0, r.stderr
    assert "2 segments end to end" in r.stdout and out.read_bytes()[:4] == b"\x89PNG"
    r = run("analyze", restarted_log, "--spec", SPEC)
    assert r.returncode == 0, r.stderr
    faults = [ln for ln in r.stdout.splitlines() if ln.startswith("faults")]
    assert len(faults) == 1 and "imu_timeout at 2.0" in faults[0] and "segment 1" in faults[0]
    a = json.loads(run("analyze", restarted_log, "--spec", SPEC, "--json").stdout)
    assert a["segments"] == 2 and [f["fault"] for f in a["faults"]] == ["imu_timeout"]
    assert a["faults"][0]["state"] in {"S1", "S2", "S3", "R1", "R2"}


@pytest.mark.slow
def test_cut_off_last_line_uses_every_complete_row(restarted_log, tmp_path):
    text = restarted_log.read_text()
    rows = sum(1 for x in text.splitlines() if not x.startswith("#")) - 1   # less the record and the header
    for cut in (7, 60):     # mid-field and mid-row: fewer fields, or a field cut short
        log = tmp_path / f"cut{cut}.csv"
        log.write_text(text[:-cut])
        a = run("analyze", log, "--spec", SPEC, "--json")
        assert a.returncode == 0, a.stderr
        a = json.loads(a.stdout)
        assert a["rows"] == rows - 1 and a["dropped_rows"] == 1
        r = run("analyze", log, "--spec", SPEC)
        assert "1 incomplete last row left out" in r.stdout
        p = run("plot", log, "-o", tmp_path / f"cut{cut}.png")
        assert p.returncode == 0, p.stderr
        assert f"plot: {rows - 1} rows" in p.stdout and "incomplete" in p.stdout
