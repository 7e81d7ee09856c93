"""The host side of the physics twin: analyze on ground-truth columns (distance
from world_x_m, CoT from power_w, revolutions from world_pitch_deg), plot
--trajectory, the film strip, and the one leg evaluator they draw with.

The logs are synthetic, built here: a disc-like roll (x = -r theta, theta
decreasing at a set period) and an inchworm walk at a set speed, with the leg
tips placed by leg_points + body_to_world, so every expected number below
follows by hand from the construction."""
import functools
import json
import math
import struct

import numpy as np
import pytest

from test_host_helpers import ROOT, SPEC, run
from w2r.codegen import load_spec
from w2r.codegen.design.profile import body_corners, body_to_world, leg_points
from w2r.codegen.protocol import layout_dict
from w2r.hil.film import frame_rows, render_film, robot_outline
from w2r.host.errors import HostError
from w2r.host.logfile import GROUND_TRUTH
from w2r.host.rows import columns

MODEL = load_spec(SPEC)
GEOM = MODEL.geometry
ROBOT = MODEL.robot
LAYOUT = layout_dict(MODEL)
G = 9.81

DT = 0.02            # telemetry period, s
DURATION = 10.0      # 501 rows
WAIT = 1.0           # S1 start-up before the roll begins, s
PERIOD = 1.2         # s per revolution (60 rows: crossings fall on rows)
RADIUS = 0.048       # rolling radius of the disc-like motion, m
Z_BODY = 0.052       # body-centre height, m
DUTY = {"front": 0.5, "rear": 0.25}


def power(t):
    # linear in t, so the trapezoid rule is exact: E = 0.5 T + 0.1 T^2
    return 0.5 + 0.2 * t


def _tip(leg, opening, x, z, pitch):
    return body_to_world(leg_points(GEOM, leg, opening, 181)[-1], x, z, pitch)


def roll_rows():
    """The roll's rows, each a fresh dict the caller may change."""
    return [dict(r) for r in _roll_rows()]


@functools.cache
def _roll_rows():
    # placing the tips of 501 rows costs ~0.3 s: made once, handed out as copies
    rows = []
    for k in range(int(round(DURATION / DT)) + 1):
        t = k * DT
        theta = 0.0 if t < WAIT else -360.0 * (t - WAIT) / PERIOD     # unwrapped, deg
        wrapped = (theta + 180.0) % 360.0 - 180.0
        state = "S1" if wrapped > -30 else ("S2" if wrapped > -90 else "S3")
        front, rear = {"S1": (0, 0), "S2": (25, 0), "S3": (45, 45)}[state]
        x = -RADIUS * math.radians(theta)
        rows.append(_row(t, "roll", state, wrapped, theta, front, rear, x, Z_BODY))
    return tuple(rows)


def walk_rows(cycles=5, speed=0.038):
    """A 0.3 s, B 0.3 s, C 0.4 s per 1 s cycle, ending back in A; each row a
    fresh dict the caller may change."""
    return [dict(r) for r in _walk_rows(cycles, speed)]


@functools.cache
def _walk_rows(cycles, speed):
    rows = []
    for k in range(int(round(cycles / DT)) + 1):
        t = k * DT
        phase = t - math.floor(t + 1e-9)
        state = "A" if phase < 0.3 - 1e-9 else ("B" if phase < 0.6 - 1e-9 else "C")
        front, rear = {"A": (45, 45), "B": (45, 22), "C": (15, 22)}[state]
        rows.append(_row(t, "walk", state, 0.0, 0.0, front, rear, speed * t, 0.055))
    return tuple(rows)


