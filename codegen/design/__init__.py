"""Leg-shape analysis of the paper's Section II and III.A (w2r-design).

r_GP (eq. 1), J1 (eq. 2), J2 (eq. 3) and the idealized leg trajectory for
one geometry; its discretisation into event-driven rolling states; a check
of the spec's own rolling thresholds; Algorithm 1 and a brute-force search.
numpy only; matplotlib is needed for the figures alone.
"""
from __future__ import annotations


def geometry_from_spec(path):
    """The validated Geometry of a gait.yaml (w2r.codegen.geometry.Geometry).

    Raises w2r.codegen.design.spec.UserError with a one-sentence message.
    """
    from .spec import load
    return load(path).geometry


__all__ = ["geometry_from_spec"]
