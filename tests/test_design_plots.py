"""The design figures read right: J1 in mm rad everywhere, a contour whose
diverging colormap is centred on r_GP = 0 with round ticks, and a Pareto
legend that covers no design."""
import os
import subprocess
import sys

import numpy as np
import pytest

from w2r.codegen.design import plots, search

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "gait.yaml")


@pytest.mark.parametrize("lim", [0.7, 13.2, 41.0, 250.0])
def test_contour_levels_centred_on_zero_with_round_ticks(lim):
    levels, ticks = plots.zero_centred_levels(lim)
    assert levels[0] == -levels[-1] and levels[-1] >= lim
    assert 0.0 in levels               # white of the diverging map sits at r_GP = 0
    step = ticks[1] - ticks[0]
    mant = step / 10 ** np.floor(np.log10(step))
    assert any(abs(mant - m) < 1e-9 for m in (1, 2, 2.5, 5))
    assert np.allclose(ticks / step, np.round(ticks / step))


def test_contour_uses_a_diverging_map():
    from matplotlib import colormaps
    cmap = colormaps[plots.CONTOUR_CMAP]
    lo, mid, hi = cmap(0.0), cmap(0.5), cmap(1.0)
    assert min(mid[:3]) > 0.9            # near white at zero
    assert lo[2] > lo[0] and hi[0] > hi[2]   # blue below, red above


@pytest.mark.slow
def test_pareto_in_mm_rad_and_legend_covers_no_point(tmp_path):
    legs, table = search.run(300, 1)
    front = search.pareto_front(table["J1_mm_rad"], table["J2_rad"])
    r = table["r_max_mm"]
    bins = np.arange(np.floor(r.min() / 20) * 20, r.max() + 20, 20)
    fig = plots.pareto(str(tmp_path / "p.png"), table, front, bins, keep=True)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "J1: cumulative moment arm (mm rad)"
    lo, hi = ax.get_ylim()
    assert lo <= table["J1_mm_rad"].min() and hi >= table["J1_mm_rad"].max()
    fig.canvas.draw()
    box = ax.get_legend().get_window_extent()
    pts = ax.transData.transform(np.column_stack([table["J2_rad"], table["J1_mm_rad"]]))
    inside = (pts[:, 0] >= box.x0) & (pts[:, 0] <= box.x1) & (pts[:, 1] >= box.y0) & (pts[:, 1] <= box.y1)
    assert not inside.any()
    import matplotlib.pyplot as plt
    plt.close(fig)


@pytest.mark.slow
def test_search_cli_prints_mm_rad(tmp_path):
    r = subprocess.run([sys.executable, "-m", "w2r.codegen.design.cli", "search", "-n", "100", "-o",
                        str(tmp_path / "d.csv"), "--plot", str(tmp_path / "p.png")], capture_output=True, text=True,
                       timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "J1 mm rad" in r.stdout and "cm" not in r.stdout
    # the default --spec is ./gait.yaml: its own design is the star
    assert "gait.yaml's own design (the star on the plot): J2 " in r.stdout, r.stdout


def _analysis():
    from w2r.codegen.design.analysis import analyse
    from w2r.codegen.design.spec import load
    spec = load(SPEC)
    return analyse(spec.geometry, spec.front_range, spec.rear_range)


@pytest.mark.slow
def test_contour_state_labels_lie_whole_inside_their_panels(tmp_path):
    """The suggested states' labels at the ends of a leg's travel (S2, S3
    at 45 deg, S1 and S2 at -10 deg in the paper's robot) used to sit on
    the frame, half cut, and one under the legend."""
    import matplotlib.pyplot as plt
    a = _analysis()
    fig, _ = plots.contour(str(tmp_path / "c.png"), a, keep=True)
    try:
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        legend = fig.legends[0].get_window_extent(r)
        panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"][:2]
        at_edge = 0
        for ax in panels:
            box = ax.get_window_extent(r)
            labels = [t for t in ax.texts if t.get_gid() == "state-label"]
            assert {t.get_text() for t in labels} == {reg.name for reg in a.regions}
            lo, hi = sorted(ax.get_ylim())
            for t in labels:
                tb = t.get_window_extent(r)
                assert box.x0 + 1 < tb.x0 and tb.x1 < box.x1 - 1 and box.y0 + 1 < tb.y0 and tb.y1 < box.y1 - 1, \
                    (t.get_text(), tb, box)
                assert not tb.overlaps(legend), t.get_text()
                at_edge += t.xy[1] in (lo, hi)
        assert at_edge >= 3      # the case that was cut: targets at the end of the travel
    finally:
        plt.close(fig)


@pytest.mark.slow
def test_pareto_marks_the_specs_own_design(tmp_path):
    from w2r.codegen.design.spec import load
    legs, table = search.run(300, 1)
    front = search.pareto_front(table["J1_mm_rad"], table["J2_rad"])
    r = table["r_max_mm"]
    bins = np.arange(np.floor(r.min() / 20) * 20, r.max() + 20, 20)
    j1, j2 = search.spec_design(load(SPEC).geometry)
    fig = plots.pareto(str(tmp_path / "p.png"), table, front, bins, keep=True, spec_design=("gait.yaml", j1, j2))
    try:
        ax = fig.axes[0]
        star = [c for c in ax.collections if c.get_gid() == "spec-design"]
        assert len(star) == 1 and np.allclose(star[0].get_offsets(), [[j2, j1]])
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        assert x0 < j2 < x1 and y0 < j1 < y1
        assert any(t.get_text().startswith("gait.yaml's design") for t in ax.get_legend().get_texts())
        # on the searched designs' scale: the same J1 evaluator, the paper's leg among Algorithm 1's
        assert table["J1_mm_rad"].min() < j1 < 0
    finally:
        import matplotlib.pyplot as plt
        plt.close(fig)
