"""Independent numerical checks of the paper's Theorems 3 and 5.

Nothing here goes through the package's bound code: balancing, the H-infinity norm, the
H2 norms, the exact optima and the L1 errors are computed from scratch with numpy and
scipy (the package is used only to draw the seeded random target sets).  Run from the
repository root:

    python benchmarks/paper_checks.py            # about 1-2 minutes on 2 cores
    python benchmarks/paper_checks.py --quick    # fewer random sets

Each finding printed here is documented in docs/notes.rst and pinned in
tests/test_bounds.py.
"""

from __future__ import annotations

import argparse
import builtins
import math
import textwrap

import control
import numpy as np
import scipy.linalg
from scipy.optimize import minimize_scalar

from mtcontrol import random_targets


def print(*parts):
    """Print wrapped to 80 columns (the documentation quotes it), continuation lines
    indented under the first."""
    text = " ".join(str(p) for p in parts)
    for line in text.split("\n"):
        indent = " " * (len(line) - len(line.lstrip()))
        builtins.print(textwrap.fill(line, 80, subsequent_indent=indent + "  ",
                                     break_on_hyphens=False)
                       if line.strip() else "")


def mats(t):
    s = control.ss(t)
    return np.asarray(s.A, float), np.asarray(s.B, float), np.asarray(s.C, float)


def h2sq(A, B, C):
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return float(np.trace(C @ P @ C.T))


def hinf(A, B, C, tol=1e-10):
    """||C (sI - A)^-1 B||_inf by Hamiltonian bisection (D = 0)."""
    w = np.concatenate([[0.0], np.logspace(-4, 4, 400)])
    lo = max(np.linalg.norm(C @ np.linalg.solve(1j * x * np.eye(len(A)) - A, B), 2) for x in w)
    if lo == 0:
        return 0.0
    hi = 2 * lo

    def imaginary_eig(g):
        H = np.block([[A, B @ B.T / g], [-C.T @ C / g, -A.T]])
        ev = np.linalg.eigvals(H)
        return np.any(np.abs(ev.real) < 1e-8 * max(1.0, np.abs(ev).max()))

    while imaginary_eig(hi):
        hi *= 2
    while hi - lo > tol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if imaginary_eig(mid) else (lo, mid)
    return hi


def balance(A, B, C, rtol=1e-10):
    """Square-root balanced minimal realization: (A, B, C, hsv)."""
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    Q = scipy.linalg.solve_continuous_lyapunov(A.T, -C.T @ C)
    wP, VP = np.linalg.eigh((P + P.T) / 2)
    wQ, VQ = np.linalg.eigh((Q + Q.T) / 2)
    Lp = VP * np.sqrt(np.clip(wP, 0, None))
    Lq = VQ * np.sqrt(np.clip(wQ, 0, None))
    U, s, Vt = np.linalg.svd(Lq.T @ Lp)
    R = int(np.sum(s > rtol * s[0]))
    S = s[:R] ** -0.5
    T = Lp @ Vt[:R].T * S          # n x R
    Ti = (S[:, None] * U[:, :R].T) @ Lq.T  # R x n
    return Ti @ A @ T, Ti @ B, C @ T, s[:R]


def theorem3_parts(targets, N):
    """Printed bound, the transposed reading, the exact BT error, the trivial bound."""
    ms = [mats(t) for t in targets]
    M, p = len(ms), ms[0][2].shape[0]
    A = scipy.linalg.block_diag(*[m[0] for m in ms])
    B = np.vstack([m[1] for m in ms])
    C = scipy.linalg.block_diag(*[m[2] for m in ms])
    Ab, Bb, Cb, sig = balance(A, B, C)
    R = len(sig)
    trivial = sum(h2sq(*m) for m in ms)
    if R <= N:
        return None
    A11, A12, A21 = Ab[:N, :N], Ab[:N, N:], Ab[N:, :N]
    B1, B2, C1 = Bb[:N], Bb[N:], Cb[:, :N]
    S2 = np.diag(sig[N:])
    Baux = np.vstack([np.zeros((N, N)), S2 @ A21])
    Caux = np.hstack([np.zeros((N, N)), A12 @ S2])
    first = float(np.trace(B2.T @ S2 @ B2))
    jb2 = first + 2 * N * hinf(Ab, Baux, Caux)
    jb2_t = first + 2 * N * hinf(Ab.T, Baux, Caux)
    Cavg = C1.reshape(M, p, N).mean(axis=0)
    dC = np.linalg.norm(C1 - np.tile(Cavg, (M, 1)))
    printed = (math.sqrt(max(jb2, 0)) + math.sqrt(sig[0]) * dC) ** 2
    transposed = (math.sqrt(max(jb2_t, 0)) + math.sqrt(sig[0]) * dC) ** 2
    # Exact BT error and the identity tr(B2^T S2 B2) + 2 tr(C_aux E), A^T E + E A11 = B_aux.
    Ae = scipy.linalg.block_diag(Ab, A11)
    bt = h2sq(Ae, np.vstack([Bb, B1]), np.hstack([Cb, -C1]))
    E = scipy.linalg.solve_sylvester(Ab.T, A11, Baux)
    identity = first + 2 * float(np.trace(Caux @ E))
    return dict(printed=printed, transposed=transposed, bt=bt, identity=identity,
                trivial=trivial, dC=dC, A11=A11, B1=B1, Cavg=Cavg)


