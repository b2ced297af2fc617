"""Convex lower bound on t_e* and J* on the fixed path, with the jerk limits dropped (issue 16).

Verscheure et al. (2009): in b(s) = s_dot^2 and a(s) = s_ddot = b'(s)/2 every pad wrench
component is affine in (b, a, 1, f_p) (:func:`jaxgrasp.friction.local_coefficients`), so

* the friction cones |f_T| <= mu* |f_N| are second-order cones,
* the torsion rows |t_N| <= (2/3) mu* R |f_N| and the f_p bounds are linear,
* the joint speeds |q'(s)| sqrt(b) <= qdot_max are the bounds q'(s)^2 b <= qdot_max^2,
* the travel time t_e = int ds / sqrt(b) is SOCP-representable,

and the problem is a second-order cone program, solved here by clarabel. Every plan of the
NLP (:mod:`jaxgrasp.problem`) is feasible for it: the NLP has the same mu* = safety * mu,
its cone rows are the eps-smoothed ones, which lie inside the exact cones used here, and
its jerk limits and the k2 u'u cost are dropped. Its optimum is therefore a lower bound on
the NLP's t_e* and J*, and its primal infeasibility (with clarabel's Farkas certificate,
re-checked here: A'y = 0, rhs'y < 0, y in K*) says that no plan exists on this path at any
speed, exactly when the certificate rests on the rows at the two ends at rest (b = a = 0,
met exactly by every plan), up to the discretisation below otherwise.

Discretisation (``grid`` = n cosine-spaced nodes s_k, :func:`make_grid`): b is piecewise linear in s, so a is
constant on each segment and the segment time 2 ds / (sqrt(b_k) + sqrt(b_k+1)) is exact for
it; the contact rows are imposed at the segment midpoints (b_k + b_k+1)/2, a_k and at the
two ends at rest (b = a = 0, the NLP's boundary conditions), the joint speeds at nodes and
midpoints. This is a consistent discretisation, **not** a certified bound at finite n: its
t_e converges to the continuous bound from above, at second order on the cosine grid
(tests/test_bound.py::test_bound_converges); at the default n = 500 it is ~2e-4 above the
limit (3D1), far below the 15-25 % that the dropped jerk limits are worth.

The J bound (weighted cost 1 + k1 f_p; the k2 u'u term is dropped, so it is a lower bound
only) is not a convex function of (b, f_p): f_p t is bilinear. Two valid relaxations:

* ``const``: J = t_e (1 + k1 f_p) with one f_p; T*(f_p), the SOCP's minimal time at fixed
  f_p, is non-increasing and convex in f_p, which bounds J from below on every bracket of
  f_p values solved (:func:`_const_objective`); a one-dimensional branch and bound refines
  the brackets until the bound is within ``j_rtol`` of the best value found. The result is
  a valid lower bound at any ``j_rtol``.
* ``vary``: the McCormick envelope of f_p tau (tau = dt/ds = 1/sqrt(b)) with f_p >= fp_min
  and tau >= tau* of the minimum-time profile (:func:`_vary_objective`), itself an SOCP.
  It is exact only where f_p = fp_min or the plan runs at minimum time, so it is looser.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Literal

import clarabel
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp

from jaxgrasp import arms, kinematics, problem
from jaxgrasp.scenario import Scenario

Variant = Literal["const", "vary"]

DEFAULT_GRID = 500
"""Nodes of the s-grid; the t_e bound's discretisation error there is ~2e-4 relative (3D1)."""
FEATURE_BATCH = 1024
"""Points per call of the feature program: every grid size shares one compiled program (the
default grid's 1001 points take one call)."""
_JOINTS = tuple(f"joint_{arm}_{i}" for arm in ("left", "right") for i in range(1, 7))


# ---------------------------------------------------------------------------------------
# Model coefficients on the grid
# ---------------------------------------------------------------------------------------


REACH_TOL = 1e-6
"""m: a flange farther than this from its target after FK(IK) is an unreachable pose."""


def _point_data(scn: Scenario, s: jax.Array) -> jax.Array:
    """(45,) point_features at s, then the worst flange position error |FK(q(s)) - target|:
    the closed-form IK clips out-of-reach poses to finite angles, so only FK shows them."""
    ql, qr = arms.joint_path(scn, s)
    Tl, Tr = arms.flange_targets(scn, s)
    err = jnp.maximum(jnp.linalg.norm(kinematics.forward_kinematics(ql)[:3, 3] - Tl[:3, 3]),
                      jnp.linalg.norm(kinematics.forward_kinematics(qr)[:3, 3] - Tr[:3, 3]))
    return jnp.concatenate([problem.point_features(scn, s), err[None]])


