"""The reference's deterministic initial guess, and the plan read back from a decision vector.

The guess (no per-scenario tuning): s(t) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / t_e
(rest to rest); f_p constant at f_0 = clip(1.25 max_s f_static(s), fp_min, fp_max),
f_static(s) the smallest f_p meeting the no-slip rows at rest at s (each row is affine in
f_p with slope -1); t_e the smallest value meeting the jerk bound (60 / t_e^3 <= jerk_max_s)
and the joint-speed bound (|q'(s)| s_dot <= qdot_max on 401 samples), times 1.1, then
multiplied by 1.1 until the no-slip rows hold at 401 samples for f_0 (at most 60 times; not
at all when they fail even at rest: the scenario is then infeasible and a slow guess only
worsens IPOPT's conditioning); u from the polynomial's jerk at the interval midpoints
(clipped to the bound), q and the RK4 slopes from the IK.
"""

from __future__ import annotations

import numpy as np

from jaxgrasp.reference.layout import Layout
from jaxgrasp.reference.model import Model
from jaxgrasp.reference.params import scenario_params


def static_fp(mdl: Model, pnum: np.ndarray, ss: np.ndarray) -> np.ndarray:
    """Smallest f_p meeting the no-slip rows at rest at each s (rows affine, slope -1)."""
    g0 = np.asarray(mdl.no_slip.map(len(ss))(ss[None, :], 0.0, 0.0, 0.0, pnum))
    return g0.max(0)


def initial_guess(ocp, scn, pnum: np.ndarray | None = None) -> np.ndarray:
    """The deterministic initial guess of the module docstring, as a decision vector of the
    built :class:`~jaxgrasp.reference.build.CasadiOCP` ``ocp``."""
    mdl, L = ocp.model, ocp.layout
    N = L.N
    pnum = scenario_params(scn) if pnum is None else pnum
    nx, nu, ns, nb = L.nx, L.nu, L.ns, L.nb
    const = L.const
    fmin, fmax = float(np.asarray(scn.fp_min)), float(np.asarray(scn.fp_max))
    jerk = np.asarray(scn.jerk_max, dtype=float)
    qdmax = np.asarray(scn.qdot_max, dtype=float)

    poly = lambda t: 10 * t**3 - 15 * t**4 + 6 * t**5        # noqa: E731
    dpoly = lambda t: 30 * t**2 - 60 * t**3 + 30 * t**4      # noqa: E731
    ddpoly = lambda t: 60 * t - 180 * t**2 + 120 * t**3      # noqa: E731
    dddpoly = lambda t: 60 - 360 * t + 360 * t**2            # noqa: E731
    n_s = 401
    tau = np.linspace(0.0, 1.0, n_s)
    ss = poly(tau)
    f0 = float(np.clip(1.25 * static_fp(mdl, pnum, np.linspace(0, 1, n_s)).max(), fmin, fmax))
    _, dq = mdl.qpath.map(n_s)(ss[None, :], pnum)
    dq = np.abs(np.asarray(dq))                              # (12, n)
    te_q = np.max(dq * dpoly(tau)[None, :] / np.tile(qdmax, 2)[:, None])
    te_j = (60.0 / jerk[0]) ** (1.0 / 3.0)
    te = 1.1 * max(te_q, te_j, 0.1)
    ns_map = mdl.no_slip.map(n_s)
    # slowing down cannot fix rows that fail even at rest (an infeasible scenario)
    g_rest = float(np.asarray(ns_map(ss[None, :], 0.0, 0.0, f0, pnum)).max())
    for _ in range(60 if g_rest <= 0.0 else 0):
        g = np.asarray(ns_map(ss[None, :], dpoly(tau)[None, :] / te,
                              ddpoly(tau)[None, :] / te**2, f0, pnum))
        if np.all(np.isfinite(g)) and g.max() <= 0.0:
            break
        te *= 1.1
    tk = np.linspace(0.0, 1.0, nb + 1)
    X = np.zeros((nx, nb + 1))
    if const:
        X[0], X[1], X[2] = poly(tk), dpoly(tk) / te, ddpoly(tk) / te**2
    else:
        X[0], X[1], X[2], X[4] = poly(tk), f0, dpoly(tk) / te, ddpoly(tk) / te**2
    w0 = np.zeros(L.n_w)
    if L.full:
        q, _ = mdl.qpath.map(nb + 1)(X[0][None, :], pnum)
        X[ns:] = np.asarray(q)
        # RK4 stage slopes of q: dq/ds s_dot at the stage times of the polynomial
        off = np.array([0.0, 0.5, 0.5, 1.0])
        tst = ((np.arange(nb)[:, None] + off[None, :]) / nb).ravel()     # (nb * 4,)
        _, dqs = mdl.qpath.map(tst.size)(poly(tst)[None, :], pnum)
        Kg = np.asarray(dqs) * (dpoly(tst) / te)[None, :]  # (12, nb*4)
        w0[L.iK:L.iV] = Kg.T.ravel()
    tm = (np.arange(N) + 0.5) / N
    U = np.zeros((nu, N))
    U[0] = np.clip(dddpoly(tm) / te**3, -jerk[0], jerk[0])
    w0[0] = te
    if const:
        w0[1] = f0
    w0[L.i0:L.iU] = X.ravel(order="F")
    w0[L.iU:L.iK] = U.ravel(order="F")
    return w0


def unpack_solution(L: Layout, w: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(t_e, x (N+1, 6 or 18), u (N, 2)) of a decision vector, in the plan's order
    [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot (, q_l, q_r)] and [s''', f_p'''] (0 for const)."""
    N = L.N
    nx, nu, ns, nb, Ms = L.nx, L.nu, L.ns, L.nb, L.Ms
    X = w[L.i0:L.iU].reshape(nb + 1, nx)[::Ms]
    U = w[L.iU:L.iK].reshape(N, nu)
    full = L.full
    x = np.zeros((N + 1, 18 if full else 6))
    if L.const:
        x[:, 0], x[:, 1], x[:, 2], x[:, 4] = X[:, 0], w[1], X[:, 1], X[:, 2]
    else:
        x[:, :6] = X[:, :6]
    if full:
        x[:, 6:] = X[:, ns:]
    u = np.zeros((N, 2))
    u[:, :nu] = U
    return float(w[0]), x, u
