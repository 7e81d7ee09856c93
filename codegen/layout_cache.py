"""The per-user store of protocol layouts, keyed by spec hash.

Every `w2r-codegen` run stores the layout of the spec it validated in
``$XDG_CACHE_HOME/w2r/layouts/<hash>.json`` (``~/.cache`` when the variable
is unset). `w2r-host` run from any folder then finds how to decode a device
from the hash the device announces in its identify frame, without the
gait.yaml beside it. The entry is the same ``layout_dict`` the generator
writes into w2r_protocol.py, plus the few robot facts the host shows (leg
ranges, robot constants) and where the spec was.
"""
from __future__ import annotations

import json
import os


def cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "w2r", "layouts")


def path_for(spec_hash: int) -> str:
    return os.path.join(cache_dir(), f"{spec_hash:08x}.json")


def entry(model) -> dict:
    from .protocol import layout_dict
    return {
        "layout": layout_dict(model),
        "spec": os.path.abspath(model.path) if model.path else "",
        "legs": {leg.name: [float(x) for x in leg.range_deg] for leg in model.legs},
        "robot": {k: v for k, v in model.robot.items() if isinstance(v, (int, float, str))},
        "uprights": dict(model.uprights),
    }


def store(model) -> str:
    """Write the entry for model (whole or not at all); returns its path.
    Raises OSError when the cache folder cannot be written."""
    path = path_for(model.spec_hash)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    data = entry(model)
    try:
        with open(path, encoding="utf-8") as fh:
            stored = json.load(fh)
        # An entry holding the same JSON values is not written again. They
        # are compared in the compact encoding, exact for every type and
        # float and encoded in C, where the indented text below is encoded
        # in Python and took a twentieth of a generator run to make.
        if _compact(stored) == _compact(data):
            return path
    except (OSError, ValueError):
        pass
    from .cli_common import write_atomic
    write_atomic(path, json.dumps(data, indent=1, sort_keys=True) + "\n")
    return path


def _compact(data) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"))


def lookup(spec_hash: int):
    """The stored entry for a hash, or None."""
    try:
        with open(path_for(spec_hash), encoding="utf-8") as fh:
            e = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(e, dict) or e.get("layout", {}).get("spec_hash") != spec_hash:
        return None
    return e