@jax.jit
def _features_batch(scn: Scenario, s: jax.Array) -> jax.Array:
    """(B, 45) :func:`_point_data` at every s (one vmapped program)."""
    return jax.vmap(_point_data, in_axes=(None, 0))(scn, s)


def grid_features(scn: Scenario, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q'(s) (B, 12) and the pad-wrench coefficients (B, 8, 4) in [b, a, 1, f_p] at ``s``.

    Calls of one jitted, vmapped program on batches of :data:`FEATURE_BATCH` points (the last
    one padded), so no grid size compiles another. Raises ValueError where a pose is out of
    reach or the model is not finite.
    """
    from jaxgrasp import programs

    s = np.asarray(s, dtype=float)
    size = -(-len(s) // FEATURE_BATCH) * FEATURE_BATCH
    padded = np.concatenate([s, np.full(size - len(s), s[-1])]).reshape(-1, FEATURE_BATCH)
    # labels stripped: scenarios that differ in name or source share the program; stored
    # exported, so a later process skips its trace (~1 s per path shape)
    plain = scn.unlabelled()
    first = (plain, jnp.asarray(padded[0]))
    if programs.enable_persistent_cache() is None:
        call = _features_batch
    else:
        programs.register_pytree_types(Scenario)
        call, _ = programs.exported("bound_features", _features_batch, (), first)
    phi = np.concatenate([np.asarray(call(plain, jnp.asarray(c))) for c in padded])[: len(s)]
    bad = ~np.isfinite(phi).all(-1) | ~(phi[:, -1] <= REACH_TOL)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{scn.source}: path.position = s = {s[i]:.4g}: pose unreachable (flange "
                         f"{phi[i, -1]:.3g} m from its target after IK)")
    return phi[:, :12], phi[:, 12:44].reshape(-1, 8, 4)


_NOT_IN_FEATURES = ("mu", "safety", "fp_min", "fp_max", "jerk_max", "k1", "k2", "qdot_max")
"""Scenario fields the grid's model data do not depend on: a grid serves every value of them
(a bisection on mu evaluates the model once)."""


def _model_key(scn: Scenario) -> tuple:
    """The values of every other field, to refuse a grid made for another scenario."""
    out = []
    for f in dataclasses.fields(scn):
        if f.name not in _NOT_IN_FEATURES:
            v = getattr(scn, f.name)
            out.append((f.name, np.asarray(v).tobytes() if hasattr(v, "shape") else v))
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class Grid:
    """The path sampled for the SOCP: nodes, constraint points and their model data."""

    s: np.ndarray
    """(n,) nodes s_k = (1 - cos(pi k / (n - 1))) / 2, clustered at the ends (see make_grid)."""
    s_points: np.ndarray
    """(n + 1,) contact constraint points: s = 0 (rest), the n - 1 midpoints, s = 1 (rest)."""
    dq_nodes: np.ndarray
    """(n, 12) q'(s) of both arms at the nodes (rad per unit s)."""
    dq_points: np.ndarray
    """(n + 1, 12) q'(s) at the constraint points."""
    coef: np.ndarray
    """(n + 1, 8, 4) pad wrench components (friction.LOCAL_NAMES) in [b, a, 1, f_p]."""
    made_for: tuple
    """The scenario values the model data depend on (:func:`_model_key`)."""

    @property
    def n(self) -> int:
        return len(self.s)

    @property
    def ds(self) -> np.ndarray:
        """(n - 1,) segment lengths."""
        return np.diff(self.s)


def make_grid(scn: Scenario, n: int = DEFAULT_GRID) -> Grid:
    """Evaluate the model on n nodes and the n + 1 constraint points (one JAX call).

    The nodes are cosine-spaced: the joint-speed ceiling is low at the ends (3D1: s_dot <=
    0.05 at s = 0) and the first segment starts at b = 0, so its time 2 ds_0 / sqrt(b_1) is
    an O(ds_0) over-estimate; with ds_0 ~ ds^2 the whole bound converges at second order.
    """
    if not isinstance(n, (int, np.integer)) or n < 3:
        raise ValueError(f"grid = {n!r}: expected an integer >= 3")
    scn = arms.ensure_ik(scn)
    s = 0.5 * (1.0 - np.cos(np.pi * np.arange(int(n)) / (int(n) - 1)))
    s[0], s[-1] = 0.0, 1.0
    pts = np.concatenate([[0.0], 0.5 * (s[1:] + s[:-1]), [1.0]])
    dq, coef = grid_features(scn, np.concatenate([s, pts]))
    return Grid(s=s, s_points=pts, dq_nodes=dq[:n], dq_points=dq[n:], coef=coef[n:], made_for=_model_key(scn))


def _grid_for(scn: Scenario, grid: int | Grid) -> Grid:
    """``grid`` itself when it was made for ``scn``'s model data, a new grid for an int."""
    scn = arms.ensure_ik(scn)
    if not isinstance(grid, Grid):
        return make_grid(scn, grid)
    if grid.made_for != _model_key(scn):
        diff = next(a[0] for a, b in zip(grid.made_for, _model_key(scn)) if a != b)
        raise ValueError(f"{scn.source}: {diff}: differs from the scenario the grid was made for "
                         "(make a new grid: only mu, safety and the limits and weights may change)")
    return grid


# ---------------------------------------------------------------------------------------
# The cone program
# ---------------------------------------------------------------------------------------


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


@dataclasses.dataclass(frozen=True)
class Certificate:
    """clarabel's proof of primal infeasibility, y in K* with A'y = 0 and rhs'y < 0, re-checked."""

    rhs_dot_y: float
    """rhs' y / ||y|| (< 0 for a valid certificate)."""
    residual: float
    """||A' y|| / ||y|| (~0 for a valid certificate)."""
    cone_residual: float
    """Distance of y / ||y|| from the dual cone K* (~0 for a valid certificate)."""
    s: float
    """Path parameter of the contact row with the largest weight in y."""
    row: str
    """That row's family: cone_left, cone_right, torsion_left or torsion_right."""

    @property
    def valid(self) -> bool:
        tol = 1e-6 * max(1.0, -self.rhs_dot_y)
        return self.rhs_dot_y < 0 and self.residual < tol and self.cone_residual < tol


@dataclasses.dataclass(frozen=True)
class _Solve:
    status: str
    x: np.ndarray
    y: np.ndarray
    slack: np.ndarray
    obj: float
    time_s: float
    raw: str


_OPTIMAL = {"Solved", "AlmostSolved"}
_INFEASIBLE = {"PrimalInfeasible", "AlmostPrimalInfeasible"}


CLARABEL_TOL = 1e-7
"""Relative and absolute gap tolerance: at clarabel's default 1e-8 the bound SOCPs end
AlmostSolved after twice the iterations; 1e-7 of t_e is far below the discretisation error."""


def _solve(P, q, A, rhs, cones) -> _Solve:
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_rel = st.tol_gap_abs = CLARABEL_TOL
    t0 = time.perf_counter()
    sol = clarabel.DefaultSolver(P, q, A, rhs, cones, st).solve()
    dt = time.perf_counter() - t0
    raw = str(sol.status).split(".")[-1]
    status = "optimal" if raw in _OPTIMAL else "infeasible" if raw in _INFEASIBLE else "failed"
    return _Solve(status, np.asarray(sol.x), np.asarray(sol.z), np.asarray(sol.s), float(sol.obj_val), dt, raw)


def _dual_cone_residual(prog: _Program, y: np.ndarray) -> float:
    """How far y is from K* (zero cone: free; R+: y >= 0; SOC: ||y_1:|| <= y_0)."""
    worst, i = 0.0, 0
    for kind, m, _, _, _ in prog.blocks:
        w = y[i:i + m]
        if kind == "nonneg":
            worst = max(worst, float(np.max(-w, initial=0.0)))
        elif kind.startswith("soc"):
            v = w.reshape(-1, int(kind[3:]))
            worst = max(worst, float(np.max(np.linalg.norm(v[:, 1:], axis=1) - v[:, 0], initial=0.0)))
        i += m
    return worst


def _certificate(A, rhs, prog: _Program, grid: Grid, y: np.ndarray) -> Certificate:
    """Re-check clarabel's Farkas vector y and locate it on the path."""
    ny = max(np.linalg.norm(y), 1e-300)
    res = float(np.linalg.norm(A.T @ y) / ny)
    val = float(rhs @ y / ny)
    cone_res = _dual_cone_residual(prog, y) / ny
    # heaviest tagged block entry -> its constraint point
    best, where = -1.0, ("", 0.0)
    for tag, sl in prog.offsets().items():
        if not tag.startswith(("cone", "torsion")):
            continue                                  # locate the proof on the contact rows
        w = np.abs(y[sl])
        if w.size == 0 or w.max() <= best:
            continue
        best = float(w.max())
        i = int(w.argmax())
        m = grid.n + 1
        if tag.startswith("cone"):
            s = grid.s_points[i // 3]
        elif tag.startswith("torsion"):
            s = grid.s_points[i % m]
        else:
            s = grid.s_points[i % m]
        where = (tag, float(s))
    return Certificate(rhs_dot_y=val, residual=res, cone_residual=cone_res, s=where[1], row=where[0])


# ---------------------------------------------------------------------------------------
# Result
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class BoundResult:
    """The SOCP bound of one scenario and variant (SI units)."""

    status: str
    """'optimal', 'infeasible' (no plan at any speed on this path, with ``certificate``) or 'failed'."""
    message: str
    """One line: what decided the status."""
    variant: str
    grid: int
    """Nodes of the s-grid."""
    mu: float
    """Raw friction coefficient of the scenario (mu* = safety mu in the constraints)."""
    t_e: float
    """s, lower bound on the NLP's minimal time (no weights); inf when infeasible."""
    objective: float
    """Lower bound on the NLP's J = int (1 + k1 f_p + k2 u'u) dt (k2 term dropped)."""
    s: np.ndarray
    """(n,) nodes."""
    b: np.ndarray
    """(n,) s_dot^2 of the minimum-time profile at the nodes (1/s^2)."""
    b_max: np.ndarray
    """(n,) joint-speed ceiling min_i qdot_max_i^2 / q_i'(s)^2 at the nodes (1/s^2; inf: none)."""
    a: np.ndarray
    """(n - 1,) s_ddot on each segment (1/s^2)."""
    s_points: np.ndarray
    """(n + 1,) contact constraint points (0, midpoints, 1)."""
    f_p: np.ndarray
    """(n + 1,) N, f_p of the minimum-time solution at the constraint points."""
    binding: dict[str, list[list[float]]]
    """Where each constraint family binds on the minimum-time profile: name -> [s_lo, s_hi]
    ranges (joint_left_3, cone_right, torsion_left, fp_max, ...)."""
    solve_time_s: float
    """Total clarabel time of every SOCP solved for this result."""
    n_solves: int
    certificate: Certificate | None = None
    """Farkas certificate when status is 'infeasible'."""
    f_p_objective: float = float("nan")
    """N, const: f_p of the best point of the J branch and bound."""

    def to_json(self) -> dict[str, Any]:
        """The record of the command line (``--json``)."""
        out = {"status": self.status, "message": self.message, "variant": self.variant, "grid": self.grid,
               "mu": self.mu, "t_e": self.t_e, "objective": self.objective,
               "solve_time_s": self.solve_time_s, "n_solves": self.n_solves, "binding": self.binding,
               "profiles": {"s": self.s.tolist(), "b": self.b.tolist(), "b_max": self.b_max.tolist(), "a": self.a.tolist(),
                            "s_points": self.s_points.tolist(), "f_p": self.f_p.tolist()}}
        if self.certificate is not None:
            out["certificate"] = dataclasses.asdict(self.certificate)
        return out


def _ranges(s: np.ndarray, mask: np.ndarray, ds: float) -> list[list[float]]:
    """Merge the masked points of ``s`` into [lo, hi] ranges (gaps > 1.5 ds split them)."""
    pts = np.sort(s[mask])
    if pts.size == 0:
        return []
    out, lo, prev = [], pts[0], pts[0]
    for v in pts[1:]:
        if v - prev > 1.5 * ds:
            out.append([float(lo), float(prev)])
            lo = v
        prev = v
    out.append([float(lo), float(prev)])
    return out


def _binding(sol: _Solve, prog: _Program, grid: Grid, num: dict, variant: Variant) -> dict[str, list]:
    """Active constraint families of an optimal solution: a row is active where its dual
    exceeds its slack (strict complementarity at the interior-point solution: the active
    rows have slack ~ mu / dual, the inactive ones a dual ~ mu / slack)."""
    offs = prog.offsets()
    sl, y = sol.slack, sol.y
    ds = float(grid.ds.max())
    m = grid.n + 1
    out: dict[str, list] = {}
    for side in ("left", "right"):
        z, w = sl[offs[f"cone_{side}"]].reshape(m, 3), y[offs[f"cone_{side}"]].reshape(m, 3)
        gap = z[:, 0] - np.hypot(z[:, 1], z[:, 2])
        out[f"cone_{side}"] = _ranges(grid.s_points, w[:, 0] > gap, ds)
        z, w = sl[offs[f"torsion_{side}"]].reshape(2, m), y[offs[f"torsion_{side}"]].reshape(2, m)
        out[f"torsion_{side}"] = _ranges(grid.s_points, (w > z).any(0), ds)
    s_all, j_all = [], []
    for tag, where, dq in (("joint_nodes", grid.s, grid.dq_nodes), ("joint_points", grid.s_points, grid.dq_points)):
        bmax, joint = _b_max(dq, num["qdot_max"])
        fin = np.isfinite(bmax)
        act = np.zeros(len(where), bool)
        act[fin] = y[offs[tag]] > sl[offs[tag]]
        act[[0, -1]] = False
        s_all.append(where[act])
        j_all.append(joint[act])
    s_all, j_all = np.concatenate(s_all), np.concatenate(j_all)
    for j, name in enumerate(_JOINTS):
        r = _ranges(s_all, j_all == j, ds)
        if r:
            out[name] = r
    for tag in ("fp_min", "fp_max"):
        if tag in offs:
            a = y[offs[tag]] > sl[offs[tag]]
            out[tag] = (_ranges(grid.s_points, a, ds) if variant == "vary" else ([[0.0, 1.0]] if a.any() else []))
    return {k: v for k, v in out.items() if v}


# ---------------------------------------------------------------------------------------
# Public entry points
# ---------------------------------------------------------------------------------------


def _check(scn: Scenario, variant: str) -> dict:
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


def feasible(scn: Scenario, grid: Grid) -> tuple[bool, float, Certificate | None]:
    """Whether some motion at any speed meets every contact row on the grid (the pure
    feasibility SOCP, b = 0 allowed; f_p = fp_max is always best, so both variants agree).
    Returns (feasible, clarabel time, certificate when infeasible)."""
    num = _check(scn, "const")
    P, q, A, rhs, cones, _lay, prog = _build(grid, num, "const", timed=False)
    sol = _solve(P, q, A, rhs, cones)
    if sol.status == "infeasible":
        return False, sol.time_s, _certificate(A, rhs, prog, grid, sol.y)
    if sol.status == "failed":
        raise RuntimeError(f"{scn.source}: feasibility SOCP failed ({sol.raw})")
    return True, sol.time_s, None


def min_time(scn: Scenario, grid: Grid, variant: Variant = "const", f_fixed: float | None = None,
             weights: np.ndarray | None = None) -> tuple[_Solve, Any, _Layout, _Program]:
    """One timed SOCP: min sum w_k dt_k (w = 1: the minimum time)."""
    num = _check(scn, variant)
    P, q, A, rhs, cones, lay, prog = _build(grid, num, variant, timed=True, f_fixed=f_fixed, weights=weights)
    return _solve(P, q, A, rhs, cones), (A, rhs), lay, prog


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


def bound(scn: Scenario, variant: Variant = "const", grid: int | Grid = DEFAULT_GRID, *,
          objective: bool = True, j_rtol: float = 1e-4, max_solves: int = 40) -> BoundResult:
    """The SOCP lower bounds on t_e* and J* of ``scn`` (module docstring).

    ``objective=False`` skips the J bound (its extra SOCPs). Raises ValueError for bad input
    (unknown variant, non-finite numbers, an unreachable path); an infeasible problem is a
    result with status 'infeasible', never an exception.
    """
    num = _check(scn, variant)
    g = _grid_for(scn, grid)
    n = g.n
    nan_n = np.full(n, np.nan)
    bmax = _b_max(g.dq_nodes, num["qdot_max"])[0]

    def empty(status, message, t_e, spent, solves, cert=None):
        return BoundResult(status=status, message=message, variant=variant, grid=n, mu=num["mu"],
                           t_e=t_e, objective=t_e, s=g.s, b=nan_n, b_max=bmax, a=nan_n[:-1], s_points=g.s_points,
                           f_p=np.full(n + 1, np.nan), binding={}, solve_time_s=spent, n_solves=solves,
                           certificate=cert)

    for where, dq in ((g.s[1:-1], g.dq_nodes[1:-1]), (g.s_points[1:-1], g.dq_points[1:-1])):
        ceil, joint = _b_max(dq, num["qdot_max"])
        if (ceil <= 0.0).any():
            i = int(np.flatnonzero(ceil <= 0.0)[0])
            return empty("infeasible", f"{_JOINTS[joint[i]]} must move at s = {where[i]:.4g} but its "
                         f"qdot_max is {num['qdot_max'][joint[i] % 6]:g} rad/s: the path cannot be "
                         "travelled in finite time", math.inf, 0.0, 0)
    ok, spent, cert = feasible(scn, g)
    if not ok:
        msg = (f"no motion at any speed holds the box (clarabel certificate: {cert.row} at s = {cert.s:.4g}, "
               f"rhs'y = {cert.rhs_dot_y:.3g}, |A'y| = {cert.residual:.1e})")
        return empty("infeasible", msg, math.inf, spent, 1, cert)
    sol, (A, rhs), lay, prog = min_time(scn, g, variant)
    spent += sol.time_s
    solves = 2
    if sol.status == "infeasible":
        cert = _certificate(A, rhs, prog, g, sol.y)
        msg = (f"the box can be held only at rest somewhere (joint-speed limits or contact rows force "
               f"s_dot = 0; clarabel certificate: {cert.row} at s = {cert.s:.4g})")
        return empty("infeasible", msg, math.inf, spent, solves, cert)
    if sol.status == "failed":
        return empty("failed", f"clarabel ended {sol.raw}", math.nan, spent, solves)
    x = sol.x
    b = np.maximum(x[lay.b], 0.0)
    a = x[lay.a]
    f = x[lay.f] if variant == "vary" else np.full(n + 1, x[lay.f][0])
    t_e = float(np.sum(g.ds * x[lay.tau]))
    J, f_obj = math.nan, math.nan
    if objective:
        if variant == "const":
            J, f_obj, k, dt = _const_objective(scn, g, num, t_e, j_rtol, max_solves)
        else:
            J, dt = _vary_objective(scn, g, num, g.ds * x[lay.tau])
            k = 1
        spent += dt
        solves += k
    return BoundResult(status="optimal", message=f"clarabel {sol.raw}", variant=variant, grid=n, mu=num["mu"],
                       t_e=t_e, objective=float(J), s=g.s, b=b, b_max=bmax, a=a, s_points=g.s_points, f_p=f,
                       binding=_binding(sol, prog, g, num, variant), solve_time_s=spent, n_solves=solves,
                       f_p_objective=float(f_obj))


def min_mu(scn: Scenario, grid: int | Grid = DEFAULT_GRID, *, lo: float = 1e-3, hi: float = 2.0,
           tol: float = 1e-5) -> tuple[float, float]:
    """Smallest raw mu for which some motion holds the box on this path (any speed), by
    bisection on the feasibility SOCP; below it clarabel certifies infeasibility.

    The pad wrench coefficients do not depend on mu, so the grid is evaluated once.
    Returns (mu_min, total clarabel time); mu_min is inf when ``hi`` is infeasible.
    """
    g = _grid_for(scn, grid)
    spent = 0.0

    def ok(mu):
        nonlocal spent
        f, t, _ = feasible(scn.replace(mu=mu), g)
        spent += t
        return f

    if not ok(hi):
        return math.inf, spent
    if ok(lo):
        return lo, spent
    # holding the box at rest at the ends usually decides it (3D1: both give 0.2204): a
    # bracket of +-0.1 % around the static certificate's mu saves most bisection steps
    from jaxgrasp.certificate import static_certificate

    mu_rest = float(static_certificate(scn).mu_needed)
    if math.isfinite(mu_rest) and lo < mu_rest * (1 - 1e-3) and mu_rest * (1 + 1e-3) < hi:
        if ok(mu_rest * (1 + 1e-3)):
            hi = mu_rest * (1 + 1e-3)
            if not ok(mu_rest * (1 - 1e-3)):
                lo = mu_rest * (1 - 1e-3)
        else:
            lo = mu_rest * (1 + 1e-3)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi, spent


def sweep_min_mu(scn: Scenario, grid: int = DEFAULT_GRID, tol: float = 1e-5) -> dict[str, Any]:
    """For the sweep (called by its lead, not from here): the SOCP's minimal mu of ``scn``,
    the same for both variants (f_p = fp_max is always best for feasibility), whatever mu
    range is swept. No plan exists below it, so an NLP bisection needs only
    [min_mu_bound, first feasible swept mu]; on 3D1 the NLP's own minimum lies within 2e-3
    of it (tests/test_bound.py::test_min_mu_matches_sweep)."""
    m, t = min_mu(scn, grid, tol=tol)
    return {"min_mu_bound": m if math.isfinite(m) else None, "grid": int(grid), "solve_time_s": t}


@dataclasses.dataclass(frozen=True)
class FrontPoint:
    """One point of the bound's time-squeeze front: the least t_e with f_p <= fp_max."""

    fp_max: float
    """N, the epsilon of the epsilon-constraint f_p(t) <= fp_max (both variants)."""
    t_e: float
    """s, minimum-time bound under it (inf when no motion holds the box)."""
    slope: float
    """s/N, d t_e / d fp_max from the duals of the fp_max rows (<= 0)."""
    status: str


def front(scn: Scenario, fp_max_values, grid: int | Grid = DEFAULT_GRID) -> list[FrontPoint]:
    """The bound's own Pareto front of t_e against the squeeze-force cap f_p,max (issue 16):
    one minimum-time SOCP per cap, on one grid (the model data do not depend on fp_max).

    A cap on f_p(t) binds both variants alike (f_p = cap is always best for the contact
    rows), so this front lies below both NLP fronts. The slope is the sensitivity of the
    optimal value to the right-hand side of the fp_max rows, -sum of their duals.
    """
    g = _grid_for(scn, grid)
    out = []
    for cap in fp_max_values:
        sc = scn.replace(fp_max=float(cap))
        sol, _, _, prog = min_time(sc, g, "vary")
        if sol.status != "optimal":
            out.append(FrontPoint(float(cap), math.inf if sol.status == "infeasible" else math.nan,
                                  math.nan, sol.status))
            continue
        slope = -float(np.sum(sol.y[prog.offsets()["fp_max"]]))
        out.append(FrontPoint(float(cap), float(np.sum(g.ds * sol.x[_Layout(g.n, g.n + 1).tau])), slope, "optimal"))
    return out


# ---------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------


def plot_bound(scn: Scenario, res: BoundResult, out) -> None:
    """b(s) against the joint-speed ceiling, s_ddot(s) and f_p(s), binding ranges shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True, constrained_layout=True)
    ax[0].plot(res.s, res.b, label="b = s_dot^2 (bound)")
    ax[0].plot(res.s, np.where(np.isfinite(res.b_max), res.b_max, np.nan), "k:", label="joint-speed ceiling")
    ax[0].set(ylabel="1/s^2", ylim=(0, 1.2 * np.nanmax(res.b) if np.isfinite(res.b).any() else 1),
              title=f"{scn.name} {res.variant}: t_e >= {res.t_e:.4g} s, J >= {res.objective:.5g}")
    ax[0].legend(fontsize=8)
    ax[1].step(res.s[:-1], res.a, where="post")
    ax[1].set(ylabel="s_ddot [1/s^2]")
    ax[2].plot(res.s_points, res.f_p)
    ax[2].set(xlabel="s", ylabel="f_p [N]")
    colours = {"cone": "tab:red", "torsion": "tab:purple", "joint": "tab:green", "fp": "tab:orange"}
    for name, ranges in res.binding.items():
        c = colours[name.split("_")[0]]
        for lo, hi in ranges:
            ax[0].axvspan(lo - 1e-3, hi + 1e-3, color=c, alpha=0.15, lw=0)
    ax[0].text(0.01, 0.02, "shaded: green joint speed, red cone, purple torsion, orange f_p bound",
               transform=ax[0].transAxes, fontsize=7)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def format_result(scn: Scenario, res: BoundResult, mu_min: float | None) -> str:
    """The lines the command line prints."""
    lines = [f"{scn.name}  variant={res.variant}  grid={res.grid}  mu={res.mu:g}",
             f"status: {res.status} ({res.message})"]
    if res.status == "optimal":
        lines += [f"  t_e bound (minimum time)            {res.t_e:12.6g} s",
                  f"  J bound (k2 term dropped)           {res.objective:12.6g}"]
        for name, ranges in res.binding.items():
            span = sum(hi - lo for lo, hi in ranges)
            first = ", ".join(f"[{lo:.3f}, {hi:.3f}]" for lo, hi in ranges[:4])
            more = f" (+{len(ranges) - 4} more)" if len(ranges) > 4 else ""
            lines.append(f"  binds: {name:<16s} {len(ranges):3d} ranges, span {span:.3f}: {first}{more}")
    if mu_min is not None:
        lines.append(f"  minimal mu (no plan below, certified) {mu_min:.5f}")
    lines.append(f"  {res.n_solves} SOCPs, clarabel {res.solve_time_s:.3f} s")
    return "\n".join(lines)


def gap_record(res: BoundResult, t_e: float, objective: float) -> dict[str, Any]:
    """A plan's gap to its bound: (t_e - t_bound) / t_bound and (J - J_bound) / J_bound."""
    rel = lambda v, lb: (v - lb) / lb if math.isfinite(lb) and lb > 0 else math.nan
    return {"status": res.status, "grid": res.grid, "t_e": res.t_e, "objective": res.objective,
            "gap_t_e": rel(float(t_e), res.t_e), "gap_objective": rel(float(objective), res.objective),
            "solve_time_s": res.solve_time_s}


def format_gap(rec: dict[str, Any]) -> str:
    """One line for a plan's gap record."""
    if rec["status"] != "optimal":
        return f"  SOCP bound: {rec['status']}"
    return (f"  SOCP bound (grid {rec['grid']}): t_e >= {rec['t_e']:.5g} s (plan {100 * rec['gap_t_e']:+.2f} %), "
            f"J >= {rec['objective']:.6g} (plan {100 * rec['gap_objective']:+.2f} %), "
            f"clarabel {rec['solve_time_s']:.2f} s")


def main(argv: list[str] | None = None) -> int:
    """``python -m jaxgrasp.bound SCENARIO [--variant const|vary] [--mu X] [--grid n]
    [--min-mu] [--json OUT] [--plot OUT.png]``: 0 bound found, 1 infeasible or failed, 2 bad input."""
    import argparse
    import json
    import sys
    from pathlib import Path

    from jaxgrasp import outcome
    from jaxgrasp.provenance import provenance
    from jaxgrasp.scenario import ScenarioError, bundled_path, load_scenario

    ap = argparse.ArgumentParser(prog="python -m jaxgrasp.bound", description=__doc__.split("\n")[0])
    ap.add_argument("scenario", help="TOML file or bundled name (3D1, 3D2, 6D1, 6D2)")
    ap.add_argument("--variant", choices=("const", "vary"), default="const")
    ap.add_argument("--mu", type=str, help="raw friction coefficient (replaces the scenario's)")
    ap.add_argument("--grid", type=str, default=str(DEFAULT_GRID), help=f"s-grid nodes (default {DEFAULT_GRID})")
    ap.add_argument("--min-mu", action="store_true", help="also the minimal mu by bisection on the SOCP")
    ap.add_argument("--json", type=Path, help="write the result as JSON")
    ap.add_argument("--plot", type=Path, help="write the profiles and binding constraints (PNG)")
    args = ap.parse_args(argv)
    try:
        scn = arms.resolve_ik(load_scenario(bundled_path(args.scenario)))   # reachable, non-singular
        if args.mu is not None:
            try:
                mu = float(args.mu)
            except ValueError:
                mu = math.nan
            if not (math.isfinite(mu) and mu > 0):
                raise ValueError(f"--mu = {args.mu!r}: expected a finite number > 0")
            scn = scn.replace(mu=mu)
        try:
            n = int(args.grid)
        except ValueError:
            n = -1
        if n < 3:
            raise ValueError(f"--grid = {args.grid!r}: expected an integer >= 3")
        grid = make_grid(scn, n)
        res = bound(scn, args.variant, grid)
        m = min_mu(scn, grid)[0] if args.min_mu else None
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_result(scn, res, m))
    if args.json:
        rec = {"scenario": scn.name, "source": scn.source, "solver": f"clarabel {clarabel.__version__}",
               "jaxgrasp": provenance(), **res.to_json()}
        if args.min_mu:
            rec["min_mu"] = m
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(outcome.json_safe(rec), indent=1, allow_nan=False))
        except OSError as exc:
            print(f"error: {args.json}: cannot write: {exc.strerror or exc}", file=sys.stderr)
            return 2
    if args.plot and res.status == "optimal":
        plot_bound(scn, res, args.plot)
    if res.status != "optimal":
        print(outcome.status_line("jaxgrasp.bound", res.status, res.message), file=sys.stderr)
        return 1
    return 0


__all__ = [
    "DEFAULT_GRID",
    "BoundResult",
    "Certificate",
    "FrontPoint",
    "Grid",
    "bound",
    "feasible",
    "format_gap",
    "front",
    "gap_record",
    "make_grid",
    "min_mu",
    "min_time",
    "sweep_min_mu",
]


if __name__ == "__main__":
    import sys

    sys.exit(main())