def _row(t, mode, state, wrapped, theta, front, rear, x, z):
    fx, fz = _tip("front", front, x, z, theta)
    rx, rz = _tip("rear", rear, x, z, theta)
    return dict(t_s=f"{t:.3f}", mode=mode, req_mode=mode, fault="none", state=state,
                body_deg=f"{wrapped:.2f}", unwrapped_deg=f"{theta:.2f}",
                front_deg=f"{front:.2f}", rear_deg=f"{rear:.2f}",
                front_target_deg=f"{front:.2f}", rear_target_deg=f"{rear:.2f}",
                front_duty=f"{DUTY['front']:.4f}", rear_duty=f"{DUTY['rear']:.4f}",
                world_x_m=f"{x:.6f}", world_z_m=f"{z:.6f}", world_pitch_deg=f"{theta:.4f}",
                front_tip_x_m=f"{fx:.6f}", front_tip_z_m=f"{fz:.6f}",
                rear_tip_x_m=f"{rx:.6f}", rear_tip_z_m=f"{rz:.6f}", power_w=f"{power(t):.6f}")


def write_csv(path, rows, drop=()):
    cols = [c for c in columns(LAYOUT) + list(GROUND_TRUTH) if c not in drop]
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(cols) + "\n")
        for r in rows:
            fh.write(",".join(r.get(c, "0") for c in cols) + "\n")
    return path


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def roll_csv(tmp_path_factory):
    return write_csv(tmp_path_factory.mktemp("twin") / "roll.csv", roll_rows())


# ---------------------------------------------------------------- analyze

def test_analyze_takes_distance_speed_revolutions_and_power_cot_from_ground_truth(roll_csv):
    r = run("analyze", roll_csv, "--spec", SPEC, "--json")
    assert r.returncode == 0, r.stderr
    a = json.loads(r.stdout)
    m = float(ROBOT["mass_kg"])
    revs = (DURATION - WAIT) / PERIOD                            # 7.5
    d = RADIUS * 2 * math.pi * revs                              # 2.2619 m
    assert a["distance_source"] == "world_x_m"
    assert a["distance_m"] == pytest.approx(d, abs=2e-6)
    assert a["world_distance_m"] == pytest.approx(d, abs=2e-6)
    assert a["duration_s"] == pytest.approx(DURATION)
    assert a["speed_m_s"] == pytest.approx(d / DURATION, rel=1e-5)
    assert a["body_lengths_per_s"] == pytest.approx(d / DURATION / float(ROBOT["length_m"]), rel=1e-5)
    assert a["revolutions_source"] == "world_pitch_deg"
    assert a["revolutions"] == pytest.approx(revs, abs=1e-6)
    assert a["s_per_revolution"] == pytest.approx(PERIOD)
    # power 0.5 + 0.2 t over 10 s: 0.5 * 10 + 0.1 * 100 = 15 J
    assert a["energy_from_power_j"] == pytest.approx(15.0, rel=1e-9)
    assert a["average_power_from_power_w"] == pytest.approx(1.5, rel=1e-9)
    assert a["cost_of_transport_from_power"] == pytest.approx(15.0 / (m * G * d), rel=1e-5)
    # eq. (4): |duty| x V x i_stall x motors per leg x 10 s, both legs; eq. (5)
    e4 = (DUTY["front"] + DUTY["rear"]) * float(ROBOT["battery_v"]) * float(ROBOT["motor_stall_a"]) \
        * int(ROBOT["motors_per_leg"]) * DURATION
    assert a["energy_total_j"] == pytest.approx(e4)
    assert a["cost_of_transport"] == pytest.approx(e4 / (m * G * d), rel=1e-5)
    assert a["rolls_forward"] == 7


def test_analyze_text_names_the_distance_source_and_both_cots(roll_csv):
    r = run("analyze", roll_csv, "--spec", SPEC)
    assert r.returncode == 0, r.stderr
    assert "(from world_x_m, the twin's ground truth)" in r.stdout
    assert "CoT eq. (5)" in r.stdout and "CoT power" in r.stdout
    assert "7.50 net forward (from world_pitch_deg), 1.200 s per revolution" in r.stdout
    assert "body lengths/s" in r.stdout


