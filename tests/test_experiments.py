"""The paper's protocols: grids, seeds, target sets, statistics and the printed tables."""

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mtcontrol._defaults import DEFAULT_METHOD
from mtcontrol.cli.app import main
from mtcontrol.model.targets import random_targets
from mtcontrol.paper.experiments import (
    FIGURES,
    PAPER,
    PROTOCOLS,
    box_summary,
    expand_figures,
    figure_tasks,
    fit_seed,
    mean_summary,
    protocol_tasks,
    rows_for,
    set_seed,
)
from mtcontrol.paper.plots import box_stats


def test_the_paper_grids():
    fig3 = protocol_tasks("fig3")
    assert len(fig3) == 17 * 8
    assert {t.M for t in fig3} == {5} and {t.N for t in fig3} == set(range(1, 9))
    fig4 = protocol_tasks("fig4")
    assert len(fig4) == 100 * 8
    assert {t.N for t in fig4} == {4} and {t.M for t in fig4} == set(range(3, 11))
    assert {t.set_index for t in fig4} == set(range(100))
    assert all(t.bound and t.n == 2 and t.method == DEFAULT_METHOD for t in fig3 + fig4)


def test_fig5_uses_the_fits_of_fig4_and_all_has_no_duplicates():
    assert figure_tasks(["fig5"]) == figure_tasks(["fig4"]) == figure_tasks(["fig4", "fig5"])
    everything = figure_tasks("all")
    assert len(everything) == len({t.key for t in everything}) == 17 * 8 + 100 * 8
    assert expand_figures("all") == list(FIGURES)


def test_quick_is_the_first_sets_of_the_full_protocol():
    for name, protocol in PROTOCOLS.items():
        quick = protocol_tasks(name, quick=True)
        assert {t.set_index for t in quick} == set(range(protocol.quick_sets))
        full = protocol_tasks(name)
        assert quick == full[: len(quick)]


def test_sets_sizes_and_orders_reshape_the_grid_without_changing_seeds():
    tasks = protocol_tasks("fig4", sets=120, sizes=[3, 12])
    assert len(tasks) == 240 and {t.M for t in tasks} == {3, 12}
    full = {(t.set_index, t.M): t for t in protocol_tasks("fig4")}
    for t in tasks:
        if (t.set_index, t.M) in full:
            assert t == full[(t.set_index, t.M)]
    # fig3's M and fig4's N are the paper's: the options reshape the other axis only.
    tasks = figure_tasks("all", sets=1, orders=[2], sizes=[3])
    assert {(t.experiment, t.M, t.N) for t in tasks} == {("fig3", 5, 2), ("fig4", 3, 4)}


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 500))
def test_seeds_are_deterministic_and_distinct_across_sets_and_protocols(seed, s):
    p3, p4 = PROTOCOLS["fig3"], PROTOCOLS["fig4"]
    assert set_seed(seed, p3, s) == set_seed(seed, p3, s)
    seeds = {set_seed(seed, p3, s), set_seed(seed, p3, s + 1), set_seed(seed, p4, s),
             set_seed(seed + 1, p3, s)}
    assert len(seeds) == 4
    fits = {fit_seed(seed, p4, s, M, 4) for M in range(3, 11)}
    assert len(fits) == 8


def test_each_fig4_set_is_the_first_M_of_ten_targets():
    tasks = protocol_tasks("fig4", sets=2)
    for s in range(2):
        ten = random_targets(10, seed=tasks[8 * s].set_seed)
        for t in tasks[8 * s: 8 * s + 8]:
            assert t.set_index == s
            got = t.targets()
            assert len(got) == t.M
            for a, b in zip(got, ten[: t.M]):
                np.testing.assert_array_equal(a.A, b.A)
                np.testing.assert_array_equal(a.B, b.B)
                np.testing.assert_array_equal(a.C, b.C)


def test_the_paper_numbers_match_the_spec():
    # The paper's figure values, rounded to three digits.
    spec3 = {1: (451, 36.1, 983), 4: (0.291, 0.177, 1.12), 8: (0.00457, 0.00426, 0.0107)}
    spec4 = {3: (0.0153, 0.00539, 0.146), 10: (27.0, 2.79, 192)}
    spec5 = {3: (0.770, 582), 10: (236, 179100)}
    for figure, spec in (("fig3", spec3), ("fig4", spec4), ("fig5", spec5)):
        for x, values in spec.items():
            np.testing.assert_allclose(PAPER[figure][x], values, rtol=6e-3)
    assert sorted(PAPER["fig3"]) == list(range(1, 9))
    assert sorted(PAPER["fig4"]) == sorted(PAPER["fig5"]) == list(range(3, 11))
    for med, q1, q3 in [*PAPER["fig3"].values(), *PAPER["fig4"].values()]:
        assert q1 <= med <= q3
    assert all(bound > cost for cost, bound in PAPER["fig5"].values())


def test_box_stats_follow_matlab():
    # MATLAB prctile: the k-th sorted value sits at percentile 100 (k - 0.5) / n.
    s = box_stats([4.0, 1.0, 3.0, 2.0])
    assert (s["q1"], s["med"], s["q3"]) == (1.5, 2.5, 3.5)
    assert (s["whislo"], s["whishi"]) == (1.0, 4.0) and s["fliers"].size == 0
    # 100 is beyond q3 + 1.5 IQR = 67.375: an outlier.
    s = box_stats([1.0, 2.0, 3.0, 4.0, 100.0])
    # Positions 1.75, 3 and 4.25: 1 + 0.75 (2 - 1), 3, 4 + 0.25 (100 - 4).
    assert (s["q1"], s["med"], s["q3"]) == (1.75, 3.0, 28.0)
    # 4 is the largest inlier but lies inside the box: the whisker ends at q3.
    assert s["whishi"] == 28.0 and s["whislo"] == 1.0 and list(s["fliers"]) == [100.0]
    with pytest.raises(ValueError, match="at least one value"):
        box_stats([])
    with pytest.raises(ValueError, match="finite"):
        box_stats([1.0, np.inf])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(1e-6, 1e6), min_size=1, max_size=40))
