"""The figures a reviewer would accept: error axes from the errors (the sigma band clipped and
marked), manoeuvre bands, a panel that has nothing to grade says so, innovations per satellite
with the legend outside the data and the gate inside the axis, one quantity per aiding axis."""
import numpy as np
import pytest

from harness.outputs import plots


@pytest.fixture
def figures(monkeypatch):
    kept = []
    monkeypatch.setattr(plots, "save", lambda fig, path, dpi=90: kept.append(fig))
    return kept


def test_error_axes_follow_the_errors_and_a_wider_band_is_clipped_and_marked(figures):
    t = np.linspace(0, 100, 1001)
    err = np.zeros((t.size, 9))
    err[:, 0] = 0.5 * np.sin(t / 10)                # 0.5 m of error
    err[:, 6:] = np.nan                             # no attitude reference (a recorded log without one)
    sig = np.full((t.size, 9), 6.0)                 # a 3 sigma of 18 m
    plots.errors("x.png", t, err, sig, [(40, 60)], "t", phases=[("hold", 0, 30), ("turn", 30, 70)])
    fig = figures[0]
    ax = fig.axes[0]
    assert ax.get_ylim()[1] == pytest.approx(1.3 * 0.5, rel=0.01)          # not +/-18 m
    assert any("3σ clipped: reaches 18" in x.get_text() for x in ax.texts)
    assert {x.get_text() for x in ax.texts} >= {"hold", "turn"}             # the manoeuvres named above the top row
    for k in (6, 7, 8):
        assert any("no reference" in x.get_text() for x in fig.axes[k].texts)


def test_innovations_show_each_satellite_with_the_legend_outside_and_the_gate_inside(figures):
    rng = np.random.default_rng(1)
    t = np.repeat(np.arange(60.0), 7)
    prn = np.tile(np.arange(1.0, 8.0), 60)
    nis = rng.chisquare(1, t.size)
    plots.innovations("x.png", t, nis, 1, 10.83, [], "t", prn)
    fig = figures[0]
    ax = fig.axes[0]
    labels = [h.get_label() for h in ax.get_legend().legend_handles]
    assert sum(lab.startswith("PRN ") for lab in labels) == 7
    fig.canvas.draw()
    assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1      # outside, to the right
    assert ax.get_ylim()[1] > 10.83 * 2                                              # the gate is not on the edge


def test_each_aiding_axis_holds_one_quantity(figures):
    from harness.layout import BaroRow
    t = np.linspace(0, 10, 11)
    baro = np.zeros((t.size, BaroRow.N))
    baro[:, BaroRow.T] = t
    baro[:, BaroRow.ALT] = 927.0
    baro[:, BaroRow.TRUE_HEIGHT] = 1000.0
    plots.aiding("x.png", {"baro": baro}, None, [(300, 360)], "t")
    a0, a1 = figures[0].axes[:2]
    assert [line.get_label() for line in a0.lines] == ["pressure altitude"]        # not the height 73 m away
    assert a0.get_xlim()[1] <= 10.0 + 1e-9                                          # not stretched to an outage after the end
