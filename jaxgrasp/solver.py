"""Augmented-Lagrangian solver for stage-structured NLPs (direct collocation / shooting).

The problem
-----------
Stage vectors w_0..w_N (each of width n) and global variables p (width n_p):

    min   sum_k node_cost_k(w_k, p) + sum_k link_cost_k(w_k, w_{k+1}, p)
    s.t.  node_eq_k(w_k, p) = 0,            node_ineq_k(w_k, p) <= 0            k = 0..N
          link_eq_k(w_k, w_{k+1}, p) = 0,   link_ineq_k(w_k, w_{k+1}, p) <= 0   k = 0..N-1
          w_ki fixed where ``fixed`` is True (boundary conditions, eliminated controls)

Node terms (the expensive path constraints) are differentiated over (w_k, p) only; link
terms (the dynamics) over (w_k, w_{k+1}, p).

The method
----------
* Outer loop: augmented Lagrangian with one penalty rho (ALGENCAN-style safeguards):
  multipliers are updated by the first-order rule and clipped to [-lam_max, lam_max]
  (inequality ones to [0, lam_max]); rho grows by ``rho_growth`` whenever the infeasibility
  did not fall by ``feas_decrease``. The inner tolerance tightens with the outer progress.
  Equalities always carry the quadratic (PHR) term lam c + rho/2 c^2. Inequalities g <= 0
  are treated in two phases:

  1. PBM (Ben-Tal and Zibulevsky's penalty/barrier multiplier method, as in PENNON): the
     term (mu/rho) phi(rho g) with phi(t) = -log(1 - t) up to t = 1/2 and its quadratic
     extension beyond. It is C2, so the inner problems have no kinks and Newton converges
     in a few steps each; multipliers update multiplicatively (mu phi'(rho g)) from
     ``mu_init``. On the campaign problems this phase needs 45-65 Newton steps in all,
     against 300-500 for PHR.
  2. PHR (Powell-Hestenes-Rockafellar, rho/2 max(0, g + mu/rho)^2), the fallback: if the
     PBM phase fails in any way (its penalty term is weak where mu is small, and a large
     rho0 can diverge) or exceeds ``pbm_budget`` Newton steps, PBM starts once more from the
     initial point with the penalty ``pbm_retry_rho0``; if that fails too, the solve starts
     again from the initial point with PHR and zero multipliers (thousands of Newton steps
     on the campaign problems). ``pbm_first=0`` runs PHR alone.
* Inner loop: Newton's method on the augmented Lagrangian L_A. Its exact (generalised)
  Hessian is assembled from per-stage Hessians (``jax.hessian`` of each stage's L_A term,
  vmapped over stages; with ``convexify`` negative stage eigenvalues are flipped; with
  ``second_order=False`` only the cost's Hessian is formed, Gauss-Newton in the
  constraints) into the arrowhead block-tridiagonal form of :mod:`jaxgrasp.blocktri` and
  factorised by a block Cholesky sweep; a Levenberg-Marquardt trust region (ratio test on
  L_A) globalises the step. The stage derivatives are formed at each trial point, and the
  forward pass that forms them gives L_A there for the ratio test: an accepted trial's
  derivatives serve the next step, so a Newton step costs one derivative evaluation and no
  separate one of L_A.
* Termination on the KKT residuals of the original problem: primal feasibility,
  stationarity of the Lagrangian over the free variables, complementarity, for the
  updated multipliers or for their copy with the multipliers of slack rows zeroed
  (``clean_kkt``), whichever passes. After each
  inner solve one ``jax.vjp`` of the stage functions gives the constraints (for the
  multiplier update) and the pullback that turns the updated multipliers into the
  Lagrangian's gradient.
* One ``lax.while_loop`` over a named outer state containing one inner ``lax.while_loop``;
  everything jit-compiles once and vmaps over any batch of parameters.

Statuses: CONVERGED, MAX_ITERATIONS, INFEASIBLE (the penalty reached ``rho_max`` with the
infeasibility stalled: a stationary point of the infeasibility), NONFINITE.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, Callable

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxgrasp.blocktri import bordered_solve


class Status(enum.IntEnum):
    """Solver outcome; ``Status(code).message`` explains it."""

    CONVERGED = 0
    MAX_ITERATIONS = 1
    INFEASIBLE = 2
    NONFINITE = 3

    @property
    def message(self) -> str:
        return _MESSAGES[self]

    @property
    def label(self) -> str:
        return self.name.lower()


_MESSAGES = {
    Status.CONVERGED: "converged: KKT residuals below tolerance",
    Status.MAX_ITERATIONS: "stopped: maximum number of outer iterations reached",
    Status.INFEASIBLE: "infeasible: penalty at its maximum and constraint violation stalled",
    Status.NONFINITE: "failed: non-finite values in the iterates or derivatives",
}


def _static(default: Any):
    return dataclasses.field(default=default, metadata=dict(static=True))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Tolerances and safeguards of the augmented-Lagrangian solver.

    Residuals are measured on the problem as scaled by its builder (see problem.py): the
    constraints in units of their reference values, the objective divided by its reference.
    """

    tol_primal: float = 1e-8
    """Max |eq| and max(ineq, 0) at convergence."""
    tol_dual: float = 1e-6
    """Max |grad of the Lagrangian| over free variables at convergence."""
    s_max: float = 100.0
    """Stationarity is tested as dual <= tol_dual max(s_max, mean |multiplier|) / s_max
    (IPOPT's s_d scaling)."""
    tol_compl: float = 1e-7
    """Max |min(-ineq, multiplier)| at convergence."""
    rho0: float = 10.0
    """Initial penalty."""
    rho_max: float = 1e9
    """Largest penalty; reaching it with stalled infeasibility means INFEASIBLE."""
    rho_growth: float = 10.0
    """Penalty growth factor."""
    feas_decrease: float = 0.25
    """Required relative decrease of the infeasibility per outer iteration."""
    feas_primal: float = 0.0
    """> 0.5: the penalty's progress test measures the constraint violation alone, instead
    of ALGENCAN's max(|c|, |max(g, -mu/rho)|), whose complementarity part falls only as
    fast as the multipliers of inactive rows shrink."""
    lam_max: float = 1e12
    """Multiplier safeguard bound."""
    inner_tol0: float = 1e-2
    """Inner gradient tolerance at the first outer iteration."""
    reg_min: float = 1e-10
    """Smallest Levenberg shift."""
    prox: float = 1e-4
    """Proximal weight: each inner problem adds prox/2 |z - z_outer|^2 (proximal method of
    multipliers), which gives curvature to the directions the cost and the active
    constraints leave flat; it vanishes as the outer iterates converge."""
    prox_decay: float = 0.1
    """Factor on the proximal weight after each settled inner solve: the proximal term
    sigma (z - z_outer) enters the Lagrangian's gradient at the inner solution, so it must
    vanish for the stationarity residual to reach its tolerance."""
    prox_min: float = 1e-12
    """Smallest proximal weight."""
    reg_max: float = 1e8
    """Largest Levenberg shift before the inner solve gives up."""
    reg_shrink: float = 5.0
    """Factor by which the Levenberg shift shrinks after a step whose ratio exceeds 0.75."""
    tr_accept: float = 1e-4
    """Smallest ratio of actual to predicted decrease for a Newton step to be accepted."""
    curvature: float = 1.0
    """Weight of the constraint-curvature term of the Newton model (1 exact, 0 Gauss-Newton)."""
    second_order: bool | None = _static(None)
    """False: the Newton model carries no constraint curvature at all and only the cost's
    Hessian is formed (Gauss-Newton in the constraints). Static: it removes the
    second-order pass over the stage functions from the compiled program. None: True in
    :func:`solve_nlp`; the planner picks False for both formulations. For the full one
    (joint angles through RK4 of J^-1 xi) the exact second derivatives are what made it
    compile slowly; for the reduced one Gauss-Newton took the eight campaign cases 8 %
    fewer Newton steps than the exact curvature (524 against 568 in all, N = 100, M = 4,
    2 passes, mu_init 1.0; the exact stage Hessians are indefinite and needed Levenberg
    shifts), each step ~1.6 ms cheaper."""
    convexify: float = 0.0
    """> 0.5: absolute-eigenvalue projection of each stage's non-Gauss-Newton Hessian part."""
    reg_reset: float = 1.0
    """Largest Levenberg shift an inner solve starts from (the previous one's is carried below it)."""
    grow_unsolved: float = 0.0
    """> 0.5: grow the penalty and tighten the inner tolerance even after an inner solve that
    stopped at max_inner (the former behaviour)."""
    inner_tol_factor: float = 0.3
    """Factor on the inner tolerance after each solved inner problem."""
    pass_gain: float = 1e-3
    """An active-set pass is kept (and another one made) only if it lowers the regularised
    model by this fraction of its current value."""
    model_passes: float = 2.0
    """Active-set passes on the piecewise-quadratic model per Newton step (1: plain Newton).
    More passes take fewer Newton steps but each pass costs a factorisation and a segment
    search. Timed on the eight campaign cases (N = 100, M = 4, this project's 2-core CPU,
    median of 4 solves each): 1, 2 and 3 passes took 2.84, 2.69 and 3.02 s in all, for
    819, 535 and 465 Newton steps. (An earlier tuning by Newton steps alone had picked 3.)"""
    segment_steps: int = _static(12)
    """Step lengths 1, 1/2, ..., tried on each active-set pass's segment (static: a vmap width)."""
    segment_first: int = _static(3)
    """The segment search evaluates the first this many step lengths, and the rest only when
    the shortest of those is the best (static). ``segment_first`` >= ``segment_steps``
    evaluates all at once, as before."""
    pbm_first: float = 1.0
    """> 0.5: start with the penalty/barrier multiplier (PBM) term for the inequality rows
    and fall back to PHR from the initial point if that phase fails (see the module
    docstring); 0: PHR only."""
    pbm_rho0: float = 1000.0
    """Initial penalty of the PBM phase."""
    pbm_inner_tol0: float = 0.1
    """Initial inner tolerance of the PBM phase."""
    mu_init: float = 0.5
    """Initial multiplier of every inequality row in the PBM phase (it must be positive).
    With the other defaults: 1.0 failed its PBM phase at mu = 0.695 in a scan of 64 mu over
    0.4-0.7 (3D1 vary, N = 100, M = 4; the PHR fallback then took 6,869 Newton steps),
    while 0.1 and 0.2 lead the node-only N = 20 3D1 const problem to a worse local optimum
    (J 1209.56 against 1184.84; IPOPT 1187.95). 0.3 and 0.5 avoid both: the scan's worst
    problem takes 81 and 94 steps."""
    pbm_budget: int = 400
    """Newton iterations the PBM phase may take before the solve falls back to PHR."""
    pbm_retry_rho0: float = 100.0
    """A PBM phase that fails (or runs over ``pbm_budget``) is tried once more from the
    initial point with this initial penalty before the PHR fallback (<= 0: straight to PHR).
    PHR from the initial point takes thousands of Newton steps where PBM takes ~70 (6,869
    in a case of session 6), and in a vmapped batch every problem waits for the slowest; the
    PBM failures seen were fragile (a change of any one setting, or the rounding of a
    vmapped program, avoided them), and 100 was the PBM penalty of sessions 3-5."""
    pbm_mu_ratio: float = 0.2
    """PBM multipliers shrink by at most this factor per update (0: no limit). A row far
    inside its bound would otherwise lose a factor 1 - rho g per update (hundreds at
    rho = 1e4) and, when a later iterate violates it, resist only with strength mu rho:
    at N = 100 this limit took 3D1 vary from 169 to 82 Newton iterations."""
    clean_kkt: float = 1.0
    """> 0.5: the convergence test also tries the multipliers with the inequality ones of
    rows slacker than their multiplier (-g > mu) set to zero, and accepts the pair that
    passes (a KKT pair like any other: its stationarity is measured with those zeros).
    The PBM multipliers of inactive rows only shrink by ``pbm_mu_ratio`` per update, and
    otherwise the last outer iterations are spent driving min(-g, mu) below ``tol_compl``."""
    max_outer: int = 80
    """Outer (multiplier) iterations (traced: changing it does not recompile)."""
    max_inner: int = 100
    """Newton iterations per outer iteration (traced)."""
    verbose: int = _static(0)
    """Print one line per outer iteration (jax.debug.print; for diagnosis)."""


