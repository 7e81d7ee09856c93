"""The native build cache stays under its size (hil/cache_trim.py): the
least recently used libraries go first, every name of one together, and
none that was used within the grace period."""

import os
import time

import pytest

from w2r.hil import build as hilbuild
from w2r.hil import cache_trim

MB = 1024 * 1024
LIB = hilbuild.LIB_NAME


def _entry(root, key, used, size=MB, linked=False):
    d = root / f"{key:0>20}-normal"
    d.mkdir()
    (d / LIB).write_bytes(b"\0" * size)
    (d / "sources.txt").write_text("a.cpp\n")
    if linked:
        (root / "libs").mkdir(exist_ok=True)
        os.link(d / LIB, root / "libs" / f"{key:0>20}-normal.so")
    os.utime(d / LIB, (used, used))
    return d


def test_the_least_recently_used_go_first_until_the_cache_fits(tmp_path):
    now = 1_000_000_000.0
    day = 24 * 3600
    old3 = _entry(tmp_path, "a3", now - 3 * day, linked=True)
    old2 = _entry(tmp_path, "a2", now - 2 * day)
    recent = _entry(tmp_path, "b1", now - 2 * 3600)
    fresh = _entry(tmp_path, "b0", now)
    (tmp_path / "objects").mkdir()
    (tmp_path / "objects" / "x.o").write_bytes(b"\0" * MB)   # not a library: kept
    removed = cache_trim.trim(tmp_path, LIB, limit=int(2.5 * MB), now=now)
    # 4 libraries of 1 MB (the hard link counted once): the two oldest go,
    # the linked one with its libs/ name
    assert removed == [old3, tmp_path / "libs" / f"{'a3':0>20}-normal.so", old2]
    assert not old3.exists() and not old2.exists() and not (tmp_path / "libs" / f"{'a3':0>20}-normal.so").exists()
    assert recent.is_dir() and fresh.is_dir() and (tmp_path / "objects" / "x.o").is_file()


def test_nothing_used_within_a_day_is_removed_whatever_the_size(tmp_path):
    now = 1_000_000_000.0
    kept = [_entry(tmp_path, f"c{i}", now - i * 3600) for i in range(3)]
    assert cache_trim.trim(tmp_path, LIB, limit=1, now=now) == []
    assert all(d.is_dir() for d in kept)
    assert cache_trim.trim(tmp_path, LIB, limit=0, now=now + 10 * 24 * 3600) == []   # 0: no limit


@pytest.mark.parametrize("text, mb", [("", cache_trim.DEFAULT_MAX_MB), ("512", 512), ("0", 0),
                                      ("lots", cache_trim.DEFAULT_MAX_MB), ("-3", 0)])
def test_the_limit_comes_from_w2r_cache_max_mb(monkeypatch, text, mb):
    monkeypatch.setenv("W2R_CACHE_MAX_MB", text)
    assert cache_trim.max_bytes() == mb * MB


def test_finding_a_cached_build_marks_it_used():
    lib = hilbuild.build("normal")
    old = time.time() - 3 * 24 * 3600
    os.utime(lib, (old, old))
    assert hilbuild.build("normal") == lib
    assert os.stat(lib).st_mtime > old + 24 * 3600