def test_explicit_distance_wins_over_world_x(roll_csv):
    r = run("analyze", roll_csv, "--spec", SPEC, "--json", "--distance-m", 2.0)
    a = json.loads(r.stdout)
    assert a["distance_source"] == "--distance-m" and a["distance_m"] == 2.0
    assert a["speed_m_s"] == pytest.approx(0.2)
    assert a["cost_of_transport_from_power"] == pytest.approx(15.0 / (float(ROBOT["mass_kg"]) * G * 2.0))
    text = run("analyze", roll_csv, "--spec", SPEC, "--distance-m", 2.0).stdout
    assert "from --distance-m; world_x_m says 2.2619 m" in text


def test_walk_cycles_and_period_from_the_walk_states(tmp_path):
    log = write_csv(tmp_path / "walk.csv", walk_rows(cycles=5, speed=0.038))
    a = json.loads(run("analyze", log, "--spec", SPEC, "--json").stdout)
    assert a["walk_cycles"] == 5
    assert a["s_per_walk_cycle"] == pytest.approx(1.0)
    assert a["distance_m"] == pytest.approx(0.19, abs=2e-6)
    assert a["speed_m_s"] == pytest.approx(0.038, rel=1e-4)
    assert a["revolutions"] == 0


def test_a_backward_run_still_has_a_cost_of_transport(tmp_path):
    log = write_csv(tmp_path / "back.csv", walk_rows(cycles=2, speed=-0.02))
    a = json.loads(run("analyze", log, "--spec", SPEC, "--json").stdout)
    assert a["distance_m"] == pytest.approx(-0.04, abs=2e-6) and a["speed_m_s"] < 0
    assert a["cost_of_transport_from_power"] == pytest.approx(
        a["energy_from_power_j"] / (float(ROBOT["mass_kg"]) * G * 0.04), rel=1e-4)
    assert " backward" in run("analyze", log, "--spec", SPEC).stdout


def test_robot_log_without_ground_truth_is_analysed_as_before(tmp_path):
    log = write_csv(tmp_path / "robot.csv", roll_rows()[:80], drop=GROUND_TRUTH)
    a = json.loads(run("analyze", log, "--spec", SPEC, "--json").stdout)
    for key in ("distance_m", "world_distance_m", "energy_from_power_j", "cost_of_transport",
                "cost_of_transport_from_power"):
        assert key not in a
    assert a["revolutions_source"] != "world_pitch_deg"
    # 80 rows: 1 s wait, then 0.58 s of rolling at 300 deg/s = 145 deg
    assert a["revolutions"] == pytest.approx(0.58 / PERIOD, abs=1e-6)


# ---------------------------------------------------------------- plot --trajectory

@pytest.mark.slow
def test_plot_trajectory_writes_a_png(roll_csv, tmp_path):
    out = tmp_path / "traj.png"
    r = run("plot", "--trajectory", roll_csv, "-o", out)
    assert r.returncode == 0, r.stderr
    w, h = png_size(out)
    assert 1000 <= w <= 2000 and 300 <= h <= 800
    assert out.stat().st_size > 20000
    assert not list(tmp_path.glob("*.part*"))


@pytest.mark.parametrize("drop", [("front_tip_x_m", "rear_tip_z_m"), GROUND_TRUTH])
def test_plot_trajectory_refuses_a_log_without_the_columns(tmp_path, drop):
    log = write_csv(tmp_path / "robot.csv", roll_rows()[:20], drop=drop)
    out = tmp_path / "traj.png"
    r = run("plot", "--trajectory", log, "-o", out)
    assert r.returncode == 2 and r.stdout == ""
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and f"{log}:1: missing column(s)" in err and "front_tip_x_m" in err
    assert "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == [log]