StageFn = Callable[..., tuple[jax.Array, jax.Array, jax.Array]]


@dataclasses.dataclass(frozen=True)
class StagewiseNLP:
    """Shapes and stage functions of a stage-structured NLP (static, hashable by identity).

    ``node_fn(w_k, p, data_k, params) -> (cost, eq (m_eq,), ineq)`` for k = 0..N
    (``data`` is a pytree of per-node arrays with leading axis N+1);
    ``link_fn(w_k, w_k1, p, data_k, params) -> (cost, eq (l_eq,), ineq (l_in,))`` for
    k = 0..N-1 (``data_k`` is the node data of k).

    Composite point constraints (optional, the expensive path constraints): with
    ``point_map(w_k, p, data_k, params) -> z (n_points, d)`` (cheap, e.g. the motion state
    at a few instants of the interval), an optional ``point_feature(z_0, data_k, params)
    -> phi (k,)`` of the point's first coordinate alone, and ``point_fn(z_j, phi_j,
    data_k, params) -> (m_pt,)``, the node's inequality vector is ``[point_fn(z_0, phi_0),
    ..., point_fn(z_{P-1}, phi_{P-1}), node_fn's ineq]`` (so ``m_in = n_points m_pt +
    len(node_fn's ineq)``; phi is an empty vector without a feature). Their derivatives
    are taken by the chain rule: point_fn is differentiated over its d inputs only (d is
    smaller than the stage width), point_map over the stage. The feature (in the OCP, the
    IK path derivative q'(s), which costs more than everything else) enters the
    derivatives through its second-order Taylor polynomial in z_0, whose coefficients
    come from one nested forward-mode pass: exact first and second derivatives for the
    price of one scalar jet instead of a Hessian over d directions.
    """

    N: int
    n: int
    n_p: int
    m_eq: int
    m_in: int
    l_eq: int
    l_in: int
    node_fn: StageFn
    link_fn: StageFn
    point_map: Callable[..., jax.Array] | None = None
    point_fn: Callable[..., jax.Array] | None = None
    n_points: int = 0
    m_pt: int = 0
    point_feature: Callable[..., jax.Array] | None = None


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Multipliers:
    """Lagrange multipliers (scaled problem): equality ones free in sign, inequality ones >= 0."""

    node_eq: Float[Array, "N+1 m_eq"]
    node_in: Float[Array, "N+1 m_in"]
    link_eq: Float[Array, "N l_eq"]
    link_in: Float[Array, "N l_in"]

    @staticmethod
    def zeros(nlp: "StagewiseNLP", dtype=jnp.float64) -> "Multipliers":
        N = nlp.N
        return Multipliers(jnp.zeros((N + 1, nlp.m_eq), dtype), jnp.zeros((N + 1, nlp.m_in), dtype),
                           jnp.zeros((N, nlp.l_eq), dtype), jnp.zeros((N, nlp.l_in), dtype))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Residuals:
    """KKT residuals of the original (scaled) problem."""

    primal: jax.Array
    dual: jax.Array
    compl: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NLPResult:
    """Raw result of :func:`solve_nlp`."""

    w: Float[Array, "N+1 n"]
    p: Float[Array, "n_p"]
    mult: Multipliers
    residuals: Residuals
    objective: jax.Array
    status: jax.Array
    outer_iterations: jax.Array
    inner_iterations: jax.Array
    rho: jax.Array
    pbm: jax.Array
    """True when the result is the PBM phase's, False when PHR's."""


