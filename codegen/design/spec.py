"""Reading what the design tool needs from gait.yaml.

The geometry comes from the project's validator (w2r.codegen.load_spec, so
the section is checked exactly as w2r-codegen checks it). The legs'
mechanical ranges and the rolling gait's states are read from the located
YAML as written: the guard strings are needed verbatim (their theta_G
bounds), with their line numbers for warnings.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from .. import yamlsrc
from ..diag import Diagnostics


class UserError(Exception):
    """A problem the user can fix; the message is one sentence naming file and field."""


@dataclass
class Spec:
    path: str
    geometry: object
    front_range: tuple
    rear_range: tuple
    doc: object            # located YAML (LMap)
    text: str


def _load_geometry(path, text, doc):
    try:
        from .. import load_spec  # the project's validator, when present
    except ImportError:
        load_spec = None
    if load_spec is not None:
        from ..diag import SpecInvalid
        try:
            model = load_spec(path)
        except SpecInvalid as exc:
            first = exc.diag.format(exc.diag.errors[0]) if exc.diag.errors else str(exc)
            raise UserError(first.splitlines()[0]) from None
        geometry = getattr(model, "geometry", None)
    else:
        # fallback while the package's loader is not importable: check the
        # section alone with the same validator w2r-codegen would call
        from ..geometry import check
        diag = Diagnostics(path, text)
        geometry = check(doc["geometry"], diag) if "geometry" in doc else None
        if diag.errors:
            raise UserError(diag.format(diag.errors[0]).splitlines()[0])
    return geometry


def load(path) -> Spec:
    if not os.path.isfile(path):
        raise UserError(f"{path}: no such file")
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot be read ({exc})") from None
    diag = Diagnostics(path, text)
    doc = yamlsrc.load(text, diag)
    if doc is None or diag.errors:
        raise UserError(diag.format(diag.errors[0]).splitlines()[0])
    if not isinstance(doc, dict):
        raise UserError(f"{path}: the spec must be a YAML mapping")
    if "geometry" not in doc:
        raise UserError(f"{path}: has no 'geometry:' section; w2r-design needs the body, CoM, joints and leg "
                        "profile (see docs/design-analysis.md)")
    geometry = _load_geometry(path, text, doc)
    if geometry is None:
        raise UserError(f"{path}:{doc.keypos('geometry')[0]}: the 'geometry:' section is invalid")
    ranges = []
    for leg in ("front", "rear"):
        node = (doc.get("legs") or {}).get(leg) if isinstance(doc.get("legs"), dict) else None
        rng = node.get("range_deg") if isinstance(node, dict) else None
        if not (isinstance(rng, list) and len(rng) == 2 and all(isinstance(v, (int, float)) for v in rng)
                and rng[0] < rng[1]):
            raise UserError(f"{path}: legs.{leg}.range_deg must be [low, high] degrees for the design analysis")
        ranges.append((float(rng[0]), float(rng[1])))
    return Spec(path, geometry, ranges[0], ranges[1], doc, text)
