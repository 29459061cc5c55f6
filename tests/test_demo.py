"""``mtcontrol demo`` end to end, at its default budget and seed (one run, shared)."""

import json

import control
import numpy as np
import pytest
import scipy.integrate

from mtcontrol.cli.app import main
from mtcontrol.cli.demo import report
from mtcontrol.fitting.closed_loop import fit_closed_loop
from mtcontrol.fitting.results import FitResult
from mtcontrol.nonlinear.switching import DEFAULT_MECHANISM
from mtcontrol.paper.demo import FILES, run_demo
from mtcontrol.paper.plants import PLANT_NAMES, benchmark_controllers, benchmark_plants


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """One run of the demo at its default budget and seed (about 15-25 s), shared by
    every test of this module that needs it."""
    out = tmp_path_factory.mktemp("demo")
    # A user's own files in the folder: the demo neither lists nor touches them.
    (out / "notes.json").write_text('{"mine": true}')
    (out / "photo.png").write_bytes(b"not the demo's")
    return out, run_demo(out)


#: What the closed-loop fit guarantees on the Fig. 2 plants at N = 3, for every seed
#: (benchmarks/demo_seeds.py, benchmarks/closed_loop_quality.py measure seeds 0-9): every
#: loop stable, each within 2% of its desired loop in squared relative H2 distance, and
#: their sum within 3%.
LOOP_BAR, SUM_BAR = 0.02, 0.03


def assert_demo_bars(errors):
    assert max(errors) <= LOOP_BAR and sum(errors) <= SUM_BAR, errors


@pytest.mark.slow
def test_default_demo_stabilizes_every_loop_at_order_3(demo):
    _, summary = demo
    closed = summary["closed_loop_fit"]
    assert closed["stable"] is True
    assert summary["order_used"] == 3 and summary["attempts"][0]["N"] == 3
    for r in closed["rows"]:
        assert r["abscissa"] < 0, r["plant"]
    assert_demo_bars([r["loop_relative_error"] for r in closed["rows"]])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_the_closed_loop_fit_meets_the_bars_on_other_seeds(seed):
    # Not one optimum: what the fit guarantees holds on other seeds too, recomputed from
    # the result with python-control alone (feedback loops, system_norm).
    plants = benchmark_plants()
    names = list(PLANT_NAMES)
    K = benchmark_controllers(plants)
    P, T = [plants[n] for n in names], [K[n] for n in names]
    r = fit_closed_loop(T, P, 3, seed=seed, z_max=5.0)
    errors = []
    for p, t, lin in zip(P, r.targets, r.linearized()):
        desired = control.feedback(p, control.ss(t.A, t.B, t.C, 0), sign=1)
        neural = control.feedback(p, lin, sign=1)
        assert np.linalg.eigvals(neural.A).real.max() < 0
        errors.append(float(control.system_norm(desired - neural, 2) ** 2
                            / control.system_norm(desired, 2) ** 2))
    assert_demo_bars(errors)
    np.testing.assert_allclose(errors, r.info["closed_loop_relative_errors"], rtol=1e-6)


@pytest.mark.slow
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


@pytest.mark.slow
def test_demo_lists_only_the_files_it_wrote(demo):
    out, summary = demo
    assert summary["files"] == sorted(FILES)
    assert json.loads((out / "summary.json").read_text())["files"] == sorted(FILES)
    assert f"Wrote {', '.join(sorted(FILES))} to {out}" in report(summary)
    assert (out / "notes.json").read_text() == '{"mine": true}'
    assert (out / "photo.png").read_bytes() == b"not the demo's"


@pytest.mark.slow
def test_demo_rows_are_consistent(demo):
    out, summary = demo
    result = FitResult.load(out / "result.json")
    plants = benchmark_plants()
    T = np.linspace(0.0, summary["horizon"], int(round(100 * summary["horizon"])) + 1)
    for fit_key, file in (("closed_loop_fit", "result.json"), ("paper_fit", "result_paper.json")):
        rows = summary[fit_key]["rows"]
        saved = FitResult.load(out / file)
        assert [r["plant"] for r in rows] == list(PLANT_NAMES)
        for r, t, lin in zip(rows, saved.targets, saved.linearized()):
            # Rebuild both loops with python-control: the neural loop's largest pole
            # real part decides stability, and the impulse responses' peak difference
            # is the table's peak_diff.
            P = plants[r["plant"]]
            desired = control.feedback(P, control.ss(t.A, t.B, t.C, 0), sign=1)
            neural = control.feedback(P, lin, sign=1)
            alpha = np.linalg.eigvals(neural.A).real.max()
            assert r["abscissa"] == pytest.approx(alpha, rel=1e-8, abs=1e-10)
            assert r["stable"] == (alpha < 0)
            y_d = np.ravel(control.impulse_response(desired, T).outputs)
            y_l = np.ravel(control.impulse_response(neural, T).outputs)
            assert r["peak_desired"] == pytest.approx(np.max(np.abs(y_d)), rel=1e-6)
            assert r["peak_diff"] == pytest.approx(np.max(np.abs(y_d - y_l)), rel=1e-5,
                                                   abs=1e-8 * r["peak_desired"])
            assert r["impulse_size"] > 0
            if r["stable"]:
                assert np.isfinite(r["loop_relative_error"])
            else:
                assert r["loop_relative_error"] == np.inf
    rows = summary["closed_loop_fit"]["rows"]
    np.testing.assert_allclose([r["abscissa"] for r in rows],
                               result.info["closed_loop_abscissa"], rtol=1e-9)
    np.testing.assert_allclose([r["h2_error"] for r in rows], result.task_costs)