def test_plot_trajectory_leaves_no_partial_file_when_the_write_fails(roll_csv, tmp_path):
    out = tmp_path / "taken.png"
    out.mkdir()       # the name is a directory: refused before drawing (the output-path rule)
    r = run("plot", "--trajectory", roll_csv, "-o", out)
    assert r.returncode == 2 and "it is a folder" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken.png"]
    for name in ("traj.xyz", "traj"):
        r = run("plot", "--trajectory", roll_csv, "-o", tmp_path / name)
        assert r.returncode == 2 and "format comes from the extension" in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken.png"]


# ---------------------------------------------------------------- leg evaluator and film

def test_leg_points_conventions():
    # Closed, the robot stands on two feet at y = +-5.9 mm, z = -51.7 mm and
    # the tips (phi_max) meet on the centreline (design.md, physics facts).
    for leg, sign in (("front", 1), ("rear", -1)):
        p = leg_points(GEOM, leg, 0.0)
        low = p[p[:, 1].argmin()]
        assert low == pytest.approx([sign * 5.9, -51.7], abs=0.05)
        assert p[-1][0] == pytest.approx(0.0, abs=0.01)
        # Open +45 deg: the upper part (phi >= 68.5) is the paper's 70 mm
        # circle about (0, 18), so the front leg opens counter-clockwise and
        # the rear one, its mirror image, clockwise.
        q = leg_points(GEOM, leg, 45.0)
        phi = np.linspace(GEOM.phi_min, GEOM.phi_max, len(q))
        dist = np.hypot(q[phi >= 68.5, 0], q[phi >= 68.5, 1] - 18.0)
        assert dist.min() > 34.5 and dist.max() < 35.5
    assert leg_points(GEOM, "rear", 20.0) == pytest.approx(leg_points(GEOM, "front", 20.0) * [-1, 1])


def test_body_to_world_follows_the_paper_sign():
    # theta_G = -90: rolled a quarter turn forward, the body's top faces forward
    top = body_to_world([[0.0, 30.0]], 1.0, 0.05, -90.0)[0]
    assert top == pytest.approx([1.03, 0.05])
    assert body_to_world(body_corners(GEOM), 0.0, 0.0, 0.0) == pytest.approx(
        np.array([[0.03, 0.03], [-0.03, 0.03], [-0.03, -0.03], [0.03, -0.03]]))


def test_robot_outline_puts_the_logged_tips_where_the_twin_says():
    row = roll_rows()[137]        # mid-roll, in S3 with both legs open
    o = robot_outline(GEOM, float(row["world_x_m"]), float(row["world_z_m"]), float(row["world_pitch_deg"]),
                      float(row["front_deg"]), float(row["rear_deg"]))
    assert o["front"][-1] == pytest.approx([float(row["front_tip_x_m"]), float(row["front_tip_z_m"])], abs=2e-6)
    assert o["rear"][-1] == pytest.approx([float(row["rear_tip_x_m"]), float(row["rear_tip_z_m"])], abs=2e-6)
    assert np.mean(o["body"][:4], axis=0) == pytest.approx([float(row["world_x_m"]), float(row["world_z_m"])])


def test_frames_are_at_regular_instants():
    t = [round(k * DT, 3) for k in range(501)]
    idx = frame_rows(t, 5)
    assert [t[k] for k in idx] == pytest.approx([0.0, 2.5, 5.0, 7.5, 10.0])
    assert frame_rows(t, 1) == [0]


@pytest.mark.slow
def test_film_from_a_csv_and_from_rows(roll_csv, tmp_path):
    out = tmp_path / "film.png"
    times = render_film(str(roll_csv), MODEL, out, n=6)
    assert times == pytest.approx([0.0, 2.0, 4.0, 6.0, 8.0, 10.0])
    w, h = png_size(out)
    assert 6 * 150 <= w <= 6 * 250 and 150 <= h <= 500
    out2 = tmp_path / "film_rows.png"
    render_film(roll_rows(), GEOM, out2, n=3)        # rows in memory, as the twin has them
    w2, _ = png_size(out2)
    assert w2 < w
    again = tmp_path / "again.png"
    render_film(str(roll_csv), MODEL, again, n=6)
    assert again.read_bytes() == out.read_bytes()      # same log, same film
    again.unlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["film.png", "film_rows.png"]


