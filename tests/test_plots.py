"""Paper-style plots: what is drawn where, on log axes, saved as PNG."""

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from mtcontrol.paper.plots import BLUE, RED, box_plot, box_stats, mean_plot

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def lines_of_color(ax, color, linestyle=None):
    return [l for l in ax.lines if np.allclose(to_rgb(l.get_color()), color)
            and (linestyle is None or l.get_linestyle() == linestyle)]


def test_box_plot_draws_the_paper_boxes(tmp_path):
    rng = np.random.default_rng(0)
    groups = {N: np.exp(rng.normal(-N, 1.0, size=17)) for N in range(1, 5)}
    groups[4] = np.append(groups[4][:-1], 1e3)  # one clear outlier
    path = tmp_path / "sub" / "box.png"
    fig = box_plot(groups, xlabel="N", reference={1: (0.5, 0.1, 1.0), 9: (1.0, 1.0, 1.0)},
                   path=path)
    assert path.read_bytes()[:8] == PNG_MAGIC
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    medians = [l for l in lines_of_color(ax, RED) if l.get_marker() in ("None", "", None)]
    assert len(medians) == 4
    for line, N in zip(medians, range(1, 5)):
        s = box_stats(groups[N])
        assert np.allclose(line.get_ydata(), s["med"])
        assert np.allclose(np.mean(line.get_xdata()), N)
    boxes = lines_of_color(ax, BLUE)
    assert len(boxes) == 4
    for box, N in zip(boxes, range(1, 5)):
        s = box_stats(groups[N])
        assert np.isclose(min(box.get_ydata()), s["q1"])
        assert np.isclose(max(box.get_ydata()), s["q3"])
    whiskers = lines_of_color(ax, (0, 0, 0), "--")
    ends = sorted(np.round(np.concatenate([w.get_ydata() for w in whiskers]), 12))
    s4 = box_stats(groups[4])
    assert np.round(s4["whishi"], 12) in ends and 1e3 not in ends
    fliers = [l for l in ax.lines if l.get_marker() == "+"]
    assert 1e3 in np.concatenate([f.get_ydata() for f in fliers])
    # The paper's median where the paper has one (x = 1), none at x = 9 (no box there).
    ref = [l for l in ax.lines if l.get_marker() == "D"]
    assert len(ref) == 1 and list(ref[0].get_ydata()) == [0.5]


def test_box_plot_refuses_what_a_log_axis_cannot_show():
    with pytest.raises(ValueError, match="group 2 has a value <= 0"):
        box_plot({1: [1.0], 2: [0.0, 1.0]}, xlabel="N")
    with pytest.raises(ValueError, match="at least one group"):
        box_plot({}, xlabel="N")


def test_mean_plot_draws_cost_below_bound(tmp_path):
    M = [3, 4, 5]
    cost, bound = [0.5, 5.0, 50.0], [500.0, 900.0, 2000.0]
    path = tmp_path / "fig5.png"
    fig = mean_plot(M, cost, bound, reference={3: (0.77, 582.0), 4: (8.4, 868.0)}, path=path)
    assert path.read_bytes()[:8] == PNG_MAGIC
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    (ours_cost,) = lines_of_color(ax, RED, "-")
    (ours_bound,) = lines_of_color(ax, BLUE, "-")
    assert list(ours_cost.get_ydata()) == cost and list(ours_bound.get_ydata()) == bound
    (paper_cost,) = lines_of_color(ax, RED, "--")
    assert list(paper_cost.get_xdata()) == [3, 4] and list(paper_cost.get_ydata()) == [0.77, 8.4]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "upper bound of Theorem 3" in labels and "cost neural controller" in labels


def test_mean_plot_checks_shapes():
    with pytest.raises(ValueError, match="one length"):
        mean_plot([3, 4], [1.0], [2.0, 3.0])
