"""The twin's physical parameters and their provenance (`w2r-hil params`,
the spec's parameters: section) and ensembles over them (`w2r-hil run
--physics --ensemble N`), through the real command line."""

import csv
import os

import pytest

from cli_runs import hil_run
from inproc import run_main

from w2r.codegen import SpecInvalid, load_spec
from w2r.codegen.parameters import PHYSICAL
from w2r.hil import cli as hil_cli
from w2r.hil.studies import ensemble

HERE = os.path.dirname(os.path.abspath(__file__))
SPEC = os.path.join(os.path.dirname(HERE), "gait.yaml")


def params(*args):
    return run_main(hil_cli.main, ["params", *map(str, args)], prog="w2r-hil")


def test_every_physical_parameter_of_the_default_spec_has_a_source_or_an_interval():
    r = params("--gait", SPEC)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    for key in PHYSICAL:
        line = next(x for x in lines if x.startswith(key + " = "))
        assert " source: " in line or " estimate [" in line, line
    assert "0 unsourced" in r.stdout
    # the CoM height was chosen to make the twin roll: the table says so
    com = lines.index(next(x for x in lines if x.startswith("geometry.com_mm.z = 3 mm")))
    assert "FITTED" in lines[com + 1]
    assert "estimate [41, 60]" in next(x for x in lines if x.startswith("plant.no_load_rpm"))
    md = params("--gait", SPEC, "--markdown")
    assert md.returncode == 0 and md.stdout.startswith("| parameter | value |")


def test_docs_twin_md_holds_the_parameter_table_the_spec_gives():
    # docs/twin.md quotes `w2r-hil params --markdown`: a spec change that
    # is not regenerated there is a second, stale copy (it once lacked the
    # board's 14 rows).
    md = params("--gait", SPEC, "--markdown")
    assert md.returncode == 0, md.stderr
    with open(os.path.join(os.path.dirname(HERE), "docs", "twin.md"), encoding="utf-8") as fh:
        doc = fh.read()
    table = md.stdout.strip("\n")
    assert table.count("\n") >= 50
    assert table in doc, "docs/twin.md's parameter table differs from `w2r-hil params --markdown`"


@pytest.mark.parametrize("old, new, message", [
    ("  robot.mass_kg: {source:", "  robot.mas_kg: {source:", "did you mean 'robot.mass_kg'"),
    ("    estimate: [0, 3.0e-3]\n    basis: \"ours: gearbox viscous loss; no figure found\"",
     "    estimate: [0, 3.0e-3]", "parameters.plant.viscous_nms: an estimate needs its basis"),
    ("  robot.motors_per_leg: {source:", "  robot.motors_per_leg: {estimate: [1, 2], source:", "exactly one of"),
], ids=["unknown-key", "no-basis", "both"])
def test_a_bad_parameters_entry_is_one_error_naming_its_key(tmp_path, old, new, message):
    text = open(SPEC, encoding="utf-8").read()
    assert text.count(old) == 1
    bad = tmp_path / "gait.yaml"
    bad.write_text(text.replace(old, new), encoding="utf-8")
    with pytest.raises(SpecInvalid) as e:
        load_spec(str(bad))
    assert message in str(e.value)
    assert str(bad) in str(e.value)


def test_a_value_outside_its_estimate_is_a_warning_naming_it(tmp_path):
    from w2r.codegen import check_spec
    text = open(SPEC, encoding="utf-8").read()
    bad = tmp_path / "gait.yaml"
    bad.write_text(text.replace("    estimate: [41, 60]", "    estimate: [41, 50]"), encoding="utf-8")
    model, diag = check_spec(str(bad))
    assert model is not None and not diag.errors
    assert [w.message for w in diag.warnings if "no_load_rpm" in w.message] == [
        "parameters.plant.no_load_rpm: the value 60 lies outside its estimate [41, 50]; widen the interval "
        "or say where the value comes from"]


@pytest.fixture(scope="module")
def roll_ensemble(tmp_path_factory):
    d = tmp_path_factory.mktemp("ens")
    out = []
    for k in range(2):
        r = hil_run("--physics", "--gait", SPEC, "--mode", "roll", "--ensemble", "3", "--workers", "1",
                    "--seed", "5", "--duration", "3", "--csv", d / f"m{k}.csv", "--figure", d / f"b{k}.png",
                    *(["--attribute"] if k else []))
        assert r.returncode == 0, r.stderr
        out.append(r)
    return d, out


