"""``mtcontrol demo`` end to end, on small budgets."""

import json

import numpy as np
import pytest

from mtcontrol.cli import main
from mtcontrol.cli.demo import report
from mtcontrol.demo import run_demo
from mtcontrol.results import FitResult
from mtcontrol.plants import PLANT_NAMES


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    summary = run_demo(out, order=3, seed=1, restarts=2, maxiter=30, open_loop_maxiter=60,
                       horizon=4.0, max_extra_order=0)
    return out, summary


def test_demo_writes_every_file(demo):
    out, summary = demo
    for name in ("impulse.png", "impulse_paper.png", "switching.png", "result.json",
                 "result_paper.json", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "impulse.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    result = FitResult.load(out / "result.json")
    assert result.method == "closed-loop" and result.N == 3
    assert result.info["objective"] == "closed-loop"
    saved = json.loads((out / "summary.json").read_text())
    assert saved["plants"] == list(PLANT_NAMES)
    assert saved["order_used"] == summary["order_used"]


def test_demo_rows_are_consistent(demo):
    out, summary = demo
    result = FitResult.load(out / "result.json")
    for fit_key in ("closed_loop_fit", "paper_fit"):
        rows = summary[fit_key]["rows"]
        assert [r["plant"] for r in rows] == list(PLANT_NAMES)
        for r in rows:
            assert r["stable"] == (r["abscissa"] < 0)
            assert r["peak_diff"] >= 0 and r["impulse_size"] > 0
            if r["stable"]:
                assert np.isfinite(r["loop_relative_error"])
            else:
                assert r["loop_relative_error"] == np.inf
    rows = summary["closed_loop_fit"]["rows"]
    np.testing.assert_allclose([r["abscissa"] for r in rows],
                               result.info["closed_loop_abscissa"], rtol=1e-9)
    np.testing.assert_allclose([r["h2_error"] for r in rows], result.task_costs)


def test_demo_report_says_when_a_loop_is_unstable(demo):
    _, summary = demo
    text = report(summary)
    unstable = [r for r in summary["paper_fit"]["rows"] if not r["stable"]]
    assert ("UNSTABLE" in text) == bool(unstable)
    for r in summary["closed_loop_fit"]["rows"] + summary["paper_fit"]["rows"]:
        assert r["plant"] in text
    if summary["switching"]["diverged_at"] is not None:
        assert "DIVERGES" in text


def test_demo_cli_rejects_bad_arguments(capsys, tmp_path):
    assert main(["demo", "--out", str(tmp_path), "--order", "0"]) == 2
    assert "--order must be a positive integer" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path), "--z-max", "-1"]) == 2
    assert "--z-max must be a positive number" in capsys.readouterr().err
