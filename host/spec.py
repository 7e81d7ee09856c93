"""Where the host gets the protocol layout and the robot constants: from the
spec (the same function the generator uses, so they cannot differ)."""
from __future__ import annotations

import os

from .errors import HostError


def load(spec_path: str):
    """(layout, model) of a spec file, or HostError with a clear message."""
    from w2r.codegen import SpecInvalid, load_spec
    from w2r.codegen.protocol import layout_dict

    if not os.path.exists(spec_path):
        raise HostError(f"spec {spec_path} not found: pass --spec PATH, the gait.yaml the firmware was built from")
    if os.path.isdir(spec_path):
        raise HostError(f"spec {spec_path} is a directory, not a gait.yaml file")
    try:
        model = load_spec(spec_path)
    except SpecInvalid as exc:
        # codegen renders file:line:col diagnostics; show them as they are.
        raise HostError(str(exc)) from None
    except OSError as exc:
        raise HostError(f"cannot read spec {spec_path}: {exc.strerror}") from None
    return layout_dict(model), model


def mode_id(layout: dict, name: str) -> int:
    return layout["modes"].index(name)


def param_by_name(layout: dict, name: str):
    for p in layout["params"]:
        if p["name"] == name:
            return p
    return None


def did_you_mean(name: str, choices) -> str:
    import difflib
    close = difflib.get_close_matches(name, list(choices), n=3, cutoff=0.5)
    if not close:
        # Fall back to substring matches: "kp" should suggest every *.kp.
        close = [c for c in choices if name.lower() in c.lower()][:3]
    return f" (did you mean {' or '.join(close)}?)" if close else ""
