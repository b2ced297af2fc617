"""The two relaxations of the J bound (module docstring of :mod:`jaxgrasp.bound`): a branch
and bound over the single f_p (const) and the McCormick envelope of f_p dt (vary)."""

from __future__ import annotations

import math

import numpy as np

from jaxgrasp.bound.program import _build
from jaxgrasp.bound.socp import _solve, min_time


def _bracket_bound(k1: float, f0: float, f1: float, lines: list[tuple[float, float]]) -> float:
    """min over [f0, f1] of (1 + k1 f) max_j (alpha_j + beta_j f): the lines are valid lower
    bounds of T*(f) there, so this bounds J on the bracket from below."""
    cand = [f0, f1]
    for i, (a1, b1) in enumerate(lines):
        if b1 != 0.0 and k1 != 0.0:
            cand.append(-(k1 * a1 + b1) / (2.0 * k1 * b1))
        for a2, b2 in lines[i + 1:]:
            if b1 != b2:
                cand.append((a2 - a1) / (b1 - b2))
    return min((1.0 + k1 * f) * max(a + b * f for a, b in lines) for f in cand if f0 <= f <= f1)


def _const_objective(scn, grid, num, t_best: float, j_rtol: float, max_solves: int):
    """Branch and bound on f_p for J = T*(f_p) (1 + k1 f_p): (lower bound, f_p, solves, time).

    T*(f) is non-increasing (a larger squeeze only relaxes the contact rows) and convex (the
    value of a convex program whose right-hand side is affine in f), so on a bracket
    [f_i, f_i+1] it lies above T*(f_i+1) and above the secants of the neighbouring brackets
    extended into it; :func:`_bracket_bound` minimises J over those lines.
    """
    k1 = num["k1"]
    lo, hi = num["fp_min"], num["fp_max"]
    cache: dict[float, float] = {hi: t_best}
    spent = [0.0]

    def T(f):
        if f not in cache:
            sol, *_ = min_time(scn, grid, "const", f_fixed=f)
            spent[0] += sol.time_s
            cache[f] = sol.obj if sol.status == "optimal" else math.inf
        return cache[f]

    if k1 == 0.0 or hi == lo:
        return t_best * (1.0 + k1 * hi), hi, 0, 0.0
    # below the least f_p that holds the box at all (feasibility SOCP, min f_p) T* is infinite
    P, q, A, rhs, cones, lay, _ = _build(grid, num, "const", timed=False)
    q[lay.f] = 1.0
    sol = _solve(P, q, A, rhs, cones)
    spent[0] += sol.time_s
    if sol.status == "optimal":
        lo = min(max(lo, float(sol.x[lay.f][0])), hi)
        cache[lo] = cache.get(lo, math.inf)
    for f in np.linspace(lo, hi, 5)[1:-1]:
        T(float(f))
    while True:
        fs = sorted(cache)
        Ts = [cache[f] for f in fs]
        best = []
        for i in range(len(fs) - 1):
            if not math.isfinite(Ts[i + 1]):
                best.append((math.inf, i))
                continue
            lines = [(Ts[i + 1], 0.0)]                      # monotone: T >= T(f_i+1)
            for j in (i - 1, i + 1):                        # convex: secants extended
                if 0 <= j and j + 1 < len(fs) and math.isfinite(Ts[j]) and math.isfinite(Ts[j + 1]):
                    beta = (Ts[j + 1] - Ts[j]) / (fs[j + 1] - fs[j])
                    lines.append((Ts[j] - beta * fs[j], beta))
            best.append((_bracket_bound(k1, fs[i], fs[i + 1], lines), i))
        lb, i = min(best)
        values = [t * (1.0 + k1 * f) for f, t in zip(fs, Ts)]
        ub = min(values)
        if ub - lb <= j_rtol * ub or len(cache) >= max_solves:
            return lb, fs[int(np.argmin(values))], len(cache) - 1, spent[0]
        T(0.5 * (fs[i] + fs[i + 1]))


def _vary_objective(scn, grid, num, dt_star: np.ndarray):
    """J bound of the vary variant: (1 + k1 f) tau >= (1 + k1 f_lo) tau + k1 tau* (f - f_lo)
    (McCormick, f >= f_lo = fp_min, tau >= tau* = 1/sqrt(b*)): the minimum-time profile b*
    is the pointwise largest feasible one (classic TOPP: the maximum of two feasible profiles
    is feasible), so every plan has tau >= tau*. Returns (bound, clarabel time)."""
    k1, f_lo = num["k1"], num["fp_min"]
    P, q, A, rhs, cones, lay, _ = _build(grid, num, "vary", timed=True)
    q[lay.tau] = grid.ds * (1.0 + k1 * f_lo)
    q[lay.f[1:-1]] = k1 * dt_star
    sol = _solve(P, q, A, rhs, cones)
    if sol.status != "optimal":
        return math.nan, sol.time_s
    return sol.obj - k1 * f_lo * float(np.sum(dt_star)), sol.time_s
