"""Physical -> native unit conversion, keeping a record of every rounding."""
from __future__ import annotations


class Rounding:
    """Collects conversions whose native value is not exact, for the summary."""

    def __init__(self):
        self.items: list = []

    def to_int(self, what: str, physical: float, scale: float, unit: str = "") -> int:
        native = physical * scale
        r = int(round(native))
        if abs(native - r) > 1e-9 * max(1.0, abs(native)):
            back = r / scale
            err = (back - physical) / physical * 100 if physical else 0.0
            self.items.append(f"{what}: {physical:g} -> {r} {unit} (= {back:.6g}, {err:+.3f} %)".rstrip())
        return r