def optimum_M1_N1(target):
    """min over a < 0, B, C of ||G - C B / (s - a)||_H2^2 (N = 1, M = 1), exactly.

    For a fixed pole a the cross term is <G, K/(s-a)> = tr(G(-a)^T K) and the norm of the
    model is ||K||_F^2 / (-2a), K = C B of rank one: the best K is -2a times the best
    rank-one part of G(-a), leaving ||G||^2 + 2a sigma_max(G(-a))^2, minimized over a.
    """
    A, B, C = mats(target)
    g2 = h2sq(A, B, C)

    def f(u):
        a = -math.exp(u)
        G = C @ np.linalg.solve(-a * np.eye(len(A)) - A, B)
        return g2 + 2 * a * np.linalg.norm(G, 2) ** 2

    u = np.linspace(-8, 8, 1601)
    k = int(np.argmin([f(x) for x in u]))
    res = minimize_scalar(f, bounds=(u[max(k - 1, 0)], u[min(k + 1, len(u) - 1)]),
                          method="bounded", options={"xatol": 1e-12})
    return float(min(res.fun, f(u[k])))


# ------------------------------------------------------------------------------- Theorem 5

def l1(ri, ai, r, x):
    """int_0^inf |ri e^{ai t} - r e^{x t}| dt, split at the single crossing."""
    if x == ai and r == ri:
        return 0.0
    def F(t):
        return ri / -ai * -math.expm1(ai * t) - r / -x * -math.expm1(x * t)

    tot = ri / -ai - r / -x
    if r > 0 and x != ai:
        ts = math.log(r / ri) / (ai - x)
        if 0 < ts < math.inf:
            return abs(F(ts)) + abs(tot - F(ts))
    return abs(tot)


LW = float(scipy.special.lambertw(-1 / (2 * math.e), k=-1).real)


def printed_theorem5(a, r):
    j, l = (0, 1) if r[0] <= r[1] else (1, 0)

    def Aj(j, l):
        return r[j] / a[j] - (r[l] / a[j]) * (math.log(r[l] / r[j]) / LW + 1)

    return min(Aj(j, l), -Aj(l, j), -r[j] / a[j])


def best_pole(ri, ai, r, lo, hi):
    """min over x in [lo, hi] (hi < 0) of l1(ri, ai, r, x), by a grid plus refinement."""
    s = np.linspace(math.log(-hi), math.log(-lo), 400)
    v = [l1(ri, ai, r, -math.exp(q)) for q in s]
    k = int(np.argmin(v))
    res = minimize_scalar(lambda q: l1(ri, ai, r, -math.exp(q)),
                          bounds=(s[max(k - 1, 0)], s[min(k + 1, len(s) - 1)]), method="bounded",
                          options={"xatol": 1e-12})
    return min(res.fun, v[k], l1(ri, ai, r, hi))


def direct_min(a, r, region):
    """min over r_c > 0 and poles in the region of J_1: 'free' (x < 0), or the neural
    controller's poles -1 + D_i W, all in (-1, 0) or all below -1 (x -> -inf included)."""
    def total(q, lo, hi):
        rc = math.exp(q)
        return sum(best_pole(r[i], a[i], rc, lo, hi) for i in range(2))

    boxes = {"free": [(-1e6, -1e-6)], "neural": [(-1.0, -1e-9), (-1e6, -1.0)]}[region]
    best = math.inf
    for lo, hi in boxes:
        q = np.linspace(math.log(min(r)) - 2, math.log(max(r)) + 2, 121)
        v = [total(x, lo, hi) for x in q]
        k = int(np.argmin(v))
        res = minimize_scalar(lambda x, lo=lo, hi=hi: total(x, lo, hi),
                              bounds=(q[max(k - 1, 0)], q[min(k + 1, len(q) - 1)]),
                              method="bounded", options={"xatol": 1e-10})
        best = min(best, res.fun, v[k])
    # x -> -inf limit for one or both poles: that task costs ri / -ai whatever r_c.
    return min(best, sum(r[i] / -a[i] for i in range(2)))


def zero_controller_costs(count_sets, seed_of):
    """sum_i ||G_i||_H2^2 (the zero controller's cost) of M = 5 sets, set by set."""
    out = []
    for k in range(count_sets):
        out.append(sum(h2sq(*mats(t)) for t in random_targets(5, 2, seed=seed_of(k))))
    return np.array(out)


