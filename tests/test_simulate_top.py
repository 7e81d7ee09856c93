"""`w2r-design search ... --simulate-top K` through the real CLI: the best
design of a small search is written into the spec (its geometry, the states
`w2r-design suggest` proposes for it), rolled in the twin, and the table's
figures are what `w2r-hil run --physics` gives for the written spec."""
import csv
import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from cli_runs import analyze_from, design_run

from w2r.codegen import load_spec

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "gait.yaml")
SMALL = ["-n", "40", "--seed", "2", "--simulate-top", "1", "--duration", "3", "--spec", SPEC]


def design(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "w2r.codegen.design.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    r = design("search", *SMALL, "--workers", "1", "-o", d / "designs.csv")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(d / "designs-sim.csv", encoding="utf-8")))
    designs = list(csv.DictReader(open(d / "designs.csv", encoding="utf-8")))
    return r, d, rows, designs


@pytest.mark.slow
def test_the_best_design_and_the_references_are_simulated(sim):
    r, d, rows, designs = sim
    # K = 1: the lower-bound front's first design, the one of least J2
    j2 = np.array([float(x["J2_rad"]) for x in designs])
    j1 = np.array([float(x["J1_mm_rad"]) for x in designs])
    best = int(designs[int(np.lexsort((j1, np.round(j2, 4)))[0])]["id"])
    assert [x["row"] for x in rows] == ["spec", "spec+suggest", f"#{best} suggest", f"#{best} spec"]
    assert all(x["status"].startswith(("rolls", "fails: ")) for x in rows), rows
    for x in rows:      # every row ran: the flat scenario's figures are there
        assert x["flat_speed_m_s"] != "-" and x["revolutions"] != "-"
    assert {p.name for p in d.iterdir()} == {"designs.csv", "designs-sim.csv", "designs-sim.png",
                                             "designs-sim-spec-suggest.yaml", f"designs-sim-design-{best}-suggest.yaml",
                                             f"designs-sim-design-{best}-spec.yaml"}
    assert (d / "designs-sim.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert re.search(r"^designs with the suggested states: \d of 1 roll on every scenario$", r.stdout, re.M)
    for x in rows:
        assert re.search(r"^%s\s" % re.escape(x["row"]), r.stdout, re.M), x["row"]


def _keypoints(row):
    """The design's keypoints about its joint from designs.csv (Algorithm 1's
    frame: x forward, y up from the body's bottom; 60 mm body)."""
    yL, zL = float(row["y_L_mm"]), float(row["z_L_mm"]) + 30.0
    pts = []
    for k in "FEDCA":
        x, y = float(row["x" + k]) - yL, float(row["y" + k]) - zL
        pts.append((math.degrees(math.atan2(y, x)), math.hypot(x, y)))
    return pts


@pytest.mark.slow
def test_the_design_spec_holds_the_design_and_the_suggested_states(sim, tmp_path):
    r, d, rows, designs = sim
    best = int(rows[2]["design_id"])
    row = next(x for x in designs if int(x["id"]) == best)
    path = d / f"designs-sim-design-{best}-suggest.yaml"
    model = load_spec(str(path))
    g = model.geometry
    for got, want in ((g.y_L, "y_L_mm"), (g.z_L, "z_L_mm"), (g.y_G, "y_G_mm"), (g.z_G, "z_G_mm")):
        assert got == pytest.approx(float(row[want]), abs=0.006)
    assert g.tip == "flat"
    assert np.allclose(list(zip(g.phi_deg, g.r_mm)), _keypoints(row), atol=0.01)
    # the states are what `w2r-design suggest` proposes for this spec
    s = design("suggest", path)
    assert s.returncode == 0, s.stderr
    table = re.findall(r"^  (S\d)\s+(-?\d+) -> (-?\d+)\s+(-?\d+)\s+(-?\d+)\s", s.stdout, re.M)
    assert [t[0] for t in table] == ["S1", "S2", "S3"]
    for i, (name, start, end, front, rear) in enumerate(table):
        assert f"front: {front}, rear: {rear}" in _state_text(path, name)
        # the guard into this state holds over the whole region: both its ends are in it
        prev = table[i - 1][0]
        guard = next(t.when for t in model.state(prev).transitions if t.target == name and "theta_G" in t.when
                     and "rolling_back" not in t.when and "t_state" not in t.when)
        assert sorted(float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", guard)) == sorted([float(start), float(end)])
    # the geometry-only variant differs from the input spec in the geometry: section alone
    base = open(SPEC, encoding="utf-8").read().split("\n")
    geo = (d / f"designs-sim-design-{best}-spec.yaml").read_text().split("\n")
    first = base.index("geometry:")
    assert geo[:first] == base[:first]


def _state_text(path, name):
    text = open(path, encoding="utf-8").read()
    i = text.index(f"      {name}:\n")
    return text[i:text.index("transitions:", i)]


@pytest.mark.slow
def test_the_table_figures_are_what_the_twin_gives_for_the_written_spec(sim, tmp_path):
    r, d, rows, _ = sim
    row = rows[2]
    path = d / f"designs-sim-design-{row['design_id']}-suggest.yaml"
    a = analyze_from(path, 0.1, 3, tmp_path, taken=True)
    # the same run: the same figure to the digits both print
    assert re.search(r"^speed +([-0-9.]+) m/s", a.stdout, re.M).group(1) == row["flat_speed_m_s"]
    assert re.search(r"^CoT eq\. \(5\) +(\S+)", a.stdout, re.M).group(1) == row["flat_cot_eq4"]


@pytest.mark.parametrize("extra, fragment", [
    (["-n", "3", "--simulate-top", "5"], "--simulate-top 5: more than the 3 designs searched (-n)"),
    (["-n", "10", "--simulate-top", "1", "--spec", "nosuch.yaml"], "nosuch.yaml: no such spec file"),
    (["-n", "10", "--simulate-top", "1", "--spec", SPEC, "--scenario", "slope=90"],
     "--scenario 'slope=90': slope 90 deg must be within (-45, 45)"),
    (["-n", "10", "--simulate-top", "1", "--spec", SPEC, "--scheduler", "tcp://127.0.0.1:9"],
     "--scheduler tcp://127.0.0.1:9: cannot reach the Dask scheduler"),
])
def test_bad_input_is_one_sentence_exit_2_nothing_written(tmp_path, extra, fragment):
    r = design_run("search", *extra, "-o", tmp_path / "designs.csv", cwd=ROOT)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("w2r-design: ") and fragment in lines[0], r.stderr
    assert list(tmp_path.iterdir()) == []