# ---------------------------------------------------------------------------------------
# Augmented Lagrangian pieces
# ---------------------------------------------------------------------------------------


def _phr_eq(c, lam, rho):
    return jnp.sum(lam * c + 0.5 * rho * c * c)


_PBM_T = 0.5  # where phi's logarithm hands over to its quadratic extension


def _pbm_phi(t):
    """phi(t) = -log(1 - t) for t <= 1/2, then the quadratic with the same value, slope and
    curvature at 1/2 (phi(0) = 0, phi'(0) = 1, convex, defined everywhere)."""
    tl = jnp.minimum(t, _PBM_T)
    u = t - _PBM_T
    return jnp.where(t <= _PBM_T, -jnp.log1p(-tl), 2.0 * u * u + 2.0 * u + jnp.log(2.0))


def _pbm_d1(t):
    tl = jnp.minimum(t, _PBM_T)
    return jnp.where(t <= _PBM_T, 1.0 / (1.0 - tl), 4.0 * (t - _PBM_T) + 2.0)


def _pbm_d2(t):
    tl = jnp.minimum(t, _PBM_T)
    return jnp.where(t <= _PBM_T, 1.0 / (1.0 - tl) ** 2, 4.0)


def _pick(pbm, f_pbm, f_phr):
    """PBM or PHR by the flag ``pbm`` (a Python bool, or a traced one: both are computed,
    elementwise and cheap, and selected)."""
    if pbm is False:
        return f_phr()
    if pbm is True:
        return f_pbm()
    return jnp.where(pbm, f_pbm(), f_phr())


def _pen(pbm, g, mu, rho):
    """Penalty of the rows g <= 0 with multipliers mu (elementwise)."""
    def phr():
        t = jnp.maximum(0.0, g + mu / rho)
        return 0.5 * rho * t * t - 0.5 * mu * mu / rho

    return _pick(pbm, lambda: mu / rho * _pbm_phi(rho * g), phr)


def _pen_d1(pbm, g, mu, rho):
    """d pen / d g: the rows' multiplier estimate (the first-order update of both kinds)."""
    return _pick(pbm, lambda: mu * _pbm_d1(rho * g), lambda: jnp.maximum(0.0, mu + rho * g))


def _pen_d2(pbm, g, mu, rho):
    """d2 pen / d g2."""
    return _pick(pbm, lambda: mu * rho * _pbm_d2(rho * g),
                 lambda: rho * (mu + rho * g > 0.0).astype(g.dtype))


def _tail(data):
    return jax.tree_util.tree_map(lambda a: a[:-1], data)


def _node_full(nlp, w, p, d, params):
    """One node's (cost, eq, ineq) with the composite point rows first."""
    c, e, g = nlp.node_fn(w, p, d, params)
    if nlp.point_fn is None:
        return c, e, g
    z = nlp.point_map(w, p, d, params)
    phi = _features(nlp, z, d, params)
    gp = jax.vmap(nlp.point_fn, in_axes=(0, 0, None, None))(z, phi, d, params)
    return c, e, jnp.concatenate([gp.reshape(-1), g])


def _features(nlp, z, d, params):
    """point_feature at each point's first coordinate, (n_points, k); (n_points, 0) without one."""
    if nlp.point_feature is None:
        return jnp.zeros((z.shape[0], 0), z.dtype)
    return jax.vmap(lambda s: nlp.point_feature(s, d, params))(z[:, 0])


def _feature_taylor(nlp, s0, d, params):
    """(phi, phi', phi'') of point_feature at the scalar s0, by nested forward mode."""
    def f(s):
        return nlp.point_feature(s, d, params)

    def f1(s):
        return jax.jvp(f, (s,), (jnp.ones_like(s),))

    (phi, dphi), (_, ddphi) = jax.jvp(f1, (s0,), (jnp.ones_like(s0),))
    return phi, dphi, ddphi


def _evaluate(nlp, w, p, data, params):
    """Total cost and every constraint block."""
    nc, ne, ni = jax.vmap(lambda w_, d_: _node_full(nlp, w_, p, d_, params))(w, data)
    lc, le, li = jax.vmap(nlp.link_fn, in_axes=(0, 0, None, 0, None))(w[:-1], w[1:], p, _tail(data), params)
    return jnp.sum(nc) + jnp.sum(lc), ne, ni, le, li


def augmented_lagrangian(nlp, w, p, data, params, mult: Multipliers, rho, pbm=False):
    """L_A(w, p) for the given multipliers and penalty (``pbm``: PBM inequality term, else PHR)."""
    f, *cons = _evaluate(nlp, w, p, data, params)
    return _al_value(f, cons, mult, rho, pbm)


def _al_value(f, cons, mult: Multipliers, rho, pbm=False):
    """L_A from the cost and the constraint blocks (ne, ni, le, li)."""
    ne, ni, le, li = cons
    return (f + _phr_eq(ne, mult.node_eq, rho) + jnp.sum(_pen(pbm, ni, mult.node_in, rho))
            + _phr_eq(le, mult.link_eq, rho) + jnp.sum(_pen(pbm, li, mult.link_in, rho)))


def _psd_project(H):
    """Replace the eigenvalues of each (symmetric) stage Hessian by their absolute values.

    The sum of the modified stage blocks is positive semi-definite, so the Newton model is
    convex and its step a descent direction, with the curvature's magnitude kept in every
    direction (no flat directions that would send the step far away). Where a stage's exact
    Hessian is already PSD (the common case near a solution, where the penalty terms
    dominate) it is unchanged and Newton's local convergence is kept.
    """
    H = 0.5 * (H + jnp.swapaxes(H, -1, -2))
    lam, V = jnp.linalg.eigh(H)
    return jnp.einsum("...ij,...j,...kj->...ik", V, jnp.abs(lam), V)


def _stage_derivatives(fn, v, lam, mu, rho, theta, convexify, pbm=False, second_order=True):
    """Pieces of the Newton model of one stage's L_A term at v.

    With phi the PHR penalty of each row, the exact Hessian is
    hess(cost) + sum phi'(c_i) hess(c_i) + J' diag(phi'') J. ``theta`` scales the middle
    (constraint-curvature) term: 1 gives the exact (generalised) Hessian, 0 the
    Gauss-Newton one. With ``convexify`` that smooth part is replaced by its per-stage
    absolute-eigenvalue projection.

    Returns (grad0, H0, Ji, g, c, e): gradient and Hessian of the cost and equality terms
    (the equality rows with their full penalty curvature), the inequality rows' Jacobian
    and values (the inequality penalty is added by the piecewise model of
    ``_inner_solve``), and the stage's cost and equality values (forward mode's primal
    outputs: the L_A value at v comes with its derivatives).
    """
    def parts(v_):
        out = fn(v_)
        return out, out

    (dc, Je, Ji), (c, e, g) = jax.jacfwd(parts, has_aux=True)(v)
    de = lam + rho * e
    di = _pen_d1(pbm, g, mu, rho)
    grad0 = dc + Je.T @ de
    wde = jax.lax.stop_gradient(theta * de)
    wdi = jax.lax.stop_gradient(theta * di)

    def second(v_):
        c_, e_, g_ = fn(v_)
        return c_ + jnp.sum(wde * e_) + jnp.sum(wdi * g_)

    if second_order:
        H2 = jax.hessian(second)(v)
    else:
        H2 = jax.hessian(lambda v_: fn(v_)[0])(v)
    # a cond, not a where: the eigendecomposition is paid only when asked for
    H2 = jax.lax.cond(convexify > 0.5, _psd_project, lambda H: 0.5 * (H + H.T), H2)
    return grad0, H2 + rho * Je.T @ Je, Ji, g, c, e


