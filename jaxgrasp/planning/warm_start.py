"""An initial guess for the AL solver from the convex bound's minimum-time profile.

The SOCP of :mod:`jaxgrasp.bound` gives, with the jerk limits dropped, the fastest motion on
the path: b(s) = s_dot^2 piecewise linear in s, so s_ddot = a(s) is piecewise constant and
the motion s(t) is exactly piecewise quadratic in time (:func:`_time_law`). Its s_ddot jumps,
so it is made jerk-feasible in three steps, each with a one-line reason:

1. **two box filters** of width w in time (:func:`_filtered`): s_f = box * box * s, rest
   to rest over T_b + 2 w; its jerk is the second difference of s_dot over w, divided by
   w^2, and w is the smallest width on a fixed ladder that brings it within jerk_max (one
   box would leave jerk = jump of a / w, and the bound's a has short bursts of 10 1/s^2
   that move s_dot little: a second box makes the jerk depend on s_dot alone);
2. **a local time warp** dt -> m(t) dt with m >= 1 wherever the filtered speed exceeds a
   joint's qdot_max (averaging moves speed onto parts of the path whose ceiling is lower:
   :func:`_warped`), then a uniform time scaling by the least factor of a ladder that keeps
   the squeeze force needed under fp_max;
3. **the solver's own dynamics**: the tau-jerks v_k of the N intervals are fitted to the
   filtered, warped states at the nodes by a small QP (clarabel) with |v| <= jerk_max T^3 and the
   boundary conditions as equalities, and the states are propagated from them exactly, so
   states and jerks are consistent (zero defects) and jerk-feasible by construction.

f_p follows the septic guess's rule (:func:`jaxgrasp.ocp.problem.initial_guess`): 10 % + 0.5 N
above what the motion needs, the maximum for ``const``; for ``vary`` the same QP fits the
f_p chain (f_p', f_p'' zero at both ends, its jerk bound) to that need at every constraint
point, lifted by its largest shortfall. The guess is in SI units (:class:`InitialGuess`);
:func:`jaxgrasp.ocp.problem.scaled_guess` turns it into the solver's (w0, p0).
"""

from __future__ import annotations

import dataclasses
import math

import clarabel
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
from scipy.ndimage import maximum_filter1d, uniform_filter1d

from jaxgrasp import bound
from jaxgrasp.model import friction
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import Scenario

GUESS_GRID = 200
"""Nodes of the bound's s-grid for a guess: its t_e is ~1e-3 above the limit there
(tests/test_bound.py::test_bound_converges), far below what the jerk limits add."""
FINE = 4000
"""Instants at which the filtered profile is checked (jerk, joint speeds, f_p needed)."""
_W_LADDER = 2.0 ** (-np.arange(41) / 4.0)
"""Filter widths tried, as fractions of T_b (geometric, 2^(1/4) apart, down to 1e-3 T_b)."""
_C_LADDER = np.array([1.0, 1.05, 1.1, 1.2, 1.35, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0])
"""Extra time factors tried when the squeeze force needed exceeds fp_max (the septic's ladder)."""
_JERK_WEIGHT = 1e-2
"""Weight of the jerks' distance to the filtered profile's in the QP (the states dominate)."""


@dataclasses.dataclass(frozen=True)
class InitialGuess:
    """A primal starting point of the OCP in SI units (time derivatives)."""

    t_e: float
    """s, final time."""
    x: np.ndarray
    """(N+1, 6) node states [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot] (1, N, 1/s, N/s, 1/s^2, N/s^2)."""
    u: np.ndarray
    """(N, 2) jerks [s, f_p] on each interval (1/s^3, N/s^3)."""
    t_bound: float
    """s, the SOCP's minimum time the guess was built from."""
    width: float
    """s, the box filter's width (step 1)."""
    stretch: float
    """t_e / (T_b + 2 w): the time added by step 2."""


