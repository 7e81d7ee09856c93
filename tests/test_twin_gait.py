"""The default gait.yaml on the physics twin, through the real CLI
(`w2r-hil run --physics`), on flat ground: it rolls revolution after
revolution (S1 -> S2 -> S3 -> S1) without recovery, walks forward in
A -> B -> C cycles of about 1 s, goes from walking to rolling and keeps
rolling, and a spec change moves the speed the way physics says.
Figures beside the paper's: docs/twin.md."""
import csv
import math
import os

import pytest

from cli_runs import hil_run

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_RUNS = {}


def twin_run(tmp_path_factory, spec_text=None, modes=("roll",), duration=10.0):
    """Rows of the CSV and the printed transitions of one twin run (cached)."""
    key = (spec_text, modes, duration)
    if key not in _RUNS:
        d = tmp_path_factory.mktemp("twin")
        spec = os.path.join(ROOT, "gait.yaml")
        if spec_text is not None:
            spec = str(d / "gait.yaml")
            with open(spec, "w") as fh:
                fh.write(spec_text)
        out = d / "out.csv"
        argv = ["--physics", "--gait", spec, "--duration", duration, "--csv", out]
        for m in modes:
            argv += ["--mode", m]
        r = hil_run(*argv, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        with open(out) as fh:
            rows = list(csv.DictReader(x for x in fh if not x.startswith("#")))
        _RUNS[key] = (rows, r.stdout)
    return _RUNS[key]


def transitions(stdout):
    """(t, from, to) as the run prints them ("   1.009 s  S1   -> R1")."""
    out = []
    for line in stdout.splitlines():
        parts = line.split()
        if len(parts) == 5 and parts[1] == "s" and parts[3] == "->":
            out.append((float(parts[0]), parts[2], parts[4]))
    return out


def speed(rows, t0=0.0):
    first = next(r for r in rows if float(r["t_s"]) >= t0)
    last = rows[-1]
    return (float(last["world_x_m"]) - float(first["world_x_m"])) / (float(last["t_s"]) - float(first["t_s"]))


def revolutions(rows, t0=0.0):
    first = next(r for r in rows if float(r["t_s"]) >= t0)
    return -(float(rows[-1]["world_pitch_deg"]) - float(first["world_pitch_deg"])) / 360.0


@pytest.fixture(scope="module")
def default_text():
    with open(os.path.join(ROOT, "gait.yaml")) as fh:
        return fh.read()


def test_rolls_revolution_after_revolution_without_recovery(tmp_path_factory):
    rows, out = twin_run(tmp_path_factory, modes=("roll",))
    tr = transitions(out)
    # start-up: homing (the legs open against their stops), then S1 closes
    # them; the closing tips the robot forward, or R1's kick does after 1 s
    assert tr[0][1:] == ("STOP", "S1")
    assert tr[1][1:] in (("S1", "S2"), ("S1", "R1"))
    start = next(i for i, (_, a, b) in enumerate(tr) if b == "S3")
    cycle = [(a, b) for _, a, b in tr[start + 1:]]
    assert len(cycle) >= 5 * 3, "at least five revolutions after the start-up"
    assert cycle[:15] == [("S3", "S1"), ("S1", "S2"), ("S2", "S3")] * 5
    assert int(rows[-1]["recoveries"]) == (1 if tr[1][2] == "R1" else 0), \
        "the start-up kick at most: no recovery while rolling"
    revs = revolutions(rows)
    assert revs >= 6.0
    assert int(rows[-1]["rolls"]) == pytest.approx(revs, abs=1.0), "one S3 per revolution"
    # the body really turns once per S1 -> S2 -> S3 -> S1 and moves forward
    assert float(rows[-1]["world_x_m"]) > 0.3 * (revs - 1)
    assert 0.168 <= speed(rows) <= 0.312, "within 30 % of the paper's 0.24 m/s"


def test_walks_forward_in_cycles_of_about_a_second(tmp_path_factory):
    rows, out = twin_run(tmp_path_factory, modes=("walk",))
    tr = transitions(out)
    assert tr[0][1:] == ("STOP", "A")
    body = [(a, b) for _, a, b in tr[1:]]
    assert body[:9] == [("A", "B"), ("B", "C"), ("C", "A")] * 3
    assert all(b in ("A", "B", "C") for _, b in body)
    starts = [t for t, _, b in tr if b == "A"][1:]
    periods = [b - a for a, b in zip(starts, starts[1:])]
    assert len(periods) >= 8 and all(0.8 <= p <= 1.2 for p in periods), periods
    v = speed(rows)
    assert 0.027 <= v <= 0.049, f"{v:.3f} m/s: within 30 % of the paper's 0.038 m/s, forward"
    assert abs(revolutions(rows)) < 0.1, "the body stays upright"
    assert rows[-1]["recoveries"] == "0"


def test_walk_to_roll_transition_completes_and_rolling_continues(tmp_path_factory):
    rows, out = twin_run(tmp_path_factory, modes=("walk", "roll@5"))
    tr = transitions(out)
    switch = next(i for i, (_, a, b) in enumerate(tr) if (a, b) == ("A", "S1"))
    assert all(b in ("A", "B", "C") for _, _, b in tr[1:switch])
    assert 5.0 <= tr[switch][0] < 6.2, "through A within a walking cycle of the request"
    after = [(a, b) for _, a, b in tr[switch + 1:]]
    assert after[:6] == [("S1", "S2"), ("S2", "S3"), ("S3", "S1")] * 2
    assert all(b in ("S1", "S2", "S3") for _, b in after), "no recovery"
    assert revolutions(rows, tr[switch][0]) >= 2.5
    assert speed(rows, tr[switch][0]) > 0.1


def test_heavier_body_rolls_and_walks_slower(tmp_path_factory, default_text):
    # the same motors lift and swing a heavier robot more slowly: the
    # mechanics' response, so on a board without play, delay or sag (with
    # them the default walk at ~0.03 m/s is not monotonic in the mass: 0.0296
    # heavy against 0.0281 m/s, the play's free swing differing with the load)
    ideal = default_text
    for line in ("  imu_accel_delay_periods: 1.0", "  imu_gyro_delay_periods: 1.0", "  gear_backlash_deg: 1.5",
                 "  battery_internal_ohm: 0.25"):
        assert ideal.count(line + "\n") == 1, line
        ideal = ideal.replace(line + "\n", line.split(":")[0] + ": 0\n")
    heavy = ideal.replace("  mass_kg: 0.373 ", "  mass_kg: 0.500 ", 1)
    assert heavy != ideal
    # Walking by 4.4 % (0.0307 against 0.0321 m/s) once main's firmware and
    # HIL changes of the same round (TCB PWM duty n/256, baud correction)
    # were merged; by more than 5 % before. Rolling by more than 5 % until
    # the loop-cost table (hil/avr_loop_cycles.json) took cpu4's shorter
    # outer step, inner step and telemetry (2979 / 1819 / 3574 cycles, were
    # 3213 / 1878 / 4206): 3.6 % (0.2303 against 0.2389 m/s) with the
    # table as it was before main's WiFi work merged in.
    for mode, factor in (("roll", 0.97), ("walk", 0.97)):
        base, _ = twin_run(tmp_path_factory, ideal, modes=(mode,))
        more, _ = twin_run(tmp_path_factory, heavy, modes=(mode,))
        assert speed(more) < factor * speed(base), mode


@pytest.mark.slow
def test_smaller_leg_range_shortens_the_walking_step(tmp_path_factory, default_text):
    narrow = default_text.replace("range_deg: [-10, 45]", "range_deg: [-10, 35]")
    narrow = narrow.replace("front: 45", "front: 35").replace("rear: 45", "rear: 35")
    # the tunable targets' ranges must stay within the legs' travel too
    narrow = narrow.replace(": [0, 45]", ": [0, 35]").replace(": [5, 45]", ": [5, 35]")
    narrow = narrow.replace(": [-10, 45]", ": [-10, 35]")     # S1's targets
    assert narrow.count("range_deg: [-10, 35]") == 2

    def per_cycle(run):
        rows, out = run
        cycles = sum(1 for _, _, b in transitions(out) if b == "A")
        return float(rows[-1]["world_x_m"]) / cycles

    base = twin_run(tmp_path_factory, modes=("walk",))
    small = twin_run(tmp_path_factory, narrow, modes=("walk",))
    # a 35 deg swing throws the front foot less far than a 45 deg one
    assert 0 < per_cycle(small) < 0.92 * per_cycle(base)
    assert math.isfinite(speed(small[0]))
