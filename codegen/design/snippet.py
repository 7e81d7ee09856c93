"""Proposed rolling states as text: a table for people, YAML for gaits.roll."""
from __future__ import annotations


def _interval_guard(lo, hi):
    """Guard that holds for theta_G inside the region [lo, hi] (may wrap past 180)."""
    if lo < hi:
        return f"theta_G > {lo:g} and theta_G < {hi:g}"
    return f"(theta_G > {lo:g} or theta_G < {hi:g})"


def table(regions, resolution_deg):
    lines = [f"proposed rolling states (regions >= {2 * resolution_deg:g} deg, the sensor's +-{resolution_deg:g} deg):",
             "  state   theta_G from -> to (deg)   front   rear   mean r_GP (mm)"]
    for r in regions:
        lines.append(f"  {r.name:<6}  {r.start_deg:>6.0f} -> {r.end_deg:<6.0f}            {r.front_deg:>5.0f}  "
                     f"{r.rear_deg:>5.0f}   {r.mean_r_mm:>+7.1f}")
    lines.append("  thresholds: " + ", ".join(f"{a.name}->{b.name} at theta_G = {b.start_deg:g}"
                                              for a, b in zip(regions, regions[1:] + regions[:1])))
    return "\n".join(lines)


def yaml_snippet(regions, source, resolution_deg):
    """States S1..Sn with targets and the theta_G transition into the next one.

    Each entry guard holds over the whole next region (its far end is the
    region's end), so a state entered late still hands over, and the
    comparison is strict so the boundary itself belongs to the earlier state.
    Recovery transitions (rollback, stalls) are the user's: merge by hand.
    """
    out = [f"# w2r-design suggest {source}: rolling states from the moment-arm contour,",
           f"# regions no narrower than {2 * resolution_deg:g} deg (sensor resolution +-{resolution_deg:g} deg).",
           "# Targets and the theta_G transitions only: keep your recovery transitions.",
           "states:"]
    for a, b in zip(regions, regions[1:] + regions[:1]):
        # b covers theta from b.start (entered) down to b.end
        guard = _interval_guard(b.end_deg, b.start_deg)
        out += [f"  {a.name}:",
                f"    targets: {{front: {a.front_deg:g}, rear: {a.rear_deg:g}}}",
                "    transitions:",
                f"      - {{to: {b.name}, when: \"{guard}\"}}"]
    return "\n".join(out) + "\n"
