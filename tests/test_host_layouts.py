"""The host decodes a device from any folder: every `w2r-codegen` run stores
the protocol layout by spec hash in $XDG_CACHE_HOME/w2r/layouts, and the host
looks it up by the hash in the device's identify frame (when --spec is not
given and there is no ./gait.yaml). Against the real firmware in the HIL."""
import json
import os
import re
import subprocess
import sys

import pytest

from codegen_runs import codegen as run_codegen
from test_host_helpers import ROOT, SPEC, read_csv
from w2r.codegen import load_spec
from w2r.hil.pytest_plugin import hil_serve  # noqa: F401  (fixture)

REC = os.path.join(ROOT, "hil", "recordings")
HASH = load_spec(SPEC).spec_hash


def host(*args, cwd, cache):
    env = dict(os.environ, XDG_CACHE_HOME=str(cache))
    return subprocess.run([sys.executable, "-m", "w2r.host.cli", *map(str, args)], cwd=str(cwd), env=env,
                          capture_output=True, text=True, timeout=120)


def codegen(*args, cache, cwd=ROOT):
    return run_codegen(*args, cwd=cwd, env=dict(os.environ, XDG_CACHE_HOME=str(cache)))


def test_codegen_stores_the_layout_by_hash(tmp_path):
    cache = tmp_path / "cache"
    r = codegen(SPEC, "-o", tmp_path / "gen", cache=cache)
    assert r.returncode == 0, r.stderr
    entry = json.loads((cache / "w2r" / "layouts" / f"{HASH:08x}.json").read_text())
    assert entry["layout"]["spec_hash"] == HASH and entry["spec"] == SPEC
    # --check stores it too (a run that writes nothing still validated the spec)
    cache2 = tmp_path / "cache2"
    codegen(SPEC, "--check", cache=cache2)
    assert (cache2 / "w2r" / "layouts" / f"{HASH:08x}.json").exists()


@pytest.mark.slow
def test_host_decodes_from_another_folder_by_the_device_hash(hil_serve, tmp_path):
    cache, elsewhere = tmp_path / "cache", tmp_path / "elsewhere"
    elsewhere.mkdir()
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), loop=True, link=link)
    # nothing generated on this computer yet: one sentence saying how to fix it
    r = host("monitor", link, "--plain", "--duration", 5, "--csv", elsewhere / "x.csv", cwd=elsewhere, cache=cache)
    assert r.returncode == 1
    # send refuses the same device with the same status and sentence
    s = host("send", link, "walk", cwd=elsewhere, cache=cache)
    assert s.returncode == r.returncode and s.stderr.split(": ", 1)[1] == r.stderr.split(": ", 1)[1]
    assert "flash" not in r.stderr and "pio run" not in r.stderr
    assert r.stderr.strip().count("\n") == 0
    assert f"hash 0x{HASH:08x}" in r.stderr and "w2r-codegen" in r.stderr and "--spec" in r.stderr
    assert not (elsewhere / "x.csv").exists()
    assert codegen(SPEC, "-o", tmp_path / "gen", cache=cache).returncode == 0
    r = host("monitor", link, "--plain", "--duration", 1.5, "--csv", elsewhere / "log.csv", cwd=elsewhere,
             cache=cache)
    assert r.returncode == 0, r.stderr
    header, rows = read_csv(elsewhere / "log.csv")
    assert len(rows) > 10 and "rolls" in header
    r = host("get", link, "pid.front.kp", cwd=elsewhere, cache=cache)
    assert r.returncode == 0 and r.stdout.strip() == "pid.front.kp = 0.16 1/deg", r.stderr
    r = host("send", link, "walk", cwd=elsewhere, cache=cache)
    assert r.returncode == 0 and "acknowledged" in r.stdout


@pytest.mark.slow
def test_the_device_hash_wins_over_a_spec_that_does_not_match(hil_serve, tmp_path):
    # Issue 22: `serve --gait mygait.yaml` from the project folder: the
    # layout is the one whose hash the device announces. A --spec or a
    # ./gait.yaml that is another robot's gives way to the cache, with a
    # note for the --spec the user named; and when nothing matches, the
    # refusal names the hashes it knows and never advises flashing.
    cache = tmp_path / "cache"
    other = tmp_path / "mygait.yaml"
    text = open(SPEC, encoding="utf-8").read()
    other.write_text(re.sub(r"(telemetry:\s*\n\s*baud: \d+\s*\n\s*rate_hz:) 100", r"\1 50", text))
    want = load_spec(str(other)).spec_hash
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), spec=str(other), loop=True, link=link)
    # nothing stored yet, from the project folder: refused, the same way by send and monitor
    r = host("send", link, "roll", cwd=ROOT, cache=cache)
    m = host("monitor", link, "--plain", "--duration", 5, cwd=ROOT, cache=cache)
    assert r.returncode == m.returncode == 1, (r.stderr, m.stderr)
    assert r.stderr.split(": ", 1)[1] == m.stderr.split(": ", 1)[1]
    assert f"hash 0x{want:08x}" in r.stderr and f"./gait.yaml is 0x{HASH:08x}" in r.stderr
    assert "flash" not in r.stderr and "pio run" not in r.stderr and r.stdout == m.stdout == ""
    # once `w2r-codegen mygait.yaml` stored its layout, the project folder's gait.yaml gives way
    assert codegen(other, "-o", tmp_path / "gen", cache=cache).returncode == 0
    r = host("send", link, "roll", cwd=ROOT, cache=cache)
    assert r.returncode == 0 and r.stdout.strip() == f"roll: acknowledged by {link}", r.stderr
    r = host("monitor", link, "--plain", "--duration", 1.5, "--spec", SPEC, cwd=tmp_path, cache=cache)
    assert r.returncode == 0 and "tel " in r.stdout, r.stderr
    assert f"not --spec {SPEC} (0x{HASH:08x})" in r.stderr
    # a --spec that is the device's own is taken as it is, without a note
    r = host("get", link, "pid.front.kp", "--spec", other, cwd=ROOT, cache=tmp_path / "empty")
    assert r.returncode == 0 and r.stdout.strip() == "pid.front.kp = 0.16 1/deg" and r.stderr == "", r.stderr