def _point_derivatives(nlp, v, d, params, mu_pts, rho, theta, convexify, pbm=False, second_order=True):
    """Chain-rule derivatives of a node's composite point rows at v = [w_k, p].

    With z_j = Z_j(v) and rows g_j = G(z_j): Jacobian dG/dz dZ/dv, and the weighted
    curvature sum_i w_i hess_v g_ji = dZ' (sum_i w_i hess_z G_i) dZ + sum_a (w' dG/dz_a) hess_v Z_a
    with w = theta max(0, mu + rho g) (the PHR weights of ``_stage_derivatives``).
    Returns (Ji (n_points m_pt, nv), g (n_points m_pt,), H (nv, nv)).
    """
    n = nlp.n

    def zmap(v_):
        return nlp.point_map(v_[:n], v_[n:], d, params)

    z = zmap(v)                                               # (P, d)
    Jz = jax.jacfwd(zmap)(v)                                  # (P, d, nv)
    # forward over forward: zmap has few inputs and more outputs, and reverse mode over
    # its vmapped polynomial costs ~10x more here
    Hz = jax.jacfwd(jax.jacfwd(zmap))(v) if second_order else None  # (P, d, nv, nv)

    def one(zj, muj):
        if nlp.point_feature is None:
            def rows(z_):
                return nlp.point_fn(z_, jnp.zeros((0,), z_.dtype), d, params)
        else:
            # the feature through its Taylor polynomial about zj[0]: same value, first and
            # second derivatives as the feature itself at zj
            s0 = jax.lax.stop_gradient(zj[0])
            phi0, dphi, ddphi = jax.lax.stop_gradient(_feature_taylor(nlp, s0, d, params))

            def rows(z_):
                ds = z_[0] - s0
                return nlp.point_fn(z_, phi0 + ds * dphi + 0.5 * ds * ds * ddphi, d, params)

        def parts(z_):
            out = rows(z_)
            return out, out

        G, g = jax.jacfwd(parts, has_aux=True)(zj)            # (m_pt, d), (m_pt,)
        if not second_order:
            return G, g
        wdi = jax.lax.stop_gradient(theta * _pen_d1(pbm, g, muj, rho))
        Hzz = jax.hessian(lambda z_: jnp.sum(wdi * rows(z_)))(zj)
        return G, g, Hzz, wdi @ G

    G, g, *second = jax.vmap(one)(z, mu_pts)
    Ji = jnp.einsum("pma,pav->pmv", G, Jz).reshape(-1, v.shape[0])
    if not second_order:
        return Ji, g.reshape(-1), jnp.zeros((v.shape[0], v.shape[0]), v.dtype)
    Hzz, wG = second
    H = jnp.einsum("pav,pab,pbw->vw", Jz, Hzz, Jz) + jnp.einsum("pa,pavw->vw", wG, Hz)
    H = 0.5 * (H + H.T)
    H = jax.lax.cond(convexify > 0.5, _psd_project, lambda h: h, H)
    return Ji, g.reshape(-1), H


def _arrowhead(n, n_p, gn, Hn, gl, Hl):
    """Sum per-stage gradients/Hessians (node stages over (w_k, p), link stages over
    (w_k, w_k+1, p)) into the arrowhead block-tridiagonal form."""
    zero_n = jnp.zeros((1, n), gn.dtype)
    g_w = gn[:, :n] + jnp.concatenate([gl[:, :n], zero_n], 0) + jnp.concatenate([zero_n, gl[:, n:2 * n]], 0)
    g_p = jnp.sum(gn[:, n:], 0) + jnp.sum(gl[:, 2 * n:], 0)
    zero_nn = jnp.zeros((1, n, n), gn.dtype)
    D = Hn[:, :n, :n] + jnp.concatenate([Hl[:, :n, :n], zero_nn], 0) + jnp.concatenate(
        [zero_nn, Hl[:, n:2 * n, n:2 * n]], 0)
    E = Hl[:, :n, n:2 * n]
    zero_np = jnp.zeros((1, n, n_p), gn.dtype)
    B = Hn[:, :n, n:] + jnp.concatenate([Hl[:, :n, 2 * n:], zero_np], 0) + jnp.concatenate(
        [zero_np, Hl[:, n:2 * n, 2 * n:]], 0)
    P = jnp.sum(Hn[:, n:, n:], 0) + jnp.sum(Hl[:, 2 * n:, 2 * n:], 0)
    return g_w, g_p, D, E, B, P


def _derivatives(nlp, w, p, data, params, mult, rho, theta=1.0, convexify=0.0, pbm=False,
                 second_order=True, values=False):
    """Per-stage model pieces of L_A: ((node grad0, H0, Ji, g), (link grad0, H0, Ji, g)).

    ``values``: also return (f, (ne, ni, le, li)), the total cost and the constraint blocks
    at (w, p) in the layout of :func:`_evaluate`, from the same forward pass."""
    n, n_p = nlp.n, nlp.n_p

    n_pt = nlp.n_points * nlp.m_pt if nlp.point_fn is not None else 0

    def node_d(v, d, lam, mu):
        out = _stage_derivatives(lambda v_: nlp.node_fn(v_[:n], v_[n:], d, params), v, lam, mu[n_pt:],
                                 rho, theta, convexify, pbm, second_order)
        if nlp.point_fn is None:
            return out
        g0, H0, Ji, g, c, e = out
        Jp, gp, Hp = _point_derivatives(nlp, v, d, params, mu[:n_pt].reshape(nlp.n_points, nlp.m_pt),
                                        rho, theta, convexify, pbm, second_order)
        return g0, H0 + Hp, jnp.concatenate([Jp, Ji], 0), jnp.concatenate([gp, g]), c, e

    def link_d(v, d, lam, mu):
        return _stage_derivatives(lambda v_: nlp.link_fn(v_[:n], v_[n:2 * n], v_[2 * n:], d, params),
                                  v, lam, mu, rho, theta, convexify, pbm, second_order)

    N = nlp.N
    Vn = jnp.concatenate([w, jnp.broadcast_to(p, (N + 1, n_p))], -1)
    node = jax.vmap(node_d)(Vn, data, mult.node_eq, mult.node_in)
    Vl = jnp.concatenate([w[:-1], w[1:], jnp.broadcast_to(p, (N, n_p))], -1)
    link = jax.vmap(link_d)(Vl, _tail(data), mult.link_eq, mult.link_in)
    derivs = (node[:4], link[:4])
    if not values:
        return derivs
    return derivs, (jnp.sum(node[4]) + jnp.sum(link[4]), (node[5], node[3], link[5], link[3]))


def _stage_steps(dw, dp):
    """Stage-vector views of a step: node (N+1, n+n_p), link (N, 2n+n_p)."""
    K = dw.shape[0]
    vn = jnp.concatenate([dw, jnp.broadcast_to(dp, (K, dp.shape[0]))], -1)
    vl = jnp.concatenate([dw[:-1], dw[1:], jnp.broadcast_to(dp, (K - 1, dp.shape[0]))], -1)
    return vn, vl


