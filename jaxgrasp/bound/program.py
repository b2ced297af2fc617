"""The second-order cone program of :mod:`jaxgrasp.bound` as clarabel data: the decision
vector's layout, the rows cone by cone, and the input checks before any of it."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

import clarabel
import numpy as np
import scipy.sparse as sp

from jaxgrasp.bound.grid import Grid
from jaxgrasp.model.scenario import Scenario

Variant = Literal["const", "vary"]


class _Program:
    """Rows of ``A x + slack = rhs, slack in K`` for clarabel, collected cone by cone."""

    def __init__(self, n_var: int):
        self.n_var = n_var
        self.blocks: list[tuple[str, int, sp.csr_matrix, np.ndarray, str]] = []

    def add(self, kind: str, G: sp.spmatrix, h: np.ndarray, tag: str = "") -> None:
        """Constraint ``h - G x`` in cone ``kind`` ('zero', 'nonneg', 'soc<d>', per block)."""
        self.blocks.append((kind, G.shape[0], sp.csr_matrix(G), np.asarray(h, float), tag))

    def assemble(self):
        A = sp.vstack([b[2] for b in self.blocks]).tocsc()
        rhs = np.concatenate([b[3] for b in self.blocks])
        cones = []
        for kind, m, _, _, _ in self.blocks:
            if kind == "zero":
                cones.append(clarabel.ZeroConeT(m))
            elif kind == "nonneg":
                cones.append(clarabel.NonnegativeConeT(m))
            else:
                d = int(kind[3:])
                cones += [clarabel.SecondOrderConeT(d)] * (m // d)
        return A, rhs, cones

    def offsets(self) -> dict[str, slice]:
        out, i = {}, 0
        for _, m, _, _, tag in self.blocks:
            if tag:
                out[tag] = slice(i, i + m)
            i += m
        return out


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Indices of the decision vector: b (n), c <= sqrt(b) (n), tau (n - 1), a (n - 1), f_p
    (1 or n + 1). tau_k = dt_k / ds_k (s per unit s) and a_k as variables keep every
    coefficient O(1) on the clustered grid (clarabel stalls with a = (b_k+1 - b_k) / (2 ds_k)
    written out)."""

    n: int
    n_f: int

    @property
    def b(self):
        return np.arange(self.n)

    @property
    def c(self):
        return self.n + np.arange(self.n)

    @property
    def tau(self):
        return 2 * self.n + np.arange(self.n - 1)

    @property
    def a(self):
        return 3 * self.n - 1 + np.arange(self.n - 1)

    @property
    def f(self):
        return 4 * self.n - 2 + np.arange(self.n_f)

    @property
    def size(self):
        return 4 * self.n - 2 + self.n_f


def _point_maps(grid: Grid, lay: _Layout) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
    """Sparse maps x -> b, a, f_p at the n + 1 constraint points (rest at both ends)."""
    n, m = grid.n, grid.n + 1
    k = np.arange(n - 1)
    rows = k + 1
    Bm = sp.coo_matrix((np.full(2 * (n - 1), 0.5), (np.r_[rows, rows], np.r_[lay.b[k], lay.b[k + 1]])),
                       shape=(m, lay.size))
    Am = sp.coo_matrix((np.ones(n - 1), (rows, lay.a)), shape=(m, lay.size))
    fcols = np.full(m, lay.f[0]) if lay.n_f == 1 else lay.f
    Fm = sp.coo_matrix((np.ones(m), (np.arange(m), fcols)), shape=(m, lay.size))
    return Bm.tocsr(), Am.tocsr(), Fm.tocsr()


