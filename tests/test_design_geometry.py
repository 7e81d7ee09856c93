"""codegen/geometry.py: the geometry section's validator, with positions."""
from __future__ import annotations

import pytest

from w2r.codegen import yamlsrc
from w2r.codegen.diag import Diagnostics
from w2r.codegen.geometry import Geometry, check

GOOD = """\
geometry:
  body_mm: {width: 60, height: 60}
  com_mm: {y: 4, z: 10}
  joint_mm: {y: 12, z: 18}
  resolution_deg: 15
  leg:
    tip: free
    keypoints:
      - [-95, 70]
      - [-40, 52]
      - [30, 36]
      - [105, 45]
"""


def run(text):
    diag = Diagnostics("g.yaml", text)
    doc = yamlsrc.load(text, diag)
    return check(doc["geometry"], diag), diag


def test_good_section_gives_frozen_geometry():
    g, diag = run(GOOD)
    assert not diag.errors
    assert isinstance(g, Geometry)
    assert (g.y_G, g.z_G, g.y_L, g.z_L) == (4, 10, 12, 18)
    assert g.phi_deg == (-95, -40, 30, 105) and g.r_mm == (70, 52, 36, 45)
    with pytest.raises(Exception):
        g.y_G = 1


@pytest.mark.parametrize("old,new,line,words", [
    ("z: 10}", "z: 40}", 3, "outside"),
    ("- [30, 36]", "- [-50, 36]", 11, "greater than"),
    ("- [30, 36]", "- [30, -1]", 11, "positive"),
    ("- [30, 36]", "- [30]", 11, "pair"),
    ("tip: free", "tip: round", 7, "tip"),
    ("width: 60", "width: 0", 2, "positive"),
    ("resolution_deg: 15", "resolution_deg: 0", 5, "resolution_deg"),
    ("resolution_deg: 15", "resolutoin_deg: 15", 5, "not a known key"),
    ("  com_mm: {y: 4, z: 10}\n", "", 2, "com_mm is missing"),
])
def test_errors_name_the_field_at_its_line(old, new, line, words):
    g, diag = run(GOOD.replace(old, new))
    assert g is None
    assert diag.errors, new
    err = diag.errors[0]
    assert err.pos[0] == line and words in err.message


def test_spline_below_zero_is_an_error():
    g, diag = run(GOOD.replace("- [-40, 52]", "- [-90, 3]").replace("- [30, 36]", "- [-20, 3]"))
    assert g is None and "r <= 0" in diag.errors[0].message


def test_joint_outside_the_body_is_a_warning_only():
    g, diag = run(GOOD.replace("joint_mm: {y: 12, z: 18}", "joint_mm: {y: 12, z: 40}"))
    assert g is not None and not diag.errors and "outside" in diag.warnings[0].message