def _piecewise_model(n, n_p, derivs, mu_n, mu_l, rho, dw, dp, pbm=False):
    """Exact value of the Newton model at the step (dw, dp), relative to the step 0:
    quadratic cost/equality part plus the inequality penalty (PHR or PBM) of the
    *linearised* rows (for PHR piecewise quadratic: it knows the kinks that a step
    switches on or off)."""
    (gn, Hn, Jn, cn), (gl, Hl, Jl, cl) = derivs
    vn, vl = _stage_steps(dw, dp)
    quad = (jnp.sum(gn * vn) + 0.5 * jnp.einsum("ki,kij,kj->", vn, Hn, vn)
            + jnp.sum(gl * vl) + 0.5 * jnp.einsum("ki,kij,kj->", vl, Hl, vl))

    def pen(c, mu):
        return jnp.sum(_pen(pbm, c, mu, rho))

    lin_n = cn + jnp.einsum("kmi,ki->km", Jn, vn)
    lin_l = cl + jnp.einsum("kmi,ki->km", Jl, vl)
    return quad + pen(lin_n, mu_n) - pen(cn, mu_n) + pen(lin_l, mu_l) - pen(cl, mu_l)


def _model_line(n, n_p, derivs, mu_n, mu_l, rho, dw0, dp0, dw1, dp1, pbm=False):
    """The function a -> :func:`_piecewise_model` at d0 + a (d1 - d0), over a vector of a.

    The quadratic is a parabola in a and the linearised rows are affine in a, so the stage
    products (H v, J v) are formed once for d0 and once for the direction, here, and each
    call only evaluates the penalty of the rows at its steps."""
    (gn, Hn, Jn, cn), (gl, Hl, Jl, cl) = derivs
    an, al = _stage_steps(dw0, dp0)
    bn, bl = _stage_steps(dw1 - dw0, dp1 - dp0)

    def parabola(g, H, a, b):
        Hb = jnp.einsum("kij,kj->ki", H, b)
        return (jnp.sum(g * a) + 0.5 * jnp.einsum("ki,kij,kj->", a, H, a),
                jnp.sum(g * b) + jnp.sum(a * Hb), 0.5 * jnp.sum(b * Hb))

    q = [x + y for x, y in zip(parabola(gn, Hn, an, bn), parabola(gl, Hl, al, bl))]

    def pen_line(c, J, mu, a, b):
        la = c + jnp.einsum("kmi,ki->km", J, a)
        lb = jnp.einsum("kmi,ki->km", J, b)
        base = jnp.sum(_pen(pbm, c, mu, rho))
        return lambda alphas: jax.vmap(lambda t: jnp.sum(_pen(pbm, la + t * lb, mu, rho)) - base)(alphas)

    pen_n = pen_line(cn, Jn, mu_n, an, bn)
    pen_l = pen_line(cl, Jl, mu_l, al, bl)

    def at(alphas):
        return q[0] + alphas * q[1] + alphas * alphas * q[2] + pen_n(alphas) + pen_l(alphas)

    return at


def _active_blocks(n, n_p, derivs, mu_n, mu_l, rho, dw, dp, pbm=False):
    """Arrowhead gradient/Hessian of the Newton system, for the total step from 0, of the
    model linearised at (dw, dp): the penalty's slope and curvature at the linearised rows
    l = c + J d. For PHR that is the active set at d (rows with mu + rho l > 0)."""
    (gn, Hn, Jn, cn), (gl, Hl, Jl, cl) = derivs
    vn, vl = _stage_steps(dw, dp)

    def add(g0, H0, J, c, mu, v):
        Jd = jnp.einsum("kmi,ki->km", J, v)
        lin = c + Jd
        w2 = _pen_d2(pbm, lin, mu, rho)
        # slope at l minus curvature times J d: the constant term of the linearisation of
        # pen'(c + J x) at x = d (for PHR on the active set, mu + rho c)
        w1 = _pen_d1(pbm, lin, mu, rho) - w2 * Jd
        g = g0 + jnp.einsum("kmi,km->ki", J, w1)
        H = H0 + jnp.einsum("kmi,km,kmj->kij", J, w2, J)
        return g, H

    g_n, H_n = add(gn, Hn, Jn, cn, mu_n, vn)
    g_l, H_l = add(gl, Hl, Jl, cl, mu_l, vl)
    return _arrowhead(n, n_p, g_n, H_n, g_l, H_l)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _InnerState:
    w: jax.Array
    p: jax.Array
    value: jax.Array
    grad_norm: jax.Array
    reg: jax.Array
    it: jax.Array
    done: jax.Array
    failed: jax.Array
    derivs: tuple


def _masked_system(g_w, g_p, D, E, B, P, free_w, free_p, reg):
    fw = free_w.astype(D.dtype)
    fp = free_p.astype(D.dtype)
    g_w = g_w * fw
    g_p = g_p * fp
    D = D * fw[:, :, None] * fw[:, None, :]
    E = E * fw[:-1, :, None] * fw[1:, None, :]
    B = B * fw[:, :, None] * fp[None, None, :]
    P = P * fp[:, None] * fp[None, :]
    eye = jnp.eye(D.shape[-1])
    D = D + eye * (reg * fw[:, :, None] + (1.0 - fw[:, :, None]))
    P = P + jnp.eye(P.shape[0]) * (reg * fp[:, None] + (1.0 - fp[:, None]))
    return g_w, g_p, D, E, B, P


