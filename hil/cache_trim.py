"""The native build cache's size (``~/.cache/w2r/hil``, hil/build.py).

Every spec a user builds, tunes or fits adds a library of a few MB, and
nothing took one away: a machine that had run the project for a day held
3.3 GB. After each new build the cache is trimmed to ``W2R_CACHE_MAX_MB``
(default 2048; 0 keeps everything) by removing the libraries used least
recently, every name of one together (an entry folder and its hard link
under ``libs/``). Loading a library (build.load_private) and finding it
(build.build) mark it used, so a running study or test suite keeps what it
loads; one used within the last GRACE_S is never removed, whatever the
size. The compiled objects under ``objects/`` and the twin's model caches
are small and stay.
"""
from __future__ import annotations

import os
import re
import shutil
import time
from pathlib import Path

DEFAULT_MAX_MB = 2048
GRACE_S = 24 * 3600.0         # a library loaded within a day stays
ENTRY = re.compile(r"^[0-9a-f]{20}-[a-z]+(-sketch)?$")
LIB_SUFFIX = ".so"


def max_bytes() -> int:
    """W2R_CACHE_MAX_MB as bytes (0: no limit); an unreadable value is the
    default, since a cache setting must never stop a build."""
    text = os.environ.get("W2R_CACHE_MAX_MB", "")
    try:
        mb = float(text) if text.strip() else DEFAULT_MAX_MB
    except ValueError:
        mb = DEFAULT_MAX_MB
    return max(0, int(mb * 1024 * 1024))


def mark_used(lib) -> None:
    """A library was found or loaded: it is the newest (its inode's mtime,
    which every hard link to it shares)."""
    try:
        os.utime(lib)
    except OSError:
        pass


def _builds(root: Path, lib_name: str) -> dict:
    """{inode: {"used": mtime, "bytes": size, "paths": [what to remove]}}."""
    out: dict = {}

    def add(lib: Path, remove: Path, extra: int) -> None:
        st = lib.stat()
        b = out.setdefault(st.st_ino, {"used": st.st_mtime, "bytes": st.st_size, "paths": []})
        b["paths"].append(remove)
        b["bytes"] += extra
    for d in root.iterdir() if root.is_dir() else ():
        try:
            if d.is_dir() and ENTRY.match(d.name) and (d / lib_name).is_file():
                extra = sum(f.stat().st_size for f in d.iterdir() if f.is_file() and f.name != lib_name)
                add(d / lib_name, d, extra)
        except OSError:
            continue      # another process removed or is replacing it
    libs = root / "libs"
    for f in libs.iterdir() if libs.is_dir() else ():
        try:
            if f.is_file() and f.name.endswith(LIB_SUFFIX) and not f.name.startswith("."):
                add(f, f, 0)
        except OSError:
            continue
    return out


def trim(root, lib_name: str, limit=None, now=None) -> list:
    """Remove the least recently used builds until the cache holds at most
    limit bytes (default max_bytes()), none used within GRACE_S; returns
    the paths removed, oldest first."""
    limit = max_bytes() if limit is None else limit
    if limit <= 0:
        return []
    now = time.time() if now is None else now
    builds = _builds(Path(root), lib_name)
    total = sum(b["bytes"] for b in builds.values())
    removed = []
    for b in sorted(builds.values(), key=lambda b: b["used"]):
        if total <= limit or now - b["used"] < GRACE_S:
            break
        for p in b["paths"]:
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                try:
                    p.unlink()
                except OSError:
                    pass
            removed.append(p)
        total -= b["bytes"]
    return removed
