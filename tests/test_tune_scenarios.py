"""The scenario set of `w2r-design tune` named in the spec (`scenarios:`):
validated with the spec (file:line:col errors from w2r-codegen), used by the
tune when the command line names none, replaced as a whole by --scenario,
and not part of the firmware (same generated files, same spec hash)."""
import os
import re

import pytest

from cli_runs import design_run
from codegen_runs import codegen as run_codegen
from test_codegen_invalid import pos_of
from w2r.codegen import load_spec
from w2r.codegen.render import render_all

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ANCHOR = "\ngaits:\n"   # the section is inserted before gaits:


def with_scenarios(text, block):
    assert text.count(ANCHOR) == 1
    return text.replace(ANCHOR, "\n" + block + ANCHOR, 1)


def codegen(spec, out):
    return run_codegen(spec, "-o", out)


def tune(*args):
    # in this process: the outcome (sentence, status, the scenarios a
    # one-trial tune ran) is the point, not the process
    return design_run("tune", *args, cwd=ROOT)


CASES = [
    ("not-a-list", "scenarios: flat\n", "flat", "scenarios must be a list, not"),
    ("empty-list", "scenarios: []\n", "[]", "scenarios must be a list of scenarios"),
    ("unknown-key", "scenarios:\n  - flat\n  - wind=3\n", "wind=3",
     "scenarios[1] 'wind=3': 'wind=3' is not one of flat, friction=MU"),
    ("bad-friction", "scenarios:\n  - friction=-1\n", "friction=-1",
     "scenarios[0] 'friction=-1': friction -1 must be in (0, 5]"),
    ("bad-step", "scenarios:\n  - step=3\n", "step=3", "'3' is not a valid value for step"),
    ("step-too-close", "scenarios:\n  - step=3@0.01\n", "step=3@0.01", "step position 0.01 m must be in [0.1, 100]"),
    ("not-text", "scenarios:\n  - {friction: 0.6}\n", "{friction", "scenarios[0] must be a text such as friction=0.6"),
    ("twice", "scenarios:\n  - noise=2\n  - friction=0.6\n  - noise=2\n", "noise=2\n\ngaits",
     "scenarios[2] 'noise=2' is already listed on line"),
    ("key-twice", "scenarios:\n  - friction=0.6,friction=0.7\n", "friction=0.6,", "friction is given twice"),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_a_bad_scenario_is_a_spec_error_at_its_line(tmp_path, default_spec_text, case):
    name, block, marker, fragment = case
    text = with_scenarios(default_spec_text, block)
    spec = tmp_path / "gait.yaml"
    spec.write_text(text)
    r = codegen(spec, tmp_path / "gen")
    assert r.returncode == 2, r.stdout + r.stderr
    assert not (tmp_path / "gen").exists()
    line, col = pos_of(text, marker)
    hits = [h for h in r.stderr.splitlines() if h.startswith(f"{spec}:{line}:{col}: ")]
    assert hits and any(fragment in h for h in hits), r.stderr
    # and the tune refuses it the same way, writing nothing
    t = tune(spec, "--trials", "1", "-o", tmp_path / "tuned.yaml")
    assert t.returncode == 2 and t.stderr.startswith(f"w2r-design: {spec}:{line}:{col}: "), t.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gait.yaml"]


def test_scenarios_are_not_firmware(tmp_path, default_spec_text):
    plain = tmp_path / "plain.yaml"
    named = tmp_path / "named.yaml"
    plain.write_text(default_spec_text)
    named.write_text(with_scenarios(default_spec_text, "scenarios:\n  - flat\n  - friction=0.7,slope=2\n"))
    a, b = load_spec(str(plain)), load_spec(str(named))
    assert [t for t, _ in b.scenarios] == ["flat", "friction=0.7,slope=2"] and a.scenarios == ()
    assert a.spec_hash == b.spec_hash
    fa, _, _ = render_all(a, "gait.yaml")
    fb, _, _ = render_all(b, "gait.yaml")
    assert fa == fb


def _ran(stdout):
    """The scenarios the best trial's per-scenario lines name, in order."""
    return re.findall(r"^  (\S+) +[-0-9.]+ m/s  CoT", stdout, re.M)


@pytest.fixture(scope="module")
def spec_with_scenarios(tmp_path_factory, default_spec_text):
    d = tmp_path_factory.mktemp("scen")
    spec = d / "gait.yaml"
    text = with_scenarios(default_spec_text, "scenarios:                # the tune's set\n  - friction=0.7\n")
    spec.write_text(text)
    return spec, text


def test_the_tune_uses_the_spec_scenarios(tmp_path, spec_with_scenarios):
    spec, text = spec_with_scenarios
    r = tune(spec, "--trials", "1", "--duration", "4", "--workers", "1", "-o", tmp_path / "tuned.yaml")
    assert r.returncode == 0, r.stderr
    line = text.split("\n").index("scenarios:                # the tune's set") + 1
    assert f"1 scenarios from the spec's scenarios: list, line {line + 1}: friction=0.7)" in r.stdout
    assert _ran(r.stdout) == ["friction=0.7"]


def test_the_command_line_replaces_the_spec_scenarios(tmp_path, spec_with_scenarios):
    spec, _ = spec_with_scenarios
    r = tune(spec, "--trials", "1", "--duration", "4", "--workers", "1", "--scenario", "flat",
             "-o", tmp_path / "tuned.yaml")
    assert r.returncode == 0, r.stderr
    assert "1 scenarios from --scenario: flat)" in r.stdout
    assert _ran(r.stdout) == ["flat"]
