"""Native unit tests of the firmware's portable core (firmware/lib/w2r_core).

Each module has a small C++ program under firmware/test/; it is compiled with
the HIL's warning flags (g++ -std=c++11 -Wall -Wextra -Werror) and again with
AddressSanitizer + UndefinedBehaviorSanitizer, and must exit 0. Virtual time
only: nothing here depends on the wall clock.
"""
from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from toolchains import require_tool
from w2r.hil.build import shared_cache
from generated import protocol_layout

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "firmware" / "lib" / "w2r_core" / "src"
GEN = ROOT / "firmware" / "src" / "generated"
TESTS = ROOT / "firmware" / "test"
BUILD = shared_cache() / "firmware_test"
CXX = os.environ.get("CXX", "g++")
BASE = ["-std=c++11", "-Wall", "-Wextra", "-Werror", "-O1", "-g"]
VARIANTS = {
    "plain": ["-O2"],
    "asan": ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"],
}
MODULES = ["estimator", "quadrature", "pid", "protocol", "gait", "controller", "safety"]


def _require_cxx():
    require_tool(CXX, install="apt-get install g++")


def _key(variant: str, srcs) -> str:
    """Content key of a build step: compiler, flags, the bytes of its
    sources and of every header they can include (never their location)."""
    from w2r.hil.build import _compiler_stamp
    h = hashlib.sha256()
    h.update(_compiler_stamp().encode() + b"\0" + " ".join(BASE + VARIANTS[variant]).encode())
    headers = sorted(p for d in (CORE, GEN, TESTS) for p in d.glob("*.h"))
    for p in list(srcs) + headers:
        h.update(b"\0" + str(p.relative_to(ROOT)).encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:20]


def _compile(variant: str, src: Path, obj: Path):
    cmd = [CXX, *BASE, *VARIANTS[variant], f"-I{CORE}", f"-I{GEN}", f"-I{TESTS}", "-c", str(src), "-o", str(obj)]
    return cmd, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def core_objects(variant: str) -> list:
    """The core library and the tables compiled once per variant for all
    seven test programs (each used to compile all of them again: 14 builds
    of 16 sources, most of this file's time on a cold cache). Under a lock,
    so pytest-xdist's workers wait for one compile instead of racing it;
    each object is keyed by its own bytes and every header."""
    import fcntl
    srcs = sorted(CORE.glob("*.cpp")) + [GEN / "w2r_tables.cpp"]
    folder = BUILD / variant / "objects"
    folder.mkdir(parents=True, exist_ok=True)
    objs = [folder / f"{src.stem}-{_key(variant, [src])}.o" for src in srcs]
    with open(folder / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        jobs = []
        for src, obj in zip(srcs, objs):
            if not obj.is_file():
                tmp = obj.with_name(f".tmp-{os.getpid()}-{obj.name}")
                jobs.append((obj, tmp, *_compile(variant, src, tmp)))
        failed = []
        for obj, tmp, cmd, proc in jobs:
            out = proc.communicate()[0]
            if proc.returncode == 0:
                os.replace(tmp, obj)
            else:
                failed.append(f"compile failed: {' '.join(cmd)}\n{out}")
        assert not failed, "\n".join(failed)
    return objs


def build(module: str, variant: str) -> Path:
    """The test program, from the shared content-keyed cache when its inputs
    are unchanged (the sanitizer builds are most of this file's time)."""
    _require_cxx()
    test_src = TESTS / f"test_{module}.cpp"
    srcs = [test_src] + sorted(CORE.glob("*.cpp")) + [GEN / "w2r_tables.cpp"]
    out = BUILD / variant / _key(variant, srcs) / f"test_{module}"
    if out.is_file():
        return out
    objs = core_objects(variant)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".tmp-{os.getpid()}-{out.name}"
    cmd, proc = _compile(variant, test_src, tmp.with_suffix(".o"))
    stderr = proc.communicate()[0]
    assert proc.returncode == 0, f"compile failed: {' '.join(cmd)}\n{stderr}"
    link = [CXX, *BASE, *VARIANTS[variant], str(tmp.with_suffix(".o")), *map(str, objs), "-o", str(tmp)]
    r = subprocess.run(link, capture_output=True, text=True)
    os.unlink(tmp.with_suffix(".o"))
    assert r.returncode == 0, f"link failed: {' '.join(link)}\n{r.stderr}"
    os.replace(tmp, out)
    return out


# Each module's unit program is a compile and a link of its own (the core's
# objects once per variant): 1-4 s of CPU each, the slow tier's.
@pytest.mark.slow
@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("module", MODULES)
def test_core_module(module, variant):
    exe = build(module, variant)
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1", UBSAN_OPTIONS="print_stacktrace=1")
    r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=120, env=env)
    sys.stdout.write(r.stdout)
    assert r.returncode == 0, f"{exe.name} ({variant}) failed:\n{r.stdout}\n{r.stderr}"
    # check.h's last line; "10 failures" must not pass for "0 failures"
    m = re.search(r"^\S+: ([0-9]+) checks, ([0-9]+) failures$", r.stdout, re.M)
    assert m, f"{exe.name} ({variant}) printed no summary line:\n{r.stdout}"
    assert int(m.group(2)) == 0 and int(m.group(1)) > 0, m.group(0)


def _layout():
    return protocol_layout()


def _crc16(data: bytes) -> int:
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


@pytest.mark.slow
def test_cpp_frames_decode_with_python_layout():
    """The C++ framer's bytes are what the Python side expects: every message
    type, its id, its payload size, the CRC and its byte order."""
    import struct

    exe = build("protocol", "plain")
    r = subprocess.run([str(exe), "--dump"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    layout = _layout()
    frames = {}
    for line in r.stdout.splitlines():
        name, _, hexs = line.partition(" ")
        if name in layout["messages"]:
            frames[name] = bytes.fromhex(hexs)
    assert set(frames) == set(layout["messages"]), "a message type has no C++ round trip"
    for name, f in frames.items():
        spec = layout["messages"][name]
        assert f[0] == layout["sync"]
        n = f[1]
        assert n == struct.calcsize(spec["format"]), name
        assert f[2] == spec["id"], name
        assert len(f) == 4 + n + 2
        assert int.from_bytes(f[-2:], "little") == _crc16(f[1:-2]), name
        struct.unpack(spec["format"], f[4:4 + n])
    from w2r.host.framing import FrameDecoder
    dec = FrameDecoder(layout)
    got = dec.feed(b"".join(frames.values()))
    assert [g.name for g in got] == list(frames)
