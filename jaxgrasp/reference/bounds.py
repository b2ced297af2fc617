"""The bounds of the reference's NLP, the violation of a point, and the callback that keeps
a solve's best iterate.

Variable bounds: 0.05 s <= t_e <= 500 s, fp_min <= f_p <= fp_max (const: the one f_p; vary:
the node values), 0 <= s <= 1, the rest-to-rest end conditions, q(0) = IK(s = 0) (full),
|u_i| <= jerk_max_i, and (full) the joint-speed bounds on K_1 and V_N. Row bounds: the
defects and kinematic residuals = 0, the no-slip rows <= 0, the joint speeds (reduced) and
the interior f_p (vary) within their limits.
"""

from __future__ import annotations

import numpy as np

from jaxgrasp.runtime.extras import require
from jaxgrasp.reference.layout import N_JOINTS, N_SLOPES, NO_SLIP_ROWS, Layout

ca = require("casadi", "reference", "jaxgrasp.reference (the IPOPT reference)")


def bounds(layout: Layout, scn, q0: np.ndarray | None):
    """(lbw, ubw, lbg, ubg) of the NLP for the scenario's limits; ``q0``: the joint angles at
    s = 0 (full formulation), else None."""
    L = layout
    N, nx, nu, ns, nb = L.N, L.nx, L.nu, L.ns, L.nb
    const, full = L.const, L.full
    fmin, fmax = float(np.asarray(scn.fp_min)), float(np.asarray(scn.fp_max))
    jerk = np.asarray(scn.jerk_max, dtype=float)
    qd12 = np.tile(np.asarray(scn.qdot_max, dtype=float), 2)
    inf = np.inf
    lbw, ubw = np.full(L.n_w, -inf), np.full(L.n_w, inf)
    lbw[0], ubw[0] = 0.05, 500.0
    if const:
        lbw[1], ubw[1] = fmin, fmax
    lx, ux = np.full((nx, nb + 1), -inf), np.full((nx, nb + 1), inf)
    lx[0], ux[0] = 0.0, 1.0
    if not const:
        lx[1], ux[1] = fmin, fmax
    for i in ([0, 1, 2] if const else [0, 2, 3, 4, 5]):     # s and rates at t = 0
        lx[i, 0] = ux[i, 0] = 0.0
    lx[0, nb] = ux[0, nb] = 1.0
    for i in ([1, 2] if const else [2, 3, 4, 5]):           # rates at t_e
        lx[i, nb] = ux[i, nb] = 0.0
    if full:
        lx[ns:, 0] = ux[ns:, 0] = q0
    lbw[L.i0:L.iU] = lx.ravel(order="F")
    ubw[L.i0:L.iU] = ux.ravel(order="F")
    ju = np.tile(jerk[:nu], N)
    lbw[L.iU:L.iK], ubw[L.iU:L.iK] = -ju, ju
    if full:                       # K_1 of every sub-step = q_dot at its start point
        lk, uk = np.full((N_SLOPES, nb), -inf), np.full((N_SLOPES, nb), inf)
        lk[:N_JOINTS], uk[:N_JOINTS] = -qd12[:, None], qd12[:, None]
        lbw[L.iK:L.iV], ubw[L.iK:L.iV] = lk.ravel(order="F"), uk.ravel(order="F")
        lbw[L.iV:], ubw[L.iV:] = -qd12, qd12
    # rows of a block: defect (nx), kinematic residuals (48, full), its point, interior points
    n_rows = len(NO_SLIP_ROWS)
    pt_l, pt_u = np.full(n_rows, -inf), np.zeros(n_rows)
    if not full:
        pt_l, pt_u = np.append(pt_l, -qd12), np.append(pt_u, qd12)
    in_l, in_u = pt_l, pt_u
    if L.n_pti > L.n_pt:
        in_l, in_u = np.append(in_l, fmin), np.append(in_u, fmax)
    zr = np.zeros(nx + L.nKb)
    lbg, ubg = [], []
    for fam in L.families:
        own_l, own_u = (pt_l, pt_u) if fam.node else (in_l, in_u)
        bl = np.concatenate([zr, own_l, np.tile(in_l, fam.n_int)])
        bu = np.concatenate([zr, own_u, np.tile(in_u, fam.n_int)])
        assert bl.size == fam.ne
        lbg.append(np.tile(bl, fam.n_blocks))
        ubg.append(np.tile(bu, fam.n_blocks))
    zN = np.zeros(N_JOINTS if full else 0)
    lbg = np.concatenate(lbg + [zN, pt_l])
    ubg = np.concatenate(ubg + [zN, pt_u])
    assert lbg.size == L.n_g
    return lbw, ubw, lbg, ubg


def violation(w, gv, lbw, ubw, lbg, ubg) -> float:
    """Largest bound or constraint violation of the point (w, g(w))."""
    return max(float(np.max(np.maximum(lbw - w, 0.0), initial=0.0)),
               float(np.max(np.maximum(w - ubw, 0.0), initial=0.0)),
               float(np.max(np.maximum(lbg - gv, 0.0), initial=0.0)),
               float(np.max(np.maximum(gv - ubg, 0.0), initial=0.0)))


FEASIBLE_TOL = 1e-6
"""Violation below which iterates count as feasible and are ranked by objective alone."""


class BestIterate(ca.Callback):
    """IPOPT iteration callback that keeps the best iterate of a solve.

    Best: the smallest bound-and-constraint violation, and among iterates within
    ``feas_tol`` of feasible the lowest objective. A solve stopped by a limit returns it.
    Its cost is two array copies and a max per iteration (a few percent of an IPOPT
    iteration of the N = 100 problems at most).
    """

    def __init__(self, n_w: int, n_g: int, n_p: int, feas_tol: float = FEASIBLE_TOL):
        ca.Callback.__init__(self)
        self.n = {"x": n_w, "lam_x": n_w, "g": n_g, "lam_g": n_g, "lam_p": n_p, "f": 1}
        self.feas_tol = feas_tol
        self.bounds = None
        self.best = None
        self.construct("best_iterate", {})

    def reset(self, lbw, ubw, lbg, ubg):
        """Start a solve with these bounds (forgets the previous best)."""
        self.bounds, self.best = (lbw, ubw, lbg, ubg), None
        self._index = {ca.nlpsol_out(k): k for k in range(ca.nlpsol_n_out())}

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n[ca.nlpsol_out(i)], 1)

    def eval(self, arg):
        if self.bounds is not None:
            i = self._index
            x, g = arg[i["x"]].full().ravel(), arg[i["g"]].full().ravel()
            f = float(arg[i["f"]])
            viol = violation(x, g, *self.bounds)
            key = (max(viol, self.feas_tol), f)
            if np.isfinite(viol) and np.isfinite(f) and (self.best is None or key < self.best[0]):
                self.best = (key, viol, f, x)
        return [0]