@pytest.mark.slow
def test_an_ensemble_is_deterministic_for_its_seed(roll_ensemble):
    d, (a, b) = roll_ensemble
    # b asked for --attribute too: its report is a's, then that section.
    assert b.stdout.startswith(a.stdout)
    assert (d / "m0.csv").read_bytes() == (d / "m1.csv").read_bytes()
    assert (d / "b0.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "ensemble of 3 twin runs" in a.stdout and "success: " in a.stdout


@pytest.mark.slow
def test_the_bands_lie_within_the_members_and_the_draws_within_their_intervals(roll_ensemble):
    d, (a, _) = roll_ensemble
    members = list(csv.DictReader(open(d / "m0.csv", encoding="utf-8")))
    assert len(members) == 3
    model = load_spec(SPEC)
    for key in ensemble.drawn_keys(model):
        lo, hi = dict(model.parameters)[key]["estimate"]
        assert all(lo <= float(m[key]) <= hi for m in members), key
    assert len({m["noise_seed"] for m in members}) == 3
    # the printed band of the speed: median and 5-95 % inside the members' range
    speeds = sorted(float(m["speed_m_s"]) for m in members)
    line = next(x for x in a.stdout.splitlines() if x.startswith("speed (m/s)"))
    med, p5, p95, lo, hi = [float(v) for v in line.split()[2:9] if v != "-"]
    # printed to 3 decimals: off by at most half of the last digit (0.1185 prints as 0.118)
    half = 5e-4 + 1e-9
    assert lo == pytest.approx(speeds[0], abs=half) and hi == pytest.approx(speeds[-1], abs=half)
    assert lo <= p5 <= med <= p95 <= hi
    ok = sum(1 for m in members if m["ok"] == "1")
    assert f"success: {ok}/3 members" in a.stdout


def test_member_draws_depend_only_on_the_seed_and_their_index():
    model = load_spec(SPEC)
    three = ensemble.draw(model, 3, seed=9)
    five = ensemble.draw(model, 5, seed=9)
    assert five[:3] == three
    assert ensemble.draw(model, 3, seed=10) != three
    nominal = ensemble.draw(model, 2, seed=9, nominal=True)
    assert all(m["values"] == {} for m in nominal)
    sens = ensemble.sensitivity_members(model, seed=1)
    assert len(sens) == 1 + 2 * len(ensemble.drawn_keys(model))


@pytest.mark.parametrize("args, message", [
    (["--mode", "roll", "--ensemble", "2", "--imu", "x.csv"], "--ensemble and --sensitivity run the physics twin"),
    (["--physics", "--mode", "roll", "--workers", "2"], "belong to --ensemble N or --sensitivity"),
    (["--physics", "--ensemble", "2"], "an ensemble needs the gait to run"),
    (["--physics", "--mode", "roll", "--ensemble", "2", "--sensitivity"], "two studies"),
    (["--physics", "--mode", "roll", "--ensemble", "0"], "outside 1..1000 members"),
    (["--physics", "--mode", "roll", "--ensemble", "2", "--workers", "0"], "--workers 0: at least one worker"),
    (["--physics", "--mode", "roll", "--ensemble", "2", "--scheduler", "tcp://127.0.0.1:1"],
     "--scheduler tcp://127.0.0.1:1: cannot reach the Dask scheduler"),
    (["--physics", "--mode", "roll", "--ensemble", "2", "--nominal", "--sensitivity"], "two studies"),
    (["--physics", "--mode", "roll", "--ensemble", "2", "--fault", "imu-absent"], "--fault is not varied"),
    (["--physics", "--mode", "roll", "--sensitivity", "--attribute"], "--attribute fits the draws of an --ensemble N"),
    (["--physics", "--mode", "roll", "--ensemble", "2", "--nominal", "--attribute"],
     "without --nominal, nothing is drawn"),
    (["--physics", "--mode", "roll", "--attribute"], "--attribute belong to --ensemble N"),
])
def test_ensemble_usage_errors_are_one_sentence_and_write_nothing(tmp_path, args, message):
    out = tmp_path / "m.csv"
    r = hil_run(*args, "--csv", out)
    assert r.returncode == 2
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()


def test_an_ensemble_into_a_missing_folder_says_so_before_it_runs(tmp_path):
    out = tmp_path / "no" / "m.csv"
    r = hil_run("--physics", "--mode", "roll", "--ensemble", "2", "--csv", out)
    assert r.returncode == 2
    assert r.stderr.strip() == f"w2r-hil: {out}: cannot write it: the folder {out.parent} does not exist"


def test_a_robust_tune_scores_its_trials_on_one_fixed_ensemble(tmp_path):
    from cli_runs import design_run
    out = tmp_path / "tuned.yaml"
    runs = [design_run("tune", SPEC, "--robust", "2", "--quantile", "1", "--trials", "2", "--workers", "1",
                       "--duration", "2", "--seed", "4", "--min-speed", "0", "-o", out) for _ in range(2)]
    a, b = runs
    assert "quantile 1 over an ensemble of 2 members (seed 4, quantile 1)" in a.stdout
    # trial 0 is the spec, the same members each time: the same verdicts
    verdicts = [[x for x in r.stdout.splitlines() if x.startswith("trial ")] for r in runs]
    assert verdicts[0] == verdicts[1] and len(verdicts[0]) == 2


@pytest.mark.slow
def test_a_robust_tune_compares_the_spec_s_score_with_the_tuned_one(tmp_path):
    """The closing line sets the spec's own score (trial 0: the same quantile
    over the same members) against the best trial's; it once set the spec's
    worst member's CoT there instead (72 against a quantile's 6.7: "-91 %")."""
    import re

    from cli_runs import design_run
    r = design_run("tune", os.path.join(os.path.dirname(HERE), "examples", "robust-roll.yaml"), "--robust", "2", "--quantile", "1",
                   "--trials", "3", "--workers", "1", "--duration", "6", "--seed", "1", "--min-speed", "0",
                   "-o", tmp_path / "tuned.yaml")
    assert r.returncode == 0, r.stderr
    scores = {int(m.group(1)): float(m.group(2))
              for m in re.finditer(r"^trial (\d+) \(\d+/3\): worst ([0-9.]+),", r.stdout, re.M)}
    assert 0 in scores and len(scores) >= 2, r.stdout      # the spec scored, and another trial did
    spec, tuned = scores[0], min(scores.values())
    gain = (tuned - spec) / spec * 100
    assert f"score (quantile 1 over the members): spec {spec:.3f} -> tuned {tuned:.3f} ({gain:+.1f} %)" in r.stdout
    assert "worst case over the scenarios" not in r.stdout     # the table's title says the quantile too
    assert "best trials (cot, quantile 1 over the members)" in r.stdout


@pytest.mark.slow
def test_a_robust_tune_on_the_cot_from_power_scores_the_members_power_figure(tmp_path):
    """--objective cot_power: trial 0 (the spec) scores the worst member's
    CoT from modelled power, the figure `w2r-hil run --ensemble` gives the
    same members (the issue's acceptance figure; eq. (4)'s is another)."""
    import re

    from cli_runs import design_run
    spec = os.path.join(os.path.dirname(HERE), "examples", "robust-roll.yaml")
    r = design_run("tune", spec, "--objective", "cot_power", "--robust", "2", "--quantile", "1", "--trials", "2",
                   "--workers", "1", "--duration", "6", "--seed", "1", "--min-speed", "0", "-o", tmp_path / "tuned.yaml")
    assert r.returncode == 0, r.stderr
    spec_score = float(re.search(r"^trial 0 \(\d+/2\): worst ([0-9.]+),", r.stdout, re.M).group(1))
    assert "best trials (cot_power, quantile 1 over the members)" in r.stdout
    e = hil_run("--physics", "--gait", spec, "--mode", "roll@0.1", "--ensemble", "2", "--seed", "1", "--duration", "6",
                "--workers", "1", "--csv", tmp_path / "m.csv")
    assert e.returncode == 0, e.stderr
    rows = list(csv.DictReader(open(tmp_path / "m.csv")))
    assert all(row["ok"] == "1" for row in rows), rows     # so the worst is a member's figure, not a failure
    power = [float(row["cot_power"]) for row in rows]
    eq4 = [float(row["cot"]) for row in rows]
    assert spec_score == pytest.approx(max(power), rel=1e-3)
    assert spec_score != pytest.approx(max(eq4), rel=0.1)


@pytest.mark.parametrize("args, message", [
    (["--robust", "2", "--scenario", "flat"], "--robust N scores the trials on an ensemble, --scenario on scenarios"),
    (["--robust", "2", "--quantile", "0.2"], "--quantile 0.2: give a quantile in [0.5, 1]"),
])
def test_robust_tune_usage_errors(tmp_path, args, message):
    from cli_runs import design_run
    out = tmp_path / "tuned.yaml"
    r = design_run("tune", SPEC, *args, "--trials", "2", "--workers", "1", "-o", out)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert not out.exists()


def test_a_failed_robust_trial_tells_the_sampler_how_many_members_failed():
    # A robust trial's failure is one verdict over its members; the sampler
    # must still learn that 1 failed member of 16 is nearer a gait than 15.
    from w2r.hil.tune import _penalty
    run = {"distance_m": 1.0}

    def trial(bad):
        return {"runs": [run] * 16, "failed": f"{bad} of 16 members failed (quantile 1)", "success": (16 - bad) / 16}
    for objective, worse in (("cot", max), ("speed", min)):
        told = [_penalty(trial(bad), objective) for bad in (1, 8, 15)]
        assert worse(told) == told[-1] and len(set(told)) == 3, (objective, told)
        assert told == sorted(told, reverse=objective == "speed")


@pytest.mark.slow
def test_an_ensemble_leaves_nothing_in_the_temporary_folder(tmp_path):
    # A real process with worker processes (which exit without atexit): the
    # workers' copy of the spec is in the build cache, one per spec.
    import subprocess
    import sys
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = dict(os.environ, TMPDIR=str(scratch))
    r = subprocess.run([sys.executable, "-m", "w2r.hil.cli", "run", "--physics", "--gait", SPEC, "--mode", "roll",
                        "--ensemble", "2", "--workers", "2", "--duration", "0.5",
                        "--csv", str(tmp_path / "m.csv")], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "ensemble of 2 twin runs" in r.stdout
    assert sorted(os.listdir(scratch)) == []


@pytest.mark.slow
def test_attribute_on_too_few_members_says_how_many_it_needs(roll_ensemble):
    _, (a, b) = roll_ensemble
    extra = b.stdout[len(a.stdout):]
    n = len(ensemble.drawn_keys(load_spec(SPEC)))
    assert extra.startswith("what moves the figures over the ")
    assert f"{n} estimates need at least {2 * (n + 1)} (--ensemble more members)" in extra


def test_attribute_recovers_a_known_dependence_and_the_figure_at_the_spec_s_values():
    from w2r.hil.studies import attribution
    keys = ["a", "b", "c"]
    iv = {"a": (0.0, 2.0), "b": (10.0, 20.0), "c": (-1.0, 1.0)}
    nominal = {"a": 0.5, "b": 10.0, "c": 0.0}
    members, runs = [], []
    for i in range(12):
        v = {"a": (i % 3) * 1.0, "b": 10.0 + (i * 7 % 11), "c": ((i * 5) % 9) / 4.0 - 1.0}
        members.append({"values": v})
        # speed rises 0.2 m/s over a's interval, falls 0.1 over b's; c does nothing.
        # The CoT from power doubles over b's interval, halves over c's.
        runs.append({"ok": i != 11, "speed_m_s": 0.3 + 0.1 * v["a"] - 0.01 * (v["b"] - 10.0),
                     "s_per_cycle": None, "cot": 1.0,
                     "cot_power": 0.4 * 2.0 ** ((v["b"] - 10.0) / 10.0) * 0.5 ** ((v["c"] + 1.0) / 2.0)})
    runs[11]["speed_m_s"] = 99.0      # a failed member is not fitted
    f = attribution.fit(runs, members, keys, iv, nominal)
    r2, effects, at, _ = f["speed_m_s"]
    assert r2 == pytest.approx(1.0)
    assert dict(effects)["a"] == pytest.approx(0.2) and dict(effects)["b"] == pytest.approx(-0.1)
    assert dict(effects)["c"] == pytest.approx(0.0, abs=1e-9)
    assert [k for k, _ in effects][:2] == ["a", "b"]
    assert at == pytest.approx(0.3 + 0.05)
    r2, effects, at, _ = f["cot_power"]
    assert dict(effects)["b"] == pytest.approx(2.0) and dict(effects)["c"] == pytest.approx(0.5)
    assert at == pytest.approx(0.4 * 0.5 ** 0.5)
    assert f["s_per_cycle"] is None
    t = attribution.text(runs, members, keys, iv, nominal)
    assert "speed (m/s): R^2 1.00; a +0.200; b -0.100" in t
    assert "at the spec's values the fit gives 0.350" in t
    assert "time per revolution / walk cycle (s): too few members have it" in t


@pytest.mark.slow
def test_an_ensemble_of_a_spec_that_extends_another_runs(tmp_path):
    # The workers get the base too (it failed with a traceback: extends:
    # ../gait.yaml did not resolve beside the workers' copy).
    heavy = os.path.join(os.path.dirname(HERE), "examples", "heavy.yaml")
    r = hil_run("--physics", "--gait", heavy, "--mode", "roll", "--ensemble", "2", "--workers", "1",
                "--duration", "0.5", "--csv", tmp_path / "m.csv")
    assert r.returncode == 0, r.stderr
    assert "ensemble of 2 twin runs of " in r.stdout
    assert len((tmp_path / "m.csv").read_text().splitlines()) == 3
