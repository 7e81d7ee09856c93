"""The cached native build: keyed by every input, rebuilt when one changes."""

import os
import subprocess

import pytest

from w2r.codegen import load_spec
from w2r.hil import build as hilbuild
from w2r.hil.recording import load
from w2r.hil.session import Emulator, replay

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SPEC = os.path.join(ROOT, "gait.yaml")


def test_unchanged_inputs_are_a_cache_hit(monkeypatch):
    first = hilbuild.build("normal", spec=SPEC)

    def no_compiler(*a, **k):
        raise AssertionError("an unchanged tree must not be recompiled")
    monkeypatch.setattr(subprocess, "Popen", no_compiler)
    monkeypatch.setattr(hilbuild, "_run", no_compiler)
    assert hilbuild.build("normal", spec=SPEC) == first
    assert first.is_file() and first.parent.name.endswith("-normal")


def test_build_key_covers_contents_and_flags(tmp_path):
    src, hdr = tmp_path / "a.cpp", tmp_path / "a.h"
    src.write_text("int f();\n")
    hdr.write_text("#define X 1\n")
    key = hilbuild.build_key([src], [hdr], ["-O2"], tmp_path)
    assert hilbuild.build_key([src], [hdr], ["-O2"], tmp_path) == key
    assert hilbuild.build_key([src], [hdr], ["-O1"], tmp_path) != key
    hdr.write_text("#define X 2\n")
    assert hilbuild.build_key([src], [hdr], ["-O2"], tmp_path) != key


def test_compile_errors_name_the_file(tmp_path):
    bad = tmp_path / "broken.cpp"
    bad.write_text("int main() { return missing; }\n")
    with pytest.raises(hilbuild.BuildError, match=r"(?s)compiling .*broken\.cpp failed:\n.*.missing. was not declared"):
        hilbuild._compile_all([bad], hilbuild.COMMON_FLAGS, tmp_path, 1, False)


@pytest.mark.slow
def test_a_changed_spec_is_a_new_build_with_its_own_tables(tmp_path):
    text = open(SPEC, encoding="utf-8").read()
    assert "  rate_hz: 100" in text
    other = tmp_path / "slow.yaml"
    other.write_text(text.replace("  rate_hz: 100", "  rate_hz: 25"), encoding="utf-8")
    lib = hilbuild.build("normal", spec=str(other))
    assert lib != hilbuild.build("normal", spec=SPEC)
    # The emulated firmware really is the other spec's: 25 Hz telemetry and
    # its own spec hash in identify.
    model = load_spec(str(other))
    rec = load(os.path.join(ROOT, "hil", "recordings", "upright.csv"))
    result = replay(Emulator(rec, model, str(other)), [], 2.0)
    assert len(result.lines) == pytest.approx(50, abs=2)
    assert result.identify["spec_hash"] == model.spec_hash != load_spec(SPEC).spec_hash


def test_a_cached_library_loads_after_the_checkout_that_built_it_is_gone(tmp_path):
    # The cache is shared by every checkout; a library built by another
    # one carries that venv's RUNPATH. Overwrite it with a path of the same
    # length that does not exist, as after `rm -rf` of that checkout.
    import sys
    lib = hilbuild.build("normal", spec=SPEC)
    data = bytearray(lib.read_bytes())
    # Whichever checkout built it (a cache hit may be another's).
    import re
    m = re.search(rb"/[^\0]*/site-packages/mujoco\0", bytes(data))
    assert m, "the library names a MuJoCo directory in its RUNPATH"
    at, runpath = m.start(), m.group()[:-1]
    gone = b"/" + b"x" * (len(runpath) - 1)
    data[at:at + len(runpath)] = gone
    moved = tmp_path / lib.name
    moved.write_bytes(bytes(data))
    probe = ("import ctypes, sys\n"
             "from w2r.hil import build\n"
             "lib = build.load_library(sys.argv[1])\n"
             "lib.hil_twin_mujoco_version.restype = ctypes.c_char_p\n"
             "print(lib.hil_twin_mujoco_version().decode())\n")
    out = subprocess.run([sys.executable, "-c", probe, str(moved)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == hilbuild.mujoco_dist()[2]


def test_the_shim_objects_are_shared_by_every_spec(tmp_path):
    # The shim includes nothing generated: a build for another spec (and
    # the self-test sketch) reuses its objects (same cache path), compiled
    # without the spec's generated folder on the include path; the
    # firmware's are its own.
    text = open(SPEC, encoding="utf-8").read()
    other = tmp_path / "slow.yaml"
    other.write_text(text.replace("  rate_hz: 100", "  rate_hz: 25"), encoding="utf-8")
    root = hilbuild.repo_root()
    mj_inc, _, mj_version = hilbuild.mujoco_dist()
    shared = {}
    for spec in (SPEC, str(other)):
        gen = hilbuild.generate(spec, root)
        flags = (hilbuild.COMMON_FLAGS + hilbuild.VARIANTS["normal"]
                 + ["-I%s" % d for d in hilbuild.include_dirs(root, gen)] + ["-isystem", str(mj_inc)])
        objs = hilbuild._shared_objects(root, "normal", flags, gen, mj_inc, mj_version)
        assert set(objs) == set(hilbuild.shim_sources())
        assert all("-I%s" % gen not in f for _, f in objs.values())
        shared[spec] = {src: obj for src, (obj, _) in objs.items()}
    assert shared[SPEC] == shared[str(other)]
    # the shim self-test sketch links the same shim objects
    sketch_flags = (hilbuild.COMMON_FLAGS + hilbuild.VARIANTS["normal"]
                    + ["-I%s" % d for d in (hilbuild.NATIVE_DIR, hilbuild.SKETCH_DIR)] + ["-isystem", str(mj_inc)])
    sketch = hilbuild._shared_objects(root, "normal", sketch_flags, None, mj_inc, mj_version)
    assert {src: obj for src, (obj, _) in sketch.items()} == shared[SPEC]
    assert all("-I%s" % hilbuild.SKETCH_DIR not in f for _, f in sketch.values())
    assert hilbuild.generate(SPEC, root) != hilbuild.generate(str(other), root)
    asan = hilbuild._shared_objects(root, "asan", hilbuild.COMMON_FLAGS + hilbuild.VARIANTS["asan"], gen, mj_inc,
                                    mj_version)
    assert not set(o for o, _ in asan.values()) & set(shared[SPEC].values())


def test_a_spec_differing_only_in_what_the_firmware_does_not_compile_in_shares_the_library(tmp_path, monkeypatch):
    # The twin's motor and the file name are not in the firmware's tables:
    # the second spec's build compiles and links nothing and loads the same
    # code (a changed rate, in the tables, is its own build: the test above).
    text = open(SPEC, encoding="utf-8").read()
    assert text.count("  no_load_rpm: 60") == 1
    a, b = tmp_path / "owner.yaml", tmp_path / "fitted.yaml"
    a.write_text(text.replace("  no_load_rpm: 60", "  no_load_rpm: 55"), encoding="utf-8")
    b.write_text(text.replace("  no_load_rpm: 60", "  no_load_rpm: 50.5"), encoding="utf-8")
    first = hilbuild.build("normal", spec=str(a))

    def no_compiler(*a, **k):
        raise AssertionError("the same firmware code must not be compiled again")
    monkeypatch.setattr(subprocess, "Popen", no_compiler)
    monkeypatch.setattr(hilbuild, "_run", no_compiler)
    lib = hilbuild.build("normal", spec=str(b))
    assert lib != first and os.path.samefile(lib, first)     # one file in the cache, two keys
    assert lib == hilbuild.build("normal", spec=str(b))