def _inner_solve(nlp, w, p, data, params, mult, rho, free_w, free_p, tol, reg0, cfg: SolverConfig, sig=None,
                 pbm=False):
    """Levenberg-Marquardt trust-region Newton on L_A with a piecewise-quadratic model.

    The model of L_A around the iterate is the quadratic of the cost and the equality
    penalties plus the PHR penalty of the linearised inequalities (exact in the kinks a
    step switches on or off; a plain quadratic model only knows the rows active now, and
    with thousands of rows whose gradients reach ~100 it fails on short steps). Each
    iteration minimises model + reg/2 |d|^2 by a few active-set passes, each one a
    block-tridiagonal factorisation with the active set of the previous pass (a pass is
    kept only when it lowers the regularised model), and accepts d when the actual decrease
    of L_A is at least ``tr_accept`` of the model's; reg shrinks after good steps and grows
    after poor ones. The derivatives are computed at each trial point, and L_A there comes
    from the same forward pass; an accepted trial's derivatives are the next iterate's. An
    iteration that finds the gradient within ``tol`` stops before any factorisation.
    """

    sig = cfg.prox if sig is None else sig
    n, n_p = nlp.n, nlp.n_p
    mu_n, mu_l = mult.node_in, mult.link_in

    def derivs_value(w_, p_):
        """Newton-model pieces at (w_, p_) and L_A there, proximal term included."""
        dv, (f, cons) = _derivatives(nlp, w_, p_, data, params, mult, rho, cfg.curvature, cfg.convexify, pbm,
                                     cfg.second_order is not False, values=True)
        prox = 0.5 * sig * (jnp.sum(free_w * (w_ - w) ** 2) + jnp.sum(free_p * (p_ - p) ** 2))
        return dv, _al_value(f, cons, mult, rho, pbm) + prox

    def blocks(dv, w_, p_, dw, dp):
        g_w, g_p, D, E, B, P = _active_blocks(n, n_p, dv, mu_n, mu_l, rho, dw, dp, pbm)
        g_w = g_w + sig * (w_ - w)
        g_p = g_p + sig * (p_ - p)
        D = D + sig * jnp.eye(n)
        P = P + sig * jnp.eye(n_p)
        return g_w, g_p, D, E, B, P

    def model_extra(w_, p_, dw, dp):
        """The proximal term's part of the model (beside the piecewise model of L_A)."""
        return sig * (jnp.sum(free_w * (w_ - w) * dw) + jnp.sum(free_p * (p_ - p) * dp)) + 0.5 * sig * (
            jnp.sum(dw * dw) + jnp.sum(dp * dp))

    def solve(sys_, reg):
        s = _masked_system(*sys_, free_w, free_p, reg)
        dw, dp, ok = bordered_solve(*s[2:], s[0], s[1])
        return dw * free_w, dp * free_p, ok

    def cond(st: _InnerState):
        return (~st.done) & (st.it < cfg.max_inner)

    def body(st: _InnerState):
        dv = st.derivs
        zw, zp = jnp.zeros_like(st.w), jnp.zeros_like(st.p)
        sys0 = blocks(dv, st.w, st.p, zw, zp)
        g_w, g_p = sys0[0] * free_w, sys0[1] * free_p
        gnorm = jnp.maximum(jnp.max(jnp.abs(g_w)), jnp.max(jnp.abs(g_p)))
        converged = gnorm <= tol
        reg_try = jnp.clip(st.reg, cfg.reg_min, cfg.reg_max)

        def step():
            """The Newton step, the trial's derivatives and L_A: (dw, dp, reg, ok, pred, dv, value)."""
            def fcond(c):
                reg, ok, _, _ = c
                return (~ok) & (reg <= cfg.reg_max)

            def fbody(c):
                reg, _, _, _ = c
                dw, dp, ok = solve(sys0, reg)
                return jnp.where(ok, reg, reg * 10.0), ok, dw, dp

            reg, ok, dw, dp = jax.lax.while_loop(fcond, fbody, (reg_try, jnp.array(False), zw, zp))
            dw = jnp.where(ok, dw, 0.0)
            dp = jnp.where(ok, dp, 0.0)

            def reg_extra(dw_, dp_):
                return model_extra(st.w, st.p, dw_, dp_) + 0.5 * reg * (jnp.sum(dw_ * dw_) + jnp.sum(dp_ * dp_))

            def segment(dw_, dp_, dw1, dp1):
                """Best point of the regularised piecewise model on the segment from d_ to d1,
                over the steps 1, 1/2, ..., 2^-(n-1) (the model is convex along it, and a full
                step into rows that the linearisation switches on can raise it by orders of
                magnitude). Returns (dw, dp, model value)."""
                alphas = 0.5 ** jnp.arange(cfg.segment_steps)
                line = _model_line(n, n_p, dv, mu_n, mu_l, rho, dw_, dp_, dw1, dp1, pbm)

                def values(al):
                    ms_ = line(al) + jax.vmap(lambda a: reg_extra(dw_ + a * (dw1 - dw_), dp_ + a * (dp1 - dp_)))(al)
                    return jnp.where(jnp.isfinite(ms_), ms_, jnp.inf)

                # the long steps first; the short ones only when the best of those is the
                # shortest (along a convex line the later ones cannot then be better: most
                # steps end at a = 1, and the penalty of every row at 12 steps is the costliest
                # part of a pass)
                k0 = min(cfg.segment_first, cfg.segment_steps)
                m_a = values(alphas[:k0])
                if k0 < cfg.segment_steps:
                    m_b = jax.lax.cond(jnp.argmin(m_a) == k0 - 1, lambda: values(alphas[k0:]),
                                       lambda: jnp.full((cfg.segment_steps - k0,), jnp.inf, m_a.dtype))
                    ms = jnp.concatenate([m_a, m_b])
                else:
                    ms = m_a
                j = jnp.argmin(ms)
                a = alphas[j]
                return dw_ + a * (dw1 - dw_), dp_ + a * (dp1 - dp_), ms[j]

            # active-set passes on the piecewise model (same reg), each followed by a search
            # on the segment from the current point to the pass's solution
            def pcond(c):
                j, _, _, _, moved = c
                return (j < cfg.model_passes) & moved

            def pbody(c):
                j, dw_, dp_, m_, _ = c
                dw1, dp1, ok1 = solve(blocks(dv, st.w, st.p, dw_, dp_), reg)
                dw1, dp1, m1 = segment(dw_, dp_, dw1, dp1)
                # another pass only while it still buys a share of the predicted decrease
                better = ok1 & jnp.isfinite(m1) & (m1 < m_ - cfg.pass_gain * jnp.abs(m_))
                return (j + 1, jnp.where(better, dw1, dw_), jnp.where(better, dp1, dp_),
                        jnp.where(better, m1, m_), better)

            dn0 = jnp.sqrt(jnp.sum(dw * dw) + jnp.sum(dp * dp))
            dw, dp, m0 = segment(zw, zp, dw, dp)
            alpha0 = jnp.sqrt(jnp.sum(dw * dw) + jnp.sum(dp * dp)) / jnp.maximum(dn0, 1e-300)
            passes, dw, dp, m_reg, _ = jax.lax.while_loop(pcond, pbody, (jnp.array(1.0), dw, dp, m0, ok))
            dd = jnp.sum(dw * dw) + jnp.sum(dp * dp)
            # the segment search's value is the regularised model at the kept step: without the
            # Levenberg term it is the model's (no second evaluation of every row's penalty)
            pred = -(m_reg - 0.5 * reg * dd)
            dv_t, val = derivs_value(st.w + dw, st.p + dp)
            if cfg.verbose > 1:
                jax.debug.print("   inner {i:3d} |d| {d:.2e} pred {pr:.2e} trial {tv:.6e} a0 {a0:.2e} passes {np}",
                                i=st.it, d=jnp.sqrt(dd), pr=pred, tv=val, a0=alpha0, np=passes)
            return dw, dp, reg, ok, pred, dv_t, val

        def stay():
            return zw, zp, reg_try, jnp.array(True), jnp.zeros_like(st.value), dv, st.value

        # under vmap this is a select and both run; alone, a converged iterate pays no step
        dw, dp, reg, ok, pred, dv_t, val = jax.lax.cond(converged, stay, step)
        # a trial point with a non-finite merit, or a step the model itself does not find
        # better than staying, counts as a failed step: the shift grows and the step shrinks
        # (a NaN ratio would leave reg unchanged and retry the same step forever)
        ratio = jnp.where(jnp.isfinite(val) & (pred > 0), (st.value - val) / jnp.maximum(pred, 1e-300),
                          -jnp.inf)
        accept = ok & jnp.isfinite(val) & (ratio >= cfg.tr_accept) & ~converged & (pred > 0)
        reg_next = jnp.where(ratio > 0.75, reg / cfg.reg_shrink, jnp.where(ratio < 0.25, reg * 5.0, reg))
        reg_next = jnp.where(ok, reg_next, reg * 10.0)
        reg_next = jnp.where(converged, reg, jnp.maximum(reg_next, cfg.reg_min))
        w_new = jnp.where(accept, st.w + dw, st.w)
        p_new = jnp.where(accept, st.p + dp, st.p)
        v_new = jnp.where(accept, val, st.value)
        dv_new = jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), dv_t, dv)
        failed = ~converged & (reg_next > cfg.reg_max)
        # nothing left to gain: the model predicts a relative decrease below rounding
        tiny = ~converged & ok & (pred >= 0.0) & (pred <= 1e-15 * jnp.maximum(jnp.abs(st.value), 1.0))
        done = converged | failed | tiny
        if cfg.verbose > 1:
            jax.debug.print("   inner {i:3d} merit {m:.12e} gnorm {g:.2e} reg {r:.1e} ratio {ra:.2e} acc {acc}",
                            i=st.it, m=v_new, g=gnorm, r=reg, ra=ratio, acc=accept)
        return _InnerState(w_new, p_new, v_new, gnorm, reg_next, st.it + 1, done, failed, dv_new)

    # the derivatives and L_A at the start point (the proximal term is 0 there)
    dv0, v0 = derivs_value(w, p)
    st0 = _InnerState(w, p, v0, jnp.array(jnp.inf), jnp.asarray(reg0, w.dtype), jnp.array(0),
                      jnp.array(False), jnp.array(False), dv0)
    st = jax.lax.while_loop(cond, body, st0)
    return st