def _b_max(dq: np.ndarray, qdot_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest b allowed by the joint speeds, q'^2 b <= qdot_max^2, and the joint that sets it."""
    lim = np.concatenate([qdot_max, qdot_max]) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        per = np.where(dq**2 > 0, lim / dq**2, np.inf)
    return per.min(-1), per.argmin(-1)


def _add_contact_rows(prog: _Program, scn_num: dict, coef: np.ndarray, Bm, Am, Fm, tag: str = ""):
    """Cones and torsion rows at every constraint point, for maps x -> (b, a, f_p)."""
    m = coef.shape[0]
    mu, c = scn_num["mu_star"], scn_num["torsion"]

    def comp(i):
        """x -> component i at every point, as (G, h) with value = G x + h."""
        G = (sp.diags(coef[:, i, 0]) @ Bm + sp.diags(coef[:, i, 1]) @ Am + sp.diags(coef[:, i, 3]) @ Fm)
        return G.tocsr(), coef[:, i, 2]

    (lTx, hlx), (lTy, hly), (lN, hlN) = comp(0), comp(1), comp(2)
    (rTx, hrx), (rTy, hry), (rN, hrN) = comp(3), comp(4), comp(5)
    (tl, htl), (tr, htr) = comp(6), comp(7)

    def interleave(parts):
        Gs = [p[0] for p in parts]
        hs = [p[1] for p in parts]
        d = len(parts)
        perm = np.arange(d * m).reshape(d, m).T.reshape(-1)
        return sp.vstack(Gs).tocsr()[perm], np.concatenate(hs)[perm]

    # slack = h - G x in SOC3: (mu* f_N, f_Tx, f_Ty) for the left pad, (-mu* f_rN, ...) right
    for side, (N_, Tx, Ty) in (("cone_left", ((mu * lN, mu * hlN), (lTx, hlx), (lTy, hly))),
                               ("cone_right", ((-mu * rN, -mu * hrN), (rTx, hrx), (rTy, hry)))):
        G, h = interleave([N_, Tx, Ty])
        prog.add("soc3", -G, h, side)
    # torsion: c f_lN -+ t_lN >= 0, -c f_rN -+ t_rN >= 0
    G = sp.vstack([c * lN - tl, c * lN + tl]).tocsr()
    prog.add("nonneg", -G, np.r_[c * hlN - htl, c * hlN + htl], "torsion_left")
    G = sp.vstack([-c * rN - tr, -c * rN + tr]).tocsr()
    prog.add("nonneg", -G, np.r_[-c * hrN - htr, -c * hrN + htr], "torsion_right")


def _numbers(scn: Scenario) -> dict[str, Any]:
    """The scenario's numbers the rows use, as host floats (SI units)."""
    f = lambda v: np.asarray(v, dtype=float)
    return {"mu": float(f(scn.mu)), "mu_star": float(f(scn.mu_star)), "torsion": float(f(scn.torsion_coeff)),
            "fp_min": float(f(scn.fp_min)), "fp_max": float(f(scn.fp_max)), "k1": float(f(scn.k1)),
            "qdot_max": f(scn.qdot_max), "mass": float(f(scn.mass))}


def _build(grid: Grid, num: dict, variant: Variant, *, timed: bool, f_fixed: float | None = None,
           weights: np.ndarray | None = None):
    """The SOCP of the module docstring; returns (P, q, A, rhs, cones, layout, program).

    ``timed``: include the segment times (objective sum w_k dt_k); without them the program
    is the pure feasibility problem of a motion at any speed (b = 0 allowed).
    """
    n = grid.n
    lay = _Layout(n=n, n_f=1 if variant == "const" else n + 1)
    prog = _Program(lay.size)
    Bm, Am, Fm = _point_maps(grid, lay)
    I = sp.identity(lay.size, format="csr")
    # rest at both ends, b >= 0, joint speeds at nodes and points
    prog.add("zero", I[[lay.b[0], lay.b[-1]]], np.zeros(2))
    # b_k+1 - b_k = 2 ds_k a_k
    prog.add("zero", I[lay.b[1:]] - I[lay.b[:-1]] - 2.0 * sp.diags(grid.ds) @ I[lay.a], np.zeros(n - 1))
    bmax_n, _ = _b_max(grid.dq_nodes, num["qdot_max"])
    bmax_p, _ = _b_max(grid.dq_points, num["qdot_max"])
    fin_n, fin_p = np.isfinite(bmax_n), np.isfinite(bmax_p)
    prog.add("nonneg", -I[lay.b], np.zeros(n))
    prog.add("nonneg", I[lay.b[fin_n]], bmax_n[fin_n], "joint_nodes")
    prog.add("nonneg", Bm[fin_p], bmax_p[fin_p], "joint_points")
    # f_p bounds (or fixed)
    if f_fixed is not None:
        prog.add("zero", I[lay.f], np.full(lay.n_f, f_fixed))
    else:
        prog.add("nonneg", -I[lay.f], -np.full(lay.n_f, num["fp_min"]), "fp_min")
        prog.add("nonneg", I[lay.f], np.full(lay.n_f, num["fp_max"]), "fp_max")
    _add_contact_rows(prog, num, grid.coef, Bm, Am, Fm)
    q = np.zeros(lay.size)
    if timed:
        # c_k^2 <= b_k:  ||(2 c_k, b_k - 1)|| <= b_k + 1
        k = np.arange(n)
        G = sp.coo_matrix((np.r_[np.ones(n), np.full(n, 2.0), np.ones(n)],
                           (np.r_[3 * k, 3 * k + 1, 3 * k + 2], np.r_[lay.b, lay.c, lay.b])),
                          shape=(3 * n, lay.size))
        prog.add("soc3", -G.tocsr(), np.tile([1.0, 0.0, -1.0], n))
        # tau_k (c_k + c_k+1) >= 2:  ||(2 sqrt(2), tau - u)|| <= tau + u,  u = c_k + c_k+1
        j = np.arange(n - 1)
        r0, r2 = 3 * j, 3 * j + 2
        vals = np.r_[np.ones(n - 1), np.ones(n - 1), np.ones(n - 1), np.ones(n - 1),
                     -np.ones(n - 1), -np.ones(n - 1)]
        rows = np.r_[r0, r0, r0, r2, r2, r2]
        cols = np.r_[lay.tau[j], lay.c[j], lay.c[j + 1], lay.tau[j], lay.c[j], lay.c[j + 1]]
        G = sp.coo_matrix((vals, (rows, cols)), shape=(3 * (n - 1), lay.size))
        h = np.zeros(3 * (n - 1))
        h[3 * j + 1] = 2.0 * math.sqrt(2.0)
        prog.add("soc3", -G.tocsr(), h)
        prog.add("nonneg", -I[lay.c], np.zeros(n))
        q[lay.tau] = grid.ds * (1.0 if weights is None else weights)
    A, rhs, cones = prog.assemble()
    P = sp.csc_matrix((lay.size, lay.size))
    return P, q, A, rhs, cones, lay, prog


def _check(scn: Scenario, variant: str) -> dict:
    """:func:`_numbers` of ``scn``, with ValueError naming the first bad value (before clarabel sees it)."""
    if variant not in ("const", "vary"):
        raise ValueError(f"variant = {variant!r}: expected 'const' or 'vary'")
    num = _numbers(scn)
    for key in ("mu", "mu_star", "fp_min", "fp_max", "k1", "mass"):
        if not math.isfinite(num[key]):
            raise ValueError(f"{scn.source}: {key} = {num[key]!r}: not finite")
    if num["mu"] <= 0:
        raise ValueError(f"{scn.source}: contact.mu = {num['mu']!r}: expected > 0")
    if num["fp_max"] < num["fp_min"]:
        raise ValueError(f"{scn.source}: limits.fp_max = {num['fp_max']!r}: below fp_min = {num['fp_min']!r}")
    if not (np.isfinite(num["qdot_max"]).all() and (num["qdot_max"] >= 0).all()):
        raise ValueError(f"{scn.source}: robots.qdot_max = {num['qdot_max'].tolist()!r}: expected finite, >= 0")
    return num