@pytest.mark.slow
def test_demo_report_says_when_a_loop_is_unstable(demo):
    _, summary = demo
    text = report(summary)
    unstable = [r for r in summary["paper_fit"]["rows"] if not r["stable"]]
    assert ("UNSTABLE" in text) == bool(unstable)
    for r in summary["closed_loop_fit"]["rows"] + summary["paper_fit"]["rows"]:
        assert r["plant"] in text
    for mechanism, f in summary["switching"]["mechanisms"].items():
        assert f"  {mechanism}: " in text
        assert (f["diverged_at"] is not None) == (f"{mechanism}: DIVERGES" in text)


@pytest.mark.slow
def test_default_fit_covers_the_requested_output(demo):
    # The default realization: every loop stays within 1% of its linearization for an
    # impulse whose desired loop output peaks at 0.05 rad (mtcontrol.linear_range).
    _, summary = demo
    assert summary["output"] == 0.05
    for r in summary["closed_loop_fit"]["rows"]:
        assert r["linear_range_impulse"] >= 0.05 / r["peak_desired"], r["plant"]


def _independent_impulse(W, B, C, d, x_eq, plant, size, T):
    """The nonlinear loop's plant output for an impulse ``size``, integrated here from
    the saved matrices alone: the equilibrium refined by Newton on x = softplus(W x + d),
    then x_p' = A x_p + B_p C dx, dx' = -dx + softplus(z + W dx) - softplus(z) + B C_p x_p
    with z = W x_eq + d (the deviation dx = x - x_eq, so that the large readout C does
    not see the rounding of x_eq; the softplus increment as
    log1p(sigmoid(z) expm1(W dx)), free of cancellation)."""
    x = np.array(x_eq, dtype=float)
    for _ in range(20):
        u = W @ x + d
        sig = 1.0 / (1.0 + np.exp(-u))
        x = x - np.linalg.solve(np.eye(len(x)) - sig[:, None] * W, x - np.logaddexp(0.0, u))
    z = W @ x + d
    sig_z = 1.0 / (1.0 + np.exp(-z))
    A_p, B_p, C_p = (np.asarray(M, dtype=float) for M in (plant.A, plant.B, plant.C))
    n_p = A_p.shape[0]

    def rhs(t, s):
        xp, dx = s[:n_p], s[n_p:]
        return np.concatenate([A_p @ xp + B_p @ (C @ dx),
                               -dx + np.log1p(sig_z * np.expm1(W @ dx)) + B @ (C_p @ xp)])

    def jac(t, s):
        sig = 1.0 / (1.0 + np.exp(-(z + W @ s[n_p:])))
        return np.block([[A_p, B_p @ C], [B @ C_p, -np.eye(len(x)) + sig[:, None] * W]])

    s0 = np.concatenate([size * B_p[:, 0], np.zeros(len(x))])
    # Per-component absolute tolerances from the size of B and of the impulse.
    atol = np.concatenate([np.full(n_p, 1e-10 * size * np.abs(B_p).max()),
                           np.full(len(x), 1e-10 * size * np.abs(B_p).max()
                                   * np.abs(B).max())])
    sol = scipy.integrate.solve_ivp(rhs, (T[0], T[-1]), s0, method="Radau", t_eval=T,
                                    rtol=1e-9, atol=atol, jac=jac)
    assert sol.success
    return (C_p @ sol.y[:n_p])[0], 1.0 / (1.0 + np.exp(-z))


@pytest.mark.slow
def test_saved_default_fit_is_linear_at_005_rad_independently(demo):
    out, summary = demo
    data = json.loads((out / "result.json").read_text())
    W, B, C = (np.array(data[k], dtype=float) for k in "WBC")
    T = np.linspace(0.0, 10.0, 1001)
    for i, (p, name) in enumerate(zip(data["info"]["plants"], PLANT_NAMES)):
        P = control.ss(p["A"], p["B"], p["C"], 0)
        t = data["targets"][i]
        desired = control.feedback(P, control.ss(t["A"], t["B"], t["C"], 0), sign=1)
        size = 0.05 / np.max(np.abs(np.ravel(control.impulse_response(desired, T).outputs)))
        y_n, D = _independent_impulse(W, B, C, np.array(data["bias"][i]), data["x_eq"][i],
                                      P, size, T)
        lin = control.ss(-np.eye(len(D)) + D[:, None] * W, B, C, 0)
        y_l = size * np.ravel(control.impulse_response(control.feedback(P, lin, sign=1),
                                                       T).outputs)
        assert np.max(np.abs(y_n - y_l)) <= 0.01 * np.max(np.abs(y_l)), name


@pytest.mark.slow
def test_default_switching_mechanism_tracks_the_desired_switched_loop(demo):
    _, summary = demo
    sw = summary["switching"]
    assert sw["sequence"] == ["pendulum", "bicycle", "pendulum_friction"]
    assert sw["peak_output_desired"] == pytest.approx(0.05, rel=1e-3)
    f = sw["mechanisms"][DEFAULT_MECHANISM]
    assert f["diverged_at"] is None and f["unsafe"] == []
    assert max(f["error"]) <= 0.10            # from 1 s after each switch, per segment peak
    assert f["peak_ratio"] <= 3.0
    # The bare bias switch is flagged before the run.
    assert sw["mechanisms"]["bias"]["unsafe"]


def test_demo_cli_rejects_bad_arguments(capsys, tmp_path):
    assert main(["demo", "--out", str(tmp_path), "--order", "0"]) == 2
    assert "--order must be a positive integer" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path), "--z-max", "-1"]) == 2
    assert "--z-max must be a positive number" in capsys.readouterr().err
