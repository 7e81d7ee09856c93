"""`extends: PATH` in a spec, through the real CLIs: a spec names a base
spec (relative to its own file) and each top-level section it writes
replaces the base's section whole. Errors point into the file that holds
them, a broken chain is one positioned sentence (exit 2, nothing written),
and what the HIL caches for an overlay follows edits of its base."""
import csv
import os
import subprocess
import sys

import pytest

from cli_runs import hil_run
from codegen_runs import codegen as run_codegen

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "untethered.yaml")
STOP_MODES = "modes:\n  initial: stop             # the robot holds still until the host asks\n"


def run(module, *args, cwd=None, timeout=600):
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


def codegen(spec, out, *extra):
    return run_codegen(spec, "-o", out, *extra)


def pos_of(text, marker):
    """(line, col) where marker starts in text (the first match)."""
    idx = text.index(marker)
    return text.count("\n", 0, idx) + 1, idx - (text.rfind("\n", 0, idx) + 1) + 1


def refused(r, out, where, fragment):
    """Exit 2, nothing written, and the error at FILE:LINE:COL."""
    assert r.returncode == 2, r.stdout + r.stderr
    assert not os.path.exists(out) and r.stdout == ""
    assert "Traceback" not in r.stderr
    hits = [ln for ln in r.stderr.splitlines() if ln.startswith(where + ": ")]
    assert any(fragment in h for h in hits), r.stderr


@pytest.fixture
def base(tmp_path, default_spec_text):
    path = tmp_path / "gait.yaml"
    path.write_text(default_spec_text)
    return path


def test_the_example_is_gait_yaml_with_its_modes_section(tmp_path, default_spec_text):
    # What extends means, shown on the example: the firmware it generates is
    # the firmware of gait.yaml with the modes section written in place of
    # gait.yaml's (same files byte for byte, same spec hash).
    with open(EXAMPLE, encoding="utf-8") as fh:
        example = fh.read()
    assert example.count("extends: ../gait.yaml\n") == 1
    modes = example[example.index("\nmodes:\n") + 1:]
    start = default_spec_text.index("\nmodes:\n") + 1
    end = default_spec_text.index("\n\n", start) + 1
    whole = default_spec_text[:start] + modes + default_spec_text[end:]
    (tmp_path / "whole").mkdir()
    (tmp_path / "whole" / "untethered.yaml").write_text(whole)
    a = codegen(EXAMPLE, tmp_path / "a")
    b = codegen(tmp_path / "whole" / "untethered.yaml", tmp_path / "b")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    assert "modes: initial walk; then roll when steps > 3" in a.stdout
    hash_a = [ln for ln in a.stdout.splitlines() if ": hash 0x" in ln][0].split("hash ")[1]
    hash_b = [ln for ln in b.stdout.splitlines() if ": hash 0x" in ln][0].split("hash ")[1]
    assert hash_a == hash_b
    names = sorted(os.listdir(tmp_path / "a"))
    assert names == sorted(os.listdir(tmp_path / "b")) and len(names) == 5
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_a_section_written_replaces_the_base_section_whole(tmp_path, base):
    # modes written without stop_state: the base's stop_state is not merged
    # in, so the overlay's modes section lacks it
    spec = tmp_path / "o.yaml"
    spec.write_text("extends: gait.yaml\nmodes:\n  initial: stop\n")
    r = codegen(spec, tmp_path / "gen")
    refused(r, tmp_path / "gen", f"{spec}:3:3", "modes.stop_state is required but missing")


def test_an_overlay_without_sections_is_its_base(tmp_path, base):
    sub = tmp_path / "sub"
    sub.mkdir()
    spec = sub / "same.yaml"
    spec.write_text("# the default robot, unchanged\nextends: ../gait.yaml\n")
    a = codegen(spec, tmp_path / "a")
    b = codegen(base, tmp_path / "b")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    for name in os.listdir(tmp_path / "b"):
        want = (tmp_path / "b" / name).read_text().replace("gait.yaml", "same.yaml")
        assert (tmp_path / "a" / name).read_text() == want, name


def test_an_error_in_the_base_points_into_the_base(tmp_path, default_spec_text):
    text = default_spec_text.replace("  front: {kp: 0.16,", "  front: {kpp: 0.16,", 1)
    assert text != default_spec_text
    (tmp_path / "gait.yaml").write_text(text)
    spec = tmp_path / "examples" / "u.yaml"
    spec.parent.mkdir()
    spec.write_text("extends: ../gait.yaml\n" + STOP_MODES + "  stop_state: STOP\n")
    line, col = pos_of(text, "kpp")
    r = codegen(spec, tmp_path / "gen")
    refused(r, tmp_path / "gen", f"{tmp_path / 'gait.yaml'}:{line}:{col}", "pid.front: unknown key 'kpp'")
    assert "  front: {kpp: 0.16," in r.stderr   # the base's line is echoed under it


def test_a_guard_error_in_the_base_has_its_column_in_the_base(tmp_path, default_spec_text):
    good = '{to: S2, when: "theta_G < theta_S2 and theta_G > -120"}'
    text = default_spec_text.replace(good, good.replace("theta_S2 and", "theta_S9 and"), 1)
    assert text != default_spec_text
    (tmp_path / "base.yaml").write_text(text)
    spec = tmp_path / "o.yaml"
    spec.write_text("\n\n\nextends: base.yaml\n")   # the overlay's lines must not be echoed
    line, col = pos_of(text, "theta_S9")
    r = codegen(spec, tmp_path / "gen")
    refused(r, tmp_path / "gen", f"{tmp_path / 'base.yaml'}:{line}:{col}", "theta_S9")