def target_sets():
    """Our Fig. 3 sets against the paper's: the zero controller's cost decides the scale."""
    from mtcontrol.paper.experiments import PAPER, protocol_tasks
    ours = np.array([sum(h2sq(*mats(t)) for t in task.targets())
                     for task in protocol_tasks("fig3", orders=[1])])
    print(f"  zero controller on our 17 Fig. 3 sets: median {np.median(ours):.3g}; the paper's "
          f"N = 1 median fitted cost is {PAPER['fig3'][1][0]:.3g}")
    pool = zero_controller_costs(17 * 400, lambda k: 900_000 + k)
    med = np.median(pool.reshape(-1, 17), axis=1)
    print(f"  rss distribution: medians of the zero controller's cost over {med.size} "
          f"independent groups of 17 sets: 95th percentile {np.percentile(med, 95):.3g}, "
          f"largest {med.max():.3g}")
    paper = PAPER["fig5"]
    print(f"  Fig. 5 bound growth M = 3 -> 10: paper x{paper[10][1] / paper[3][1]:.0f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    count = 500 if args.quick else 2500

    print("Target sets (Figs. 3-5):")
    target_sets()

    print("Theorem 3, the two MIMO / SIMO counterexamples (M = 1, N = 1):")
    np.random.seed(7000321)
    simo = control.rss(3, 2, 1, strictly_proper=True)
    for label, t in [("random_targets(1, 4, inputs=3, outputs=2, seed=906)",
                      random_targets(1, 4, inputs=3, outputs=2, seed=906)[0]),
                     ("np.random.seed(7000321); control.rss(3, 2, 1)", simo)]:
        parts = theorem3_parts([t], 1)
        opt = optimum_M1_N1(t)
        print(f"  {label}: exact optimum {opt:.6f} > printed bound {parts['printed']:.6f}; "
              f"transposed reading {parts['transposed']:.6f}; BT error {parts['bt']:.6f} "
              f"(identity {parts['identity']:.6f})")

    print(f"\nTheorem 3 over {count} random MIMO sets (M 1..5, N 1..4, n 2..4, m 1..3, p 1..3):")
    rng = np.random.default_rng(2026)
    n_case = viol_printed = viol_t = unreliable = 0
    worst_id = 0.0
    for s in range(count):
        M, N, n = int(rng.integers(1, 6)), int(rng.integers(1, 5)), int(rng.integers(2, 5))
        m, p = int(rng.integers(1, 4)), int(rng.integers(1, 4))
        if m == p == 1:
            m = 2
        parts = theorem3_parts(random_targets(M, n, inputs=m, outputs=p, seed=10_000 + s), N)
        if parts is None:
            continue
        tol = 1e-9 * parts["trivial"]
        deviation = abs(parts["identity"] - parts["bt"]) / parts["trivial"]
        if not deviation < 1e-6:
            # This plain square-root balancing lost accuracy (an ill-conditioned set).
            unreliable += 1
            continue
        n_case += 1
        worst_id = max(worst_id, deviation)
        # The cost of the proof's controller: the truncation error plus Delta C, exactly.
        ms = [mats(t) for t in random_targets(M, n, inputs=m, outputs=p, seed=10_000 + s)]
        cost = sum(h2sq(scipy.linalg.block_diag(Ai, parts["A11"]), np.vstack([Bi, parts["B1"]]),
                        np.hstack([Ci, -parts["Cavg"]])) for Ai, Bi, Ci in ms)
        viol_printed += cost > parts["printed"] + tol
        viol_t += cost > parts["transposed"] + tol
    print(f"  {n_case} sets with R > N: construction above the printed bound in {viol_printed}, "
          f"above the transposed reading in {viol_t}; identity max deviation "
          f"{worst_id:.1e} of the trivial bound ({unreliable} ill-conditioned sets skipped)")

    print("\nTheorem 3 against the trivial bound (zero controller), Fig. 4/5 sets, N = 4:")
    from mtcontrol.paper.experiments import protocol_tasks
    above = rows = 0
    for task in protocol_tasks("fig4"):
        parts = theorem3_parts(task.targets(), task.N)
        rows += 1
        above += parts is not None and parts["printed"] >= parts["trivial"]
    print(f"  printed bound >= trivial bound in {above} of {rows} rows")

    print("\nTheorem 5, M = 2:")
    a, r = (-1.0, -10.0), (1.0, 6.0)
    print(f"  a = {a}, r = {r} (r2/r1 = 6 > 5.357): printed {printed_theorem5(a, r):.6f}, "
          f"free-pole minimum {direct_min(a, r, 'free'):.6f}")
    a, r = (-0.396, -2.477), (0.214, 0.123)
    print(f"  a = {a}, r = {r}: printed {printed_theorem5(a, r):.5f}, free-pole minimum "
          f"{direct_min(a, r, 'free'):.5f}, neural-controller minimum "
          f"{direct_min(a, r, 'neural'):.5f}")
    rng = np.random.default_rng(5)
    strict = below = 0
    for _ in range(20 if args.quick else 60):
        a = tuple(-np.exp(rng.uniform(-1.5, 1.5, 2)))
        r = tuple(np.exp(rng.uniform(-2.5, 2.5, 2)))
        if max(r) / min(r) >= -2 * LW:
            continue
        below += 1
        pv, nv = printed_theorem5(a, r), direct_min(a, r, "neural")
        strict += nv > pv * (1 + 1e-6) + 1e-9
    print(f"  random pairs below the threshold (seed 5): neural-controller minimum strictly "
          f"above the printed value in {strict} of {below}")


if __name__ == "__main__":
    main()