# ---------------------------------------------------------------------------------------
# Outer loop
# ---------------------------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _OuterState:
    w: jax.Array
    p: jax.Array
    mult: Multipliers
    rho: jax.Array
    infeas: jax.Array
    residuals: Residuals
    reg: jax.Array
    inner_tol: jax.Array
    prox: jax.Array
    it: jax.Array
    inner_total: jax.Array
    status: jax.Array
    done: jax.Array
    stall: jax.Array
    pbm: jax.Array
    it0: jax.Array
    inner0: jax.Array
    retried: jax.Array
    f: jax.Array
    """Cost at (w, p)."""


def _blocks(ne, ni, le, li):
    return (ne, le), (ni, li)


def _mult_blocks(m: Multipliers):
    return (m.node_eq, m.link_eq), (m.node_in, m.link_in)


def _maxabs(a):
    return jnp.max(jnp.abs(a), initial=0.0)


def _primal(cons):
    """Primal infeasibility of the constraint blocks ``cons``: max |eq| and max(ineq, 0)."""
    eqs, ins = _blocks(*cons)
    return jnp.max(jnp.stack([_maxabs(e) for e in eqs] + [jnp.max(jnp.maximum(g, 0.0), initial=0.0) for g in ins]))


def _compl(cons, mult):
    """Complementarity of the inequality blocks of ``cons`` with ``mult``: max |min(-g, mu)|."""
    _, ins = _blocks(*cons)
    _, mins = _mult_blocks(mult)
    return jnp.max(jnp.stack([_maxabs(jnp.minimum(-g, m)) for g, m in zip(ins, mins)]))


def _evaluate_vjp(nlp, w, p, data, params):
    """(cost, constraint blocks) at (w, p) and the pullback that turns weights on them into
    the gradient over (w, p): one forward and one reverse pass serve the multiplier update
    (which needs the constraints) and the stationarity residual (which needs the updated
    multipliers)."""
    out, pull = jax.vjp(lambda w_, p_: _evaluate(nlp, w_, p_, data, params), w, p)
    return out[0], tuple(out[1:]), pull


def _stationarity(pull, f, mult, free_w, free_p):
    """Max |grad of the Lagrangian| over the free variables, from ``_evaluate_vjp``'s pullback."""
    gw, gp = pull((jnp.ones_like(f), mult.node_eq, mult.node_in, mult.link_eq, mult.link_in))
    return jnp.maximum(jnp.max(jnp.abs(gw * free_w)), jnp.max(jnp.abs(gp * free_p)))


def _stationarity_pair(pull, f, mult_a, mult_b, free_w, free_p):
    """:func:`_stationarity` for two multiplier sets at one point, in one batched reverse pass."""
    both = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), mult_a, mult_b)
    d = jax.vmap(lambda m: _stationarity(pull, f, m, free_w, free_p))(both)
    return d[0], d[1]


def _infeasibility(cons, mult, rho):
    """ALGENCAN's progress measure: max(|c|, |max(g, -mu/rho)|) (violation and complementarity)."""
    eqs, ins = _blocks(*cons)
    _, mins = _mult_blocks(mult)
    return jnp.max(jnp.stack([_maxabs(e) for e in eqs]
                             + [_maxabs(jnp.maximum(g, -m / rho)) for g, m in zip(ins, mins)]))


def _clean_multipliers(mult: Multipliers, cons) -> Multipliers:
    """The multipliers with those of inequality rows slacker than their multiplier
    (-g > mu) set to zero: a candidate KKT pair with exact complementarity on those rows."""
    _, ni, _, li = cons
    return dataclasses.replace(mult, node_in=jnp.where(-ni > mult.node_in, 0.0, mult.node_in),
                               link_in=jnp.where(-li > mult.link_in, 0.0, mult.link_in))


def _progress_measure(primal, cons, mult, rho, cfg):
    """What the penalty update asks to fall: ALGENCAN's infeasibility, or (``feas_primal``)
    the constraint violation ``primal`` (= ``_primal(cons)``) alone."""
    return jnp.where(cfg.feas_primal > 0.5, primal, _infeasibility(cons, mult, rho))


def _update_multipliers(mult: Multipliers, cons, rho, lam_max, pbm=False, mu_ratio=0.0):
    """First-order updates: lam + rho c for the equalities, the penalty's slope pen'(g)
    for the inequalities (PHR: max(0, mu + rho g); PBM: mu phi'(rho g), kept above
    ``mu_ratio`` times its old value), safeguarded by lam_max."""
    ne, ni, le, li = cons

    def ineq(g, mu):
        new = _pen_d1(pbm, g, mu, rho)
        new = jnp.where(pbm, jnp.maximum(new, mu_ratio * mu), new)
        return jnp.clip(new, 0.0, lam_max)

    return Multipliers(
        node_eq=jnp.clip(mult.node_eq + rho * ne, -lam_max, lam_max),
        node_in=ineq(ni, mult.node_in),
        link_eq=jnp.clip(mult.link_eq + rho * le, -lam_max, lam_max),
        link_in=ineq(li, mult.link_in),
    )