@pytest.mark.slow
def test_film_errors_are_one_sentence_and_leave_nothing(tmp_path):
    log = write_csv(tmp_path / "robot.csv", roll_rows()[:20], drop=GROUND_TRUTH)
    out = tmp_path / "film.png"
    with pytest.raises(HostError, match=r"robot\.csv:1: missing column\(s\) world_x_m, world_z_m, world_pitch_deg"):
        render_film(log, MODEL, out)
    for bad in (0, 61, 2.5, True):
        with pytest.raises(HostError, match="frames"):
            render_film(roll_rows(), MODEL, out, n=bad)
    with pytest.raises(HostError, match=r"^--film .*nowhere/film.png: the folder .* does not exist$"):
        render_film(roll_rows(), MODEL, tmp_path / "nowhere" / "film.png")
    assert list(tmp_path.iterdir()) == [log]


@pytest.mark.slow
def test_film_standalone_command(roll_csv, tmp_path):
    import subprocess
    import sys
    out = tmp_path / "film.png"
    cmd = [sys.executable, "-m", "w2r.hil.film", str(roll_csv), "-o", str(out), "-n", "4", "--spec", SPEC]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "4 frames (0.00 .. 10.00 s)" in r.stdout and png_size(out)[0] > 400
    bad = write_csv(tmp_path / "robot.csv", roll_rows()[:20], drop=GROUND_TRUTH)
    r = subprocess.run(cmd[:3] + [str(bad)] + cmd[4:], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "missing column(s)" in r.stderr


def test_leg_points_and_body_to_world_agree_with_the_design_analysis_r_gp():
    # The twin and the film place legs with leg_points + body_to_world; the
    # design analysis (moment.r_gp) has its own batched support-table path.
    # Brute force over the drawn outline must give the same moment arm.
    from w2r.codegen.design.moment import Grid, Robot, r_gp

    grid = Grid.make(45, (-10, 45), (-10, 45), 15)
    R = r_gp(Robot.single(GEOM), grid)[0]
    checked = 0
    # each leg's outline at each opening, in the body frame, drawn once for every theta_G
    fronts = [leg_points(GEOM, "front", fa, 1441) for fa in np.degrees(grid.front)]
    rears = [leg_points(GEOM, "rear", ra, 1441) for ra in np.degrees(grid.rear)]
    corners = body_corners(GEOM)
    for i, th in enumerate(np.degrees(grid.theta)):
        for a, front in enumerate(fronts):
            for b, rear in enumerate(rears):
                parts = [body_to_world(front, 0, 0, th),
                         body_to_world(rear, 0, 0, th),
                         body_to_world(corners, 0, 0, th)]
                lows = sorted(p[:, 1].min() for p in parts)
                if lows[1] - lows[0] < 1e-4:
                    continue      # two parts on the ground: r_gp resolves the tie by the CoM side
                pts = np.vstack(parts)
                contact_x = pts[pts[:, 1].argmin(), 0]
                com_x = body_to_world([[GEOM.y_G, GEOM.z_G]], 0, 0, th)[0, 0]
                assert (contact_x - com_x) * 1000 == pytest.approx(R[i, a, b], abs=0.15)
                checked += 1
    assert checked > 150


def test_analyze_run_on_rows_in_memory_equals_the_cli(roll_csv):
    # the twin's run summary path: rows it holds, no CSV round trip
    from w2r.host.analyze import analyze_run, text
    from w2r.host.trajectory import as_log

    mem = analyze_run(as_log(roll_rows(), name=str(roll_csv)), MODEL)
    cli = json.loads(run("analyze", roll_csv, "--spec", SPEC, "--json").stdout)
    assert json.loads(json.dumps(mem)) == cli
    assert "CoT power" in text(mem)