def test_box_stats_invariants(values):
    s = box_stats(values)
    assert min(values) <= s["whislo"] <= s["q1"] <= s["med"] <= s["q3"] <= s["whishi"]
    assert s["whishi"] <= max(values)
    inside = [v for v in values if s["whislo"] <= v <= s["whishi"]]
    assert len(inside) + s["fliers"].size == len(values) == s["count"]


def fake_rows(experiment, by, groups, bound=None):
    rows = []
    for x, costs in groups.items():
        for s, c in enumerate(costs):
            rows.append({"experiment": experiment, "set_index": s, "M": x if by == "M" else 5,
                         "N": x if by == "N" else 4, "cost": c, "success": s % 2 == 0,
                         "bound": None if bound is None else bound * c})
    return rows


def test_box_summary_groups_by_the_figure_axis():
    rows = fake_rows("fig3", "N", {1: [10.0, 20.0, 30.0], 2: [1.0, 2.0, 3.0]})
    rows += fake_rows("fig4", "M", {3: [5.0]})  # another protocol: not in fig3's table
    summary = box_summary(rows, "fig3")
    assert [s["x"] for s in summary] == [1, 2]
    assert summary[0]["stats"]["med"] == 20.0 and summary[1]["stats"]["med"] == 2.0
    assert summary[0]["sets"] == 3 and summary[0]["success"] == pytest.approx(2 / 3)
    assert summary[0]["paper"] == PAPER["fig3"][1]
    assert box_summary(rows, "fig4")[0]["paper"] == PAPER["fig4"][3]


def test_mean_summary_is_the_mean_over_sets_and_counts_the_bound():
    rows = fake_rows("fig4", "M", {3: [1.0, 3.0], 4: [2.0, 6.0]}, bound=10.0)
    rows[1]["bound"] = 0.5  # one set whose bound is below its cost
    summary = mean_summary(rows)
    assert [(s["M"], s["cost"]) for s in summary] == [(3, 2.0), (4, 4.0)]
    assert summary[0]["bound"] == pytest.approx((10.0 + 0.5) / 2)
    assert [s["bound_above"] for s in summary] == [1, 2]
    rows[0]["bound"] = None
    with pytest.raises(ValueError, match="needs the Theorem 3 bound"):
        mean_summary(rows)


def test_rows_for_finds_each_task_and_names_a_missing_one():
    tasks = protocol_tasks("fig3", sets=1, orders=[1, 2], bound=False)
    rows = [dict({f: getattr(t, f) for f in ("experiment", "set_index", "M", "N", "method",
                                              "set_seed", "n", "seed", "restarts", "maxiter")},
                 bound=None, cost=float(t.N)) for t in tasks]
    assert [r["cost"] for r in rows_for(rows[::-1], tasks)] == [1.0, 2.0]
    with pytest.raises(ValueError, match="no row for 1 task"):
        rows_for(rows[:1], tasks)


def test_bad_protocol_options_are_refused():
    with pytest.raises(ValueError, match="unknown protocol"):
        protocol_tasks("fig6")
    with pytest.raises(ValueError, match="unknown figure"):
        figure_tasks(["fig2"])
    with pytest.raises(ValueError, match="sets must hold positive integers"):
        protocol_tasks("fig3", sets=0)
    with pytest.raises(ValueError, match="orders has repeated values"):
        protocol_tasks("fig3", orders=[1, 1])
    with pytest.raises(ValueError, match="seed must be a nonnegative integer"):
        protocol_tasks("fig3", seed=-1)


def test_reproduce_command_prints_the_tables_beside_the_paper(tmp_path, capsys):
    out = tmp_path / "r"
    code = main(["reproduce", "fig4", "--sets", "2", "--sizes", "3", "4", "--restarts", "1",
                 "--maxiter", "30", "--workers", "0", "--no-progress", "--no-bound",
                 "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert "Fig. 4" in text and "paper median" in text
    line = next(l for l in text.splitlines() if re.match(r"\s*3\s+2\s", l))
    assert "0.0153" in line and "[0.00539, 0.146]" in line
    assert (out / "fig4.png").stat().st_size > 0
    assert (out / "results.csv").exists() and (out / "results.jsonl").exists()


def test_reproduce_refuses_fig5_without_the_bound(tmp_path, capsys):
    assert main(["reproduce", "fig5", "--no-bound", "--out", str(tmp_path)]) == 2
    assert "fig5 plots the Theorem 3 bound" in capsys.readouterr().err
    assert not (tmp_path / "results.jsonl").exists()


def test_the_fig5_table_and_plot_with_the_bound(tmp_path, capsys):
    pytest.importorskip("mtcontrol.bounds")
    out = tmp_path / "r"
    assert main(["reproduce", "fig5", "--sets", "2", "--sizes", "3", "4", "--restarts", "1",
                 "--maxiter", "30", "--workers", "0", "--no-progress", "--out",
                 str(out)]) == 0
    text = capsys.readouterr().out
    assert "Fig. 5" in text and "mean bound" in text and "2/2" in text
    assert (out / "fig5.png").stat().st_size > 0
