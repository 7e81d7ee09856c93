"""The host decodes a device from any folder: every `w2r-codegen` run stores
the protocol layout by spec hash in $XDG_CACHE_HOME/w2r/layouts, and the host
looks it up by the hash in the device's identify frame (when --spec is not
given and there is no ./gait.yaml). Against the real firmware in the HIL."""
import json
import os
import re
import subprocess
import sys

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


def test_host_decodes_from_another_folder_by_the_device_hash(hil_serve, tmp_path):
    cache, elsewhere = tmp_path / "cache", tmp_path / "elsewhere"
    elsewhere.mkdir()
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), loop=True, link=link)
    # nothing generated on this computer yet: one sentence saying how to fix it
    r = host("monitor", link, "--plain", "--duration", 5, "--csv", elsewhere / "x.csv", cwd=elsewhere, cache=cache)
    assert r.returncode == 2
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


def test_spec_option_wins_over_the_cache(hil_serve, tmp_path):
    cache = tmp_path / "cache"
    assert codegen(SPEC, "-o", tmp_path / "gen", cache=cache).returncode == 0
    other = tmp_path / "other.yaml"
    text = open(SPEC, encoding="utf-8").read()
    other.write_text(re.sub(r"(telemetry:\s*\n\s*baud: \d+\s*\n\s*rate_hz:) 100", r"\1 50", text))
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), loop=True, link=link)
    r = host("monitor", link, "--plain", "--duration", 5, "--spec", other, cwd=tmp_path, cache=cache)
    assert r.returncode == 1 and f"got spec hash 0x{HASH:08x}" in r.stderr and str(other) in r.stderr