def test_an_unknown_section_in_the_overlay_points_into_the_overlay(tmp_path, base):
    spec = tmp_path / "o.yaml"
    spec.write_text("extends: gait.yaml\n\nmodez:\n  initial: walk\n")
    r = codegen(spec, tmp_path / "gen")
    refused(r, tmp_path / "gen", f"{spec}:3:1", "unknown key 'modez'; did you mean 'modes'?")


def test_an_unknown_section_in_the_base_points_into_the_base(tmp_path, default_spec_text):
    text = default_spec_text.replace("\nmodes:\n", "\nmodez:\n", 1)
    (tmp_path / "b.yaml").write_text(text)
    spec = tmp_path / "o.yaml"
    spec.write_text("extends: b.yaml\n" + STOP_MODES + "  stop_state: STOP\n")
    line, _ = pos_of(text, "\nmodez:")
    r = codegen(spec, tmp_path / "gen")
    refused(r, tmp_path / "gen", f"{tmp_path / 'b.yaml'}:{line + 1}:1", "unknown key 'modez'")


@pytest.mark.parametrize("files, start, where, fragment", [
    ({"o.yaml": "robot: {}\nextends: nope.yaml\n"}, "o.yaml", "o.yaml:2:10",
     "extends: cannot read the base spec {d}/nope.yaml: No such file or directory"),
    ({"o.yaml": "extends: [gait.yaml]\n"}, "o.yaml", "o.yaml:1:10",
     "extends must be the path of a base spec (a string, relative to o.yaml), not ['gait.yaml']"),
    ({"o.yaml": "extends: o.yaml\n"}, "o.yaml", "o.yaml:1:10",
     "extends: o.yaml makes a loop (o.yaml -> o.yaml): a spec cannot extend itself"),
    ({"a.yaml": "extends: b.yaml\n", "b.yaml": "# b\nextends: ./a.yaml\n"}, "a.yaml", "b.yaml:2:10",
     "extends: ./a.yaml makes a loop (a.yaml -> b.yaml -> a.yaml)"),
    ({"c1.yaml": "extends: c2.yaml\n", "c2.yaml": "extends: c3.yaml\n", "c3.yaml": "extends: c4.yaml\n",
      "c4.yaml": "extends: gait.yaml\n"}, "c1.yaml", "c4.yaml:1:10",
     "extends: gait.yaml makes a chain of 5 specs; at most 4 may extend one another"),
    ({"o.yaml": "extends: bad.yaml\n", "bad.yaml": "robot: [1,\n"}, "o.yaml", "bad.yaml:2:1",
     "YAML syntax error"),
], ids=["missing", "not-a-string", "self", "loop", "too-deep", "base-syntax"])
def test_a_broken_chain_is_one_positioned_sentence(tmp_path, base, files, start, where, fragment):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    r = codegen(tmp_path / start, tmp_path / "gen")
    refused(r, tmp_path / "gen", f"{tmp_path}/{where}", fragment.format(d=tmp_path))
    assert len([ln for ln in r.stderr.splitlines() if ln.startswith(str(tmp_path))]) == 1, r.stderr


def test_a_chain_of_four_is_accepted(tmp_path, base):
    for name, text in {"c1.yaml": "extends: c2.yaml\n", "c2.yaml": "extends: c3.yaml\n",
                       "c3.yaml": "extends: gait.yaml\n"}.items():
        (tmp_path / name).write_text(text)
    r = codegen(tmp_path / "c1.yaml", tmp_path / "gen")
    assert r.returncode == 0, r.stderr


def first_duty(csv_path):
    with open(csv_path, newline="") as fh:
        return next(csv.DictReader(x for x in fh if not x.startswith("#")))["front_duty"]


@pytest.mark.slow
def test_the_hil_rebuilds_an_overlay_when_its_base_changes(tmp_path, default_spec_text):
    # The HIL caches the validated model and the firmware build by content;
    # the first row shows the homing duty the firmware was built with.
    (tmp_path / "gait.yaml").write_text(default_spec_text)
    spec = tmp_path / "o.yaml"
    spec.write_text("extends: gait.yaml\n" + STOP_MODES + "  stop_state: STOP\n")
    args = ("--physics", "--gait", spec, "--duration", "0.05", "--quiet")
    r = hil_run(*args, "--csv", tmp_path / "a.csv")
    assert r.returncode == 0, r.stderr
    assert first_duty(tmp_path / "a.csv") == "0.2980"       # 76/255: homing.duty 0.3
    old = "  duty: 0.3 "
    assert old in default_spec_text
    (tmp_path / "gait.yaml").write_text(default_spec_text.replace(old, "  duty: 0.4 ", 1))
    r = hil_run(*args, "--csv", tmp_path / "b.csv")
    assert r.returncode == 0, r.stderr
    assert first_duty(tmp_path / "b.csv") == "0.4000"       # 102/255: the edited base's


def test_tune_refuses_an_overlay_in_one_sentence(tmp_path):
    out = tmp_path / "tuned.yaml"
    r = run("w2r.codegen.design.cli", "tune", EXAMPLE, "--trials", "1", "-o", out, cwd=ROOT, timeout=120)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"w2r-design: {EXAMPLE} extends {os.path.join(ROOT, 'gait.yaml')}:")
    assert "needs a whole spec (one without extends:)" in lines[0]
    assert not out.exists()


def test_search_simulate_top_refuses_an_overlay_naming_itself(tmp_path):
    out = tmp_path / "d.csv"
    r = run("w2r.codegen.design.cli", "search", "-n", "30", "--simulate-top", "1", "--spec", EXAMPLE, "-o", out,
            cwd=ROOT, timeout=120)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "w2r-design search --simulate-top rewrites a spec's values" in lines[0], lines
    assert not out.exists()