def solve_nlp(
    nlp: StagewiseNLP,
    w0: Float[Array, "N+1 n"],
    p0: Float[Array, "n_p"],
    fixed_w: jax.Array,
    data: Any,
    params: Any,
    cfg: SolverConfig = SolverConfig(),
    mult0: Multipliers | None = None,
    rho0: jax.Array | None = None,
    skip: jax.Array | bool = False,
) -> NLPResult:
    """Solve a :class:`StagewiseNLP` from (w0, p0); ``fixed_w`` (N+1, n) bool keeps entries at w0.

    Pure function of arrays: jit it (with ``nlp`` static) and vmap it over ``params``.
    ``data`` is a pytree of per-node arrays (leading axis N+1). ``skip`` (traced bool):
    return the initial point at once with status INFEASIBLE — for problems already known
    to be infeasible (a certificate), so that they cost no iterations in a batch.
    """
    dt = w0.dtype
    free_w = (~fixed_w).astype(dt)
    free_p = jnp.ones((nlp.n_p,), dt)
    if mult0 is None:
        mult0 = Multipliers.zeros(nlp, dt)
    # the PBM phase's multipliers must start positive
    mult0_pbm = dataclasses.replace(mult0, node_in=jnp.maximum(mult0.node_in, cfg.mu_init),
                                    link_in=jnp.maximum(mult0.link_in, cfg.mu_init))
    rho_init = jnp.asarray(cfg.rho0 if rho0 is None else rho0, dt)

    # the start point's cost, constraints and pullback, shared by both phases; the
    # stationarity under each phase's starting multipliers in one batched reverse pass
    f_start, cons_start, pull_start = _evaluate_vjp(nlp, w0, p0, data, params)
    dual_pbm, dual_phr = _stationarity_pair(pull_start, f_start, mult0_pbm, mult0, free_w, free_p)
    primal_start = _primal(cons_start)

    def phase_start(pbm: bool, it, inner_total, rho=None) -> _OuterState:
        mult = mult0_pbm if pbm else mult0
        if rho is None:
            rho = jnp.asarray(cfg.pbm_rho0, dt) if pbm else rho_init
        res = Residuals(primal_start, dual_pbm if pbm else dual_phr, _compl(cons_start, mult))
        return _OuterState(
            w=w0, p=p0, mult=mult, rho=rho, infeas=jnp.maximum(_progress_measure(primal_start, cons_start, mult, rho, cfg), 1e-300),
            residuals=res, reg=jnp.asarray(cfg.reg_min, dt),
            inner_tol=jnp.asarray(cfg.pbm_inner_tol0 if pbm else cfg.inner_tol0, dt),
            prox=jnp.asarray(cfg.prox, dt), it=it, inner_total=inner_total,
            status=jnp.int32(Status.MAX_ITERATIONS), done=jnp.array(False), stall=jnp.array(0),
            pbm=jnp.array(pbm), it0=it, inner0=inner_total, retried=jnp.array(False), f=f_start)

    def cond(st: _OuterState):
        return ~st.done

    def body(st: _OuterState):
        inner = _inner_solve(nlp, st.w, st.p, data, params, st.mult, st.rho, free_w, free_p,
                             st.inner_tol, jnp.minimum(st.reg, cfg.reg_reset), cfg, st.prox, st.pbm)
        w, p = inner.w, inner.p
        # one forward and one reverse pass: the constraints for the multiplier update, then
        # the stationarity of the Lagrangian with the updated multipliers
        f, cons, pull = _evaluate_vjp(nlp, w, p, data, params)
        primal = _primal(cons)
        infeas = _progress_measure(primal, cons, st.mult, st.rho, cfg)
        mult_raw = _update_multipliers(st.mult, cons, st.rho, cfg.lam_max, st.pbm, cfg.pbm_mu_ratio)
        # the updated multipliers and their cleaned copy (see ``clean_kkt``), both measured
        # by one batched reverse pass
        mult_c = _clean_multipliers(mult_raw, cons)
        dual, dual_c = _stationarity_pair(pull, f, mult_raw, mult_c, free_w, free_p)
        compl, compl_c = _compl(cons, mult_raw), _compl(cons, mult_c)

        def kkt_ok(m, dual_, compl_):
            # stationarity scaled as IPOPT's s_d: by the mean multiplier size once it exceeds 100
            leaves = jax.tree_util.tree_leaves(m)
            m_mean = sum(jnp.sum(jnp.abs(x)) for x in leaves) / max(sum(x.size for x in leaves), 1)
            s_d = jnp.maximum(cfg.s_max, m_mean) / cfg.s_max
            return (primal <= cfg.tol_primal) & (dual_ <= cfg.tol_dual * s_d) & (compl_ <= cfg.tol_compl)

        ok_raw = kkt_ok(mult_raw, dual, compl)
        use_c = (cfg.clean_kkt > 0.5) & ~ok_raw & kkt_ok(mult_c, dual_c, compl_c)
        mult = jax.tree_util.tree_map(lambda a, b: jnp.where(use_c, b, a), mult_raw, mult_c)
        res = Residuals(primal, jnp.where(use_c, dual_c, dual), jnp.where(use_c, compl_c, compl))
        inner_ok = inner.grad_norm <= st.inner_tol
        # settled: the inner solve stopped by itself (solved, or no further decrease possible),
        # not at max_inner
        settled = inner_ok | inner.done
        progress = infeas <= cfg.feas_decrease * st.infeas
        # the penalty only grows after a solved inner problem (or when told otherwise): an
        # unsolved one says nothing about whether the multipliers or the penalty are to blame
        grow = ~progress & (infeas > cfg.tol_primal) & (settled | (cfg.grow_unsolved > 0.5))
        rho = jnp.where(grow, jnp.minimum(st.rho * cfg.rho_growth, cfg.rho_max), st.rho)
        converged = ok_raw | use_c
        # infeasible: penalty already maximal, inner problem solved, violation no longer
        # decreasing: a stationary point of the infeasibility
        stall = jnp.where((st.rho >= cfg.rho_max) & ~progress & (res.primal > cfg.tol_primal) & settled,
                          st.stall + 1, 0)
        infeasible = (stall >= 2) & ~converged
        nonfinite = ~(jnp.all(jnp.isfinite(w)) & jnp.all(jnp.isfinite(p)) & jnp.isfinite(res.dual))
        it = st.it + 1
        inner_total = st.inner_total + inner.it
        limit = it - st.it0 >= cfg.max_outer
        status = jnp.select(
            [nonfinite, converged, infeasible, limit],
            [Status.NONFINITE, Status.CONVERGED, Status.INFEASIBLE, Status.MAX_ITERATIONS],
            default=Status.MAX_ITERATIONS,
        )
        done = nonfinite | converged | infeasible | limit
        # a PBM phase that fails in any way (or runs over its budget) hands over to PHR,
        # which starts again from the initial point
        # (a first failure of PBM starts it again once, from the initial point with the penalty
        # pbm_retry_rho0, if that is positive)
        pbm_fail = st.pbm & ~converged & (done | (inner_total - st.inner0 >= cfg.pbm_budget))
        retry = pbm_fail & ~st.retried & (cfg.pbm_retry_rho0 > 0.0)
        restart = pbm_fail & ~retry
        if cfg.verbose:
            jax.debug.print(
                "outer {it:3d} inner {ni:3d} gnorm {g:.2e} tol {tl:.1e} reg {reg:.1e} | primal {p:.2e} dual {d:.2e} "
                "compl {c:.2e} rho {rho:.1e} infeas {inf:.2e} p {pp} pbm {pbm} restart {rs}",
                it=it, ni=inner.it, g=inner.grad_norm, tl=st.inner_tol, reg=inner.reg, p=res.primal,
                d=res.dual, c=res.compl, rho=st.rho, inf=infeas, pp=p, pbm=st.pbm, rs=restart)
        keep = ~nonfinite
        tighter = settled | (cfg.grow_unsolved > 0.5)
        inner_tol = jnp.where(tighter, jnp.maximum(st.inner_tol * cfg.inner_tol_factor, 0.1 * cfg.tol_dual),
                              st.inner_tol)
        new = _OuterState(
            w=jnp.where(keep, w, st.w), p=jnp.where(keep, p, st.p), mult=mult, rho=rho,
            infeas=jnp.where(progress, infeas, st.infeas), residuals=res, reg=inner.reg,
            inner_tol=inner_tol, prox=jnp.where(settled, jnp.maximum(st.prox * cfg.prox_decay, cfg.prox_min), st.prox),
            it=it, inner_total=inner_total,
            status=jnp.asarray(status, jnp.int32), done=done, stall=stall, pbm=st.pbm, it0=st.it0,
            inner0=st.inner0, retried=st.retried,
            f=jnp.where(keep, f, st.f),
        )
        fresh = dataclasses.replace(phr0, it=it, it0=it, inner_total=inner_total, inner0=inner_total,
                                    retried=st.retried)
        again = dataclasses.replace(pbm1, it=it, it0=it, inner_total=inner_total, inner0=inner_total,
                                    retried=jnp.array(True))
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(retry, a, b), again, new)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(restart, a, b), fresh, new)

    zero = jnp.array(0)
    phr0 = phase_start(False, zero, zero)
    pbm1 = phase_start(True, zero, zero, jnp.asarray(cfg.pbm_retry_rho0, dt))
    st0 = jax.lax.cond(cfg.pbm_first > 0.5, lambda: phase_start(True, zero, zero), lambda: phr0)
    st0 = dataclasses.replace(
        st0, status=jnp.where(skip, jnp.int32(Status.INFEASIBLE), st0.status), done=jnp.asarray(skip, bool))
    st = jax.lax.while_loop(cond, body, st0)
    return NLPResult(
        w=st.w, p=st.p, mult=st.mult, residuals=st.residuals, objective=st.f, status=st.status,
        outer_iterations=st.it, inner_iterations=st.inner_total, rho=st.rho, pbm=st.pbm,
    )