@dataclasses.dataclass(frozen=True)
class _TimeLaw:
    """The bound's motion: on segment k, s = s_k + c_k tau + a_k tau^2 / 2 (tau = t - t_k)."""

    s: np.ndarray
    """(n,) nodes."""
    c: np.ndarray
    """(n,) s_dot at the nodes (1/s)."""
    a: np.ndarray
    """(n - 1,) s_ddot on each segment (1/s^2)."""
    t: np.ndarray
    """(n,) s, the time at each node."""
    i1: np.ndarray
    """(n,) s, int_0^t_k s dt."""
    i2: np.ndarray
    """(n,) s^2, int_0^t_k int_0^t s dt dt."""

    @property
    def T(self) -> float:
        return float(self.t[-1])

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(int int s, int s, s, s_dot) at times t, at rest outside [0, T] (s = 0 before, 1 after)."""
        t = np.asarray(t, float)
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.a) - 1)
        tau = np.clip(t, 0.0, self.T) - self.t[k]
        s, c, a, i1 = self.s[k], self.c[k], self.a[k], self.i1[k]
        pos = s + c * tau + a * tau**2 / 2
        vel = c + a * tau
        j1 = i1 + s * tau + c * tau**2 / 2 + a * tau**3 / 6
        j2 = self.i2[k] + i1 * tau + s * tau**2 / 2 + c * tau**3 / 6 + a * tau**4 / 24
        u = np.maximum(t - self.T, 0.0)
        before, after = t < 0, t > self.T
        pick = lambda inside, end: np.where(before, 0.0, np.where(after, end, inside))
        return (pick(j2, self.i2[-1] + self.i1[-1] * u + u**2 / 2), pick(j1, self.i1[-1] + u),
                pick(pos, 1.0), pick(vel, 0.0))


def _time_law(res: bound.BoundResult) -> _TimeLaw:
    """The bound's b(s) as a motion in time; a is recomputed from b so that each segment's
    quadratic ends exactly at the next node (b was clipped at 0)."""
    s, b = res.s, np.maximum(res.b, 0.0)
    ds = np.diff(s)
    c = np.sqrt(b)
    a = np.diff(b) / (2.0 * ds)
    dt = 2.0 * ds / np.maximum(c[1:] + c[:-1], 1e-300)
    t = np.r_[0.0, np.cumsum(dt)]
    d1 = s[:-1] * dt + c[:-1] * dt**2 / 2 + a * dt**3 / 6
    i1 = np.r_[0.0, np.cumsum(d1)]
    d2 = i1[:-1] * dt + s[:-1] * dt**2 / 2 + c[:-1] * dt**3 / 6 + a * dt**4 / 24
    return _TimeLaw(s=s, c=c, a=a, t=t, i1=i1, i2=np.r_[0.0, np.cumsum(d2)])


def _filtered(law: _TimeLaw, w: float, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """The motion filtered twice by a box of width w, at times t in [0, T + 2 w]: (s, s_dot,
    s_ddot, jerk), second differences of (int int s, int s, s, s_dot) over w divided by w^2."""
    now, one, two = law.at(t), law.at(t - w), law.at(t - 2 * w)
    return tuple((p - 2 * q + r) / w**2 for p, q, r in zip(now, one, two))


def _width(law: _TimeLaw, jerk_max: float) -> float:
    """The smallest filter width of the ladder whose jerk stays within jerk_max (the jerk is
    piecewise linear: checked on a fine grid and at every kink, law.t + 0, w, 2 w)."""
    for frac in _W_LADDER[::-1]:
        w = float(frac * law.T)
        t = np.r_[np.linspace(0.0, law.T + 2 * w, FINE), law.t, law.t + w, law.t + 2 * w]
        if np.max(np.abs(_filtered(law, w, t)[3])) <= jerk_max:
            return w
    return float(law.T)


@dataclasses.dataclass(frozen=True)
class _Profile:
    """A motion sampled on a fine grid of times (SI units)."""

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    """s_dot (1/s)."""
    a: np.ndarray
    """s_ddot (1/s^2)."""
    j: np.ndarray
    """jerk (1/s^3)."""


def _warped(law: _TimeLaw, w: float, res: bound.BoundResult) -> _Profile:
    """Step 2: the filtered motion slowed where it exceeds a joint's qdot_max, by the local
    factor m(t) >= max(1, speed ratio): the ratio dilated over w and averaged over w/2..w,
    so m is continuous and only as steep as the filter already is; dt -> m dt."""
    t1 = np.linspace(0.0, law.T + 2 * w, FINE)
    s, v, _, _ = _filtered(law, w, t1)
    inv_bmax = np.where(np.isfinite(res.b_max), 1.0 / np.maximum(res.b_max, 1e-300), 0.0)
    ratio = v * np.sqrt(np.interp(s, res.s, inv_bmax))
    n = max(1, int(round(w / (t1[1] - t1[0]))))
    m = uniform_filter1d(maximum_filter1d(np.maximum(ratio, 1.0), 2 * n + 1, mode="nearest"), n, mode="nearest")
    t2 = np.r_[0.0, np.cumsum(0.5 * (m[1:] + m[:-1]) * np.diff(t1))]
    v2 = v / m
    a2 = np.gradient(v2, t2)
    return _Profile(t=t2, s=s, v=v2, a=a2, j=np.gradient(a2, t2))


def _need(scn: Scenario, grid: bound.Grid, s, s_dot, s_ddot, eps: float) -> np.ndarray:
    """Smallest f_p meeting the contact rows at each (s, s_dot, s_ddot): the model's rows
    (:func:`friction.no_slip_from_local`) at f_p = 0, whose slope in f_p is -1, on the
    grid's pad-wrench coefficients interpolated in s."""
    coef = np.stack([np.interp(s, grid.s_points, grid.coef[:, i, j]) for i in range(8) for j in range(4)],
                    -1).reshape(len(s), 8, 4)
    basis = np.stack([s_dot**2, s_ddot, np.ones_like(s), np.zeros_like(s)], -1)
    local = np.einsum("pij,pj->pi", coef, basis)
    rows = friction.no_slip_from_local(scn, jnp.asarray(local), jnp.zeros(len(s)), eps=eps)
    return np.asarray(jnp.max(rows[:, : friction.N_SLIP], -1))


def _chain_maps(N: int, M: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact triple integrator in tau (interval 1/N) as linear maps of (x_0 (3), v (N)):
    node states (N+1, 3, 3 + N) and the value at the M points of each interval and the last
    node (N M + 1, 3 + N)."""
    d = 1.0 / N
    Phi = np.array([[1.0, d, d * d / 2], [0.0, 1.0, d], [0.0, 0.0, 1.0]])
    Gam = np.array([d**3 / 6, d * d / 2, d])
    X = np.zeros((N + 1, 3, 3 + N))
    X[0, :, :3] = np.eye(3)
    for k in range(N):
        X[k + 1] = Phi @ X[k]
        X[k + 1, :, 3 + k] += Gam
    offs = np.arange(M) * d / M
    pts = np.zeros((N, M, 3 + N))
    for j, o in enumerate(offs):
        pts[:, j] = X[:-1, 0] + o * X[:-1, 1] + o**2 / 2 * X[:-1, 2]
        pts[np.arange(N), j, 3 + np.arange(N)] += o**3 / 6
    return X, np.concatenate([pts.reshape(N * M, 3 + N), X[-1:, 0]])


def _fit(H: np.ndarray, g: np.ndarray, C: np.ndarray, r: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """argmin 0.5 z'Hz + g'z subject to C z = r and lo <= z <= hi (clarabel; inf: no bound)."""
    n = len(g)
    rows, rhs = [sp.csr_matrix(C)], [r]
    fin_hi, fin_lo = np.isfinite(hi), np.isfinite(lo)
    I = sp.identity(n, format="csr")
    rows += [I[fin_hi], -I[fin_lo]]
    rhs += [hi[fin_hi], -lo[fin_lo]]
    cones = [clarabel.ZeroConeT(len(r)), clarabel.NonnegativeConeT(int(fin_hi.sum() + fin_lo.sum()))]
    st = clarabel.DefaultSettings()
    st.verbose = False
    sol = clarabel.DefaultSolver(sp.triu(sp.csc_matrix(H)).tocsc(), g, sp.vstack(rows).tocsc(), np.concatenate(rhs),
                                 cones, st).solve()
    if str(sol.status).split(".")[-1] not in ("Solved", "AlmostSolved"):
        raise RuntimeError(f"warm start: the jerk fit ended {sol.status}")
    return np.asarray(sol.x)


def _least_squares(A: np.ndarray, target: np.ndarray, weight: np.ndarray):
    """(H, g) of sum weight (A z - target)^2 / 2."""
    Aw = A * weight[:, None]
    return Aw.T @ Aw, -Aw.T @ (target * weight)


def bound_guess(scn: Scenario, opts: OCPOptions, grid: int | bound.Grid = GUESS_GRID) -> InitialGuess | None:
    """The guess of the module docstring for ``scn`` and ``opts`` (reduced or full form:
    the full form's q follow from s through the IK, :func:`jaxgrasp.ocp.problem.scaled_guess`).

    Returns None when the bound finds no motion (infeasible or failed): the caller keeps the
    septic guess, and the solver then reports the problem as it would.
    """
    g = grid if isinstance(grid, bound.Grid) else bound.make_grid(scn, grid)
    res = bound.bound(scn, "const", g, objective=False)       # b(s) does not depend on the variant
    if res.status != "optimal":
        return None
    N, M = opts.N, opts.constraint_points
    jerk_s, jerk_f = (float(v) for v in np.asarray(scn.jerk_max))
    law = _time_law(res)
    w = _width(law, jerk_s)
    prof = _warped(law, w, res)
    fp_max = float(np.asarray(scn.fp_max))
    for c in _C_LADDER:
        need = _need(scn, g, prof.s, prof.v / c, prof.a / c**2, opts.eps)
        if need.max() <= fp_max:
            break
    T2 = float(prof.t[-1])
    T = float(c) * T2
    # step 3: the s chain in tau units (s' = T2 s_dot, s'' = T2^2 s_ddot: c cancels)
    X, P = _chain_maps(N, M)
    tn = np.arange(N + 1) / N * T2
    target = np.stack([np.interp(tn, prof.t, prof.s), T2 * np.interp(tn, prof.t, prof.v),
                       T2**2 * np.interp(tn, prof.t, prof.a)], -1)
    jt = np.interp((np.arange(N) + 0.5) / N * T2, prof.t, prof.j) * T2**3
    scale = np.maximum(np.abs(target).max(0), 1e-9)
    vmax = jerk_s * T**3
    A = np.concatenate([X[:, i, :] for i in range(3)] + [np.c_[np.zeros((N, 3)), np.eye(N)]])
    wts = np.concatenate([np.full(N + 1, 1.0 / scale[i]) for i in range(3)] + [np.full(N, math.sqrt(_JERK_WEIGHT) / vmax)])
    H, gv = _least_squares(A, np.concatenate([target[:, i] for i in range(3)] + [jt]), wts)
    C = np.concatenate([np.c_[np.eye(3), np.zeros((3, N))], X[-1]])
    inf = np.full(3, np.inf)
    z = _fit(H, gv, C, np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0], np.r_[-inf, np.full(N, -vmax)], np.r_[inf, np.full(N, vmax)])
    xs = np.einsum("kij,j->ki", X, z)
    xs[0], xs[-1] = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)          # the boundary conditions, exactly
    vs = z[3:]
    # f_p: the need along the fitted motion at every constraint instant
    s_pts = P @ z
    t_pts = np.r_[(np.arange(N)[:, None] + np.arange(M)[None] / M).reshape(-1) / N, 1.0]
    k = np.minimum((t_pts * N).astype(int), N - 1)
    o = t_pts - k / N
    sd_pts = (xs[k, 1] + o * xs[k, 2] + o**2 / 2 * np.r_[vs, 0.0][k]) / T
    sdd_pts = (xs[k, 2] + o * np.r_[vs, 0.0][k]) / T**2
    need = _need(scn, g, np.clip(s_pts, 0.0, 1.0), sd_pts, sdd_pts, opts.eps)
    fp_min = float(np.asarray(scn.fp_min))
    want = np.clip(1.1 * need + 0.5, fp_min, fp_max)
    if opts.variant == "const":
        fx = np.zeros((N + 1, 3))
        fx[:, 0] = want.max()
        vf_ = np.zeros(N)
    else:
        vfmax = jerk_f * T**3
        Fs = max(float(want.max()), 1.0)
        A = np.concatenate([P, np.c_[np.zeros((N, 3)), np.eye(N)]])
        wts = np.r_[np.full(len(want), 1.0 / Fs), np.full(N, math.sqrt(_JERK_WEIGHT) / vfmax)]
        H, gv = _least_squares(A, np.r_[want, np.zeros(N)], wts)
        C = np.concatenate([np.c_[np.eye(3)[1:], np.zeros((2, N))], X[-1, 1:]])
        zf = _fit(H, gv, C, np.zeros(4), np.r_[-inf, np.full(N, -vfmax)], np.r_[inf, np.full(N, vfmax)])
        zf[0] += max(0.0, float(np.max(want - P @ zf)))        # lifted to cover the need everywhere
        fx = np.einsum("kij,j->ki", X, zf)
        fx[[0, -1], 1:] = 0.0
        vf_ = zf[3:]
    x_tau = np.stack([xs[:, 0], fx[:, 0], xs[:, 1], fx[:, 1], xs[:, 2], fx[:, 2]], -1)
    x = x_tau * np.array([1.0, 1.0, 1 / T, 1 / T, 1 / T**2, 1 / T**2])
    u = np.stack([vs, vf_], -1) / T**3
    return InitialGuess(t_e=float(T), x=x, u=u, t_bound=float(law.T), width=float(w),
                        stretch=float(T / (law.T + 2 * w)))


__all__ = ["GUESS_GRID", "InitialGuess", "bound_guess"]
