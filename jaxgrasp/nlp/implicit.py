"""Derivatives of a solved :class:`StagewiseNLP` with respect to its parameters, by the implicit
function theorem at the converged KKT point (never through the solver's iterations).

At a KKT point (x*, y*, z*) of  min f(x, θ)  s.t.  c(x, θ) = 0, g(x, θ) <= 0  whose active
set A (the equalities and the inequality rows with z > -g, see :func:`active_set`) stays
active, the map θ -> (x*, λ*_A) solves

    [ H   A' ] [ dx ]     [ ∂_θ ∇_x L ]
    [ A   0  ] [ dλ ] = - [ ∂_θ c_A   ] dθ,      H = ∇²_xx L,  A = ∂_x c_A,

over the free variables (fixed entries of w stay fixed). Every block comes from the same stage
functions the solver uses (:func:`jaxgrasp.nlp.stages.derivatives` with exact curvature, the
Lagrangian's weights being the multipliers themselves), so H and each stage's rows of A live on
the stages: H + rho A'A has the solver's arrowhead block-tridiagonal form. The saddle-point
system is solved by iterative refinement with that penalty-regularised matrix as the
preconditioner (the method of multipliers on the equality QP): each pass is one banded solve
with the factors formed once (:mod:`.blocktri`), and the refinement's residual is that of the
exact saddle-point system. Nothing dense of the problem's size is formed.

:func:`implicit_point` returns (w*, p*) unchanged in value with this derivative attached
(``jax.custom_jvp``): forward mode directly; reverse mode by JAX's transposition of the rule
(the refinement is a fixed number of linear passes, so the transpose is exact); ``vmap`` over
everything. Points that did not converge give NaN derivatives. Degenerate rows (active with a
zero multiplier, or inactive at zero slack) are counted in :class:`ActiveSet`; the derivative is
then the one-sided one of the active set as identified. :func:`lagrangian` gives the envelope
theorem's check dJ*/dθ = ∂L/∂θ (x*, λ*) as one reverse pass.

Imports nothing from the grasp model.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxgrasp.nlp.blocktri import block_tridiag_factor, block_tridiag_solve
from jaxgrasp.nlp.config import Status
from jaxgrasp.nlp.model import arrowhead, stage_steps
from jaxgrasp.nlp.stages import derivatives, evaluate, tail
from jaxgrasp.nlp.types import Multipliers, StagewiseNLP


def _static(default):
    return dataclasses.field(default=default, metadata=dict(static=True))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ImplicitConfig:
    """Settings of the implicit derivative (traced leaves but ``refine``, which fixes the program)."""

    rho: float | jax.Array = 1e6
    """Penalty of the preconditioner H + rho A'A (scaled rows): large enough that the
    refinement contracts by ~1/(rho sigma) per pass, small enough to keep the banded factor
    well conditioned in float64."""
    reg: float | jax.Array = 0.0
    """Shift added to the free diagonal of the preconditioner (the refinement removes its
    effect on the answer); raise it only if the factorisation fails."""
    degenerate_tol: float | jax.Array = 1e-6
    """A row whose |g| and multiplier are both below this (scaled units) is degenerate."""
    refine: int = _static(5)
    """Refinement passes (banded solves with one factorisation); static, a fixed count so that
    reverse mode is the exact transpose."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ActiveSet:
    """The inequality rows held active by the derivative, and the degenerate ones."""

    node_in: Float[Array, "*b nodes m_in"]
    """1.0 where a node inequality row is active (multiplier above its slack), else 0.0."""
    link_in: Float[Array, "*b nodes-1 l_in"]
    """Same for the link inequality rows."""
    node_margin: Float[Array, "*b nodes m_in"]
    """max(|g|, z) of each node row: its distance from degeneracy (both zero)."""
    link_margin: Float[Array, "*b nodes-1 l_in"]
    """Same for the link rows."""
    tol: jax.Array
    """The degeneracy tolerance the margins are compared with."""

    @property
    def n_active(self) -> jax.Array:
        return jnp.sum(self.node_in) + jnp.sum(self.link_in)

    @property
    def n_degenerate(self) -> jax.Array:
        """Rows with margin <= tol."""
        return jnp.sum(self.node_margin <= self.tol) + jnp.sum(self.link_margin <= self.tol)

    def worst(self):
        """(kind 0 node / 1 link, stage k, row i, margin) of the row closest to degeneracy."""
        big = jnp.inf
        mn = jnp.min(self.node_margin, initial=big)
        ml = jnp.min(self.link_margin, initial=big)
        in_node = mn <= ml
        kn, inn = jnp.unravel_index(jnp.argmin(self.node_margin), self.node_margin.shape) \
            if self.node_margin.size else (0, 0)
        kl, inl = jnp.unravel_index(jnp.argmin(self.link_margin), self.link_margin.shape) \
            if self.link_margin.size else (0, 0)
        return (jnp.where(in_node, 0, 1), jnp.where(in_node, kn, kl), jnp.where(in_node, inn, inl),
                jnp.minimum(mn, ml))


def active_set(nlp: StagewiseNLP, w, p, mult: Multipliers, data, params, tol=1e-6) -> ActiveSet:
    """Active inequality rows (z > -g and z > 0: the multiplier outweighs the slack, the rule a
    strictly complementary point satisfies with room) and each row's degeneracy margin."""
    _, _, ni, _, li = evaluate(nlp, w, p, data, params)

    def act(g, z):
        return ((z > -g) & (z > 0.0)).astype(g.dtype)

    def margin(g, z):
        return jnp.maximum(jnp.abs(g), jnp.abs(z))

    return ActiveSet(act(ni, mult.node_in), act(li, mult.link_in), margin(ni, mult.node_in),
                     margin(li, mult.link_in), jnp.asarray(tol, w.dtype))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class KKTSystem:
    """The active-set KKT matrix of one point, by stages, and the factors of its preconditioner."""

    Hn: Float[Array, "*b nodes nvn nvn"]
    """Hessian of the Lagrangian of each node stage over [w_k, p]."""
    Hl: Float[Array, "*b nodes-1 nvl nvl"]
    """Hessian of the Lagrangian of each link stage over [w_k, w_k+1, p]."""
    Jn: Float[Array, "*b nodes rn nvn"]
    """Active rows of each node stage (equalities, then inequalities; inactive ones zero)."""
    Jl: Float[Array, "*b nodes-1 rl nvl"]
    """Active rows of each link stage."""
    free_w: Float[Array, "*b nodes n"]
    """1 where w is free."""
    free_p: Float[Array, "*b n_p"]
    """1 where p is free."""
    rho: jax.Array
    """Penalty of the preconditioner."""
    L: Float[Array, "*b nodes n n"]
    """Block Cholesky factors of the preconditioner's stage part."""
    C: Float[Array, "*b nodes-1 n n"]
    """Their sub-diagonal blocks."""
    X: Float[Array, "*b nodes n n_p"]
    """(stage part)^-1 times the border."""
    Ls: Float[Array, "*b n_p n_p"]
    """Cholesky factor of the Schur complement on p."""
    B: Float[Array, "*b nodes n n_p"]
    """Border blocks of the preconditioner."""

    @property
    def ok(self) -> jax.Array:
        """The preconditioner factorised (positive definite)."""
        return jnp.all(jnp.isfinite(self.L)) & jnp.all(jnp.isfinite(self.Ls))


def _scatter(n, gn, gl):
    """Per-stage vectors (nodes over [w_k, p], links over [w_k, w_k+1, p]) summed into (g_w, g_p)."""
    zero = jnp.zeros((1, n), gn.dtype)
    g_w = gn[:, :n] + jnp.concatenate([gl[:, :n], zero], 0) + jnp.concatenate([zero, gl[:, n:2 * n]], 0)
    g_p = jnp.sum(gn[:, n:], 0) + jnp.sum(gl[:, 2 * n:], 0)
    return g_w, g_p


def _stage_vectors(w, p):
    K, n_p = w.shape[0], p.shape[0]
    Vn = jnp.concatenate([w, jnp.broadcast_to(p, (K, n_p))], -1)
    Vl = jnp.concatenate([w[:-1], w[1:], jnp.broadcast_to(p, (K - 1, n_p))], -1)
    return Vn, Vl


def kkt_system(nlp: StagewiseNLP, w, p, mult: Multipliers, fixed_w, data, params, active: ActiveSet,
               cfg: ImplicitConfig = ImplicitConfig()) -> KKTSystem:
    """The active-set KKT system at (w, p, mult) and its factorised preconditioner."""
    n = nlp.n
    dt = w.dtype
    # rho = 0 and PHR weights: the Hessian of f + y'c + z'g with the multipliers as they are
    md, _, _ = derivatives(nlp, w, p, data, params, mult, jnp.zeros((), dt), pbm=False, second_order=True)
    Vn, Vl = _stage_vectors(w, p)

    def node_eq(v, d):
        return nlp.node_fn(v[:n], v[n:], d, params)[1]

    def link_eq(v, d):
        return nlp.link_fn(v[:n], v[n:2 * n], v[2 * n:], d, params)[1]

    Jne = jax.vmap(jax.jacfwd(node_eq))(Vn, data)
    Jle = jax.vmap(jax.jacfwd(link_eq))(Vl, tail(data))
    Jn = jnp.concatenate([Jne, md.node.jac_in * active.node_in[..., None]], 1)
    Jl = jnp.concatenate([Jle, md.link.jac_in * active.link_in[..., None]], 1)
    rho = jnp.asarray(cfg.rho, dt)
    Hn, Hl = md.node.hess, md.link.hess
    Pn = Hn + rho * jnp.einsum("kri,krj->kij", Jn, Jn)
    Pl = Hl + rho * jnp.einsum("kri,krj->kij", Jl, Jl)
    free_w = (~fixed_w).astype(dt)
    free_p = jnp.ones((nlp.n_p,), dt)
    zn = jnp.zeros(Pn.shape[:2], dt)
    zl = jnp.zeros(Pl.shape[:2], dt)
    pre = arrowhead(n, zn, Pn, zl, Pl).masked(free_w, free_p, jnp.asarray(cfg.reg, dt))
    L, C = block_tridiag_factor(pre.D, pre.E)
    X = block_tridiag_solve(L, C, pre.B)
    S = pre.P - jnp.einsum("kip,kiq->pq", pre.B, X)
    Ls = jnp.linalg.cholesky(0.5 * (S + S.T))
    return KKTSystem(Hn, Hl, Jn, Jl, free_w, free_p, rho, L, C, X, Ls, pre.B)


def _precondition(sys: KKTSystem, r_w, r_p):
    """The preconditioner's solve (H + rho A'A) [x_w; x_p] = [r_w; r_p] over the free variables."""
    y = block_tridiag_solve(sys.L, sys.C, (r_w * sys.free_w)[..., None])[..., 0]
    x_p = jax.scipy.linalg.cho_solve((sys.Ls, True), r_p * sys.free_p - jnp.einsum("kip,ki->p", sys.B, y))
    x_w = y - jnp.einsum("kip,p->ki", sys.X, x_p)
    return x_w * sys.free_w, x_p * sys.free_p


def kkt_apply(sys: KKTSystem, dw, dp, lam_n, lam_l):
    """The KKT matrix times [dw, dp; lam]: (H dx + A' lam over the free variables, A dx by stages)."""
    n = dw.shape[-1]
    dw, dp = dw * sys.free_w, dp * sys.free_p
    vn, vl = stage_steps(dw, dp)
    hn = jnp.einsum("kij,kj->ki", sys.Hn, vn) + jnp.einsum("kri,kr->ki", sys.Jn, lam_n)
    hl = jnp.einsum("kij,kj->ki", sys.Hl, vl) + jnp.einsum("kri,kr->ki", sys.Jl, lam_l)
    g_w, g_p = _scatter(n, hn, hl)
    return (g_w * sys.free_w, g_p * sys.free_p, jnp.einsum("kri,ki->kr", sys.Jn, vn),
            jnp.einsum("kri,ki->kr", sys.Jl, vl))


def _maxabs(*xs):
    return jnp.max(jnp.stack([jnp.max(jnp.abs(x), initial=0.0) for x in xs]))


def solve_kkt(sys: KKTSystem, a_w, a_p, b_n, b_l, steps: int = 5):
    """Solve K [dx; lam] = -[a; b] by ``steps`` passes of iterative refinement preconditioned by
    H + rho A'A (each pass: δx = P^-1 (-r_x - rho A' r_c), δλ = rho (A δx + r_c), the exact
    saddle-point residual r recomputed). Returns (dw, dp, lam_n, lam_l, relative residual
    max|K z + rhs| / max|rhs|)."""
    n = a_w.shape[-1]
    zeros = (jnp.zeros_like(a_w), jnp.zeros_like(a_p), jnp.zeros_like(b_n), jnp.zeros_like(b_l))
    z = zeros
    a_w, a_p = a_w * sys.free_w, a_p * sys.free_p
    for _ in range(steps):
        kw, kp, kn, kl = kkt_apply(sys, *z)
        rw, rp, rn, rl = kw + a_w, kp + a_p, kn + b_n, kl + b_l
        tw, tp = _scatter(n, jnp.einsum("kri,kr->ki", sys.Jn, rn), jnp.einsum("kri,kr->ki", sys.Jl, rl))
        dxw, dxp = _precondition(sys, -rw - sys.rho * tw, -rp - sys.rho * tp)
        vn, vl = stage_steps(dxw, dxp)
        dln = sys.rho * (jnp.einsum("kri,ki->kr", sys.Jn, vn) + rn)
        dll = sys.rho * (jnp.einsum("kri,ki->kr", sys.Jl, vl) + rl)
        z = (z[0] + dxw, z[1] + dxp, z[2] + dln, z[3] + dll)
    kw, kp, kn, kl = kkt_apply(sys, *z)
    res = _maxabs(kw + a_w, kp + a_p, kn + b_n, kl + b_l)
    scale = jnp.maximum(_maxabs(a_w, a_p, b_n, b_l), jnp.finfo(a_w.dtype).tiny)
    return z[0], z[1], z[2], z[3], res / scale


def lagrangian(nlp: StagewiseNLP, w, p, mult: Multipliers, data, params):
    """L = f + y'c + z'g at (w, p) with the multipliers ``mult`` (the solver's sign convention)."""
    f, ne, ni, le, li = evaluate(nlp, w, p, data, params)
    return (f + jnp.sum(mult.node_eq * ne) + jnp.sum(mult.node_in * ni) + jnp.sum(mult.link_eq * le)
            + jnp.sum(mult.link_in * li))


def parametric_rhs(nlp: StagewiseNLP, w, p, mult: Multipliers, data, params, active: ActiveSet, dparams):
    """(a_w, a_p, b_n, b_l): the directional derivative along ``dparams`` of the gradient of the
    Lagrangian over (w, p) and of the active rows (by stages, in the layout of KKTSystem.Jn, Jl)."""
    def grad_x(prm):
        return jax.grad(lambda w_, p_: lagrangian(nlp, w_, p_, mult, data, prm), argnums=(0, 1))(w, p)

    def rows(prm):
        _, ne, ni, le, li = evaluate(nlp, w, p, data, prm)
        return (jnp.concatenate([ne, ni * active.node_in], 1), jnp.concatenate([le, li * active.link_in], 1))

    (_, (a_w, a_p)) = jax.jvp(grad_x, (params,), (dparams,))
    (_, (b_n, b_l)) = jax.jvp(rows, (params,), (dparams,))
    return a_w, a_p, b_n, b_l


def active_multipliers(mult: Multipliers, active: ActiveSet) -> Multipliers:
    """The multipliers of the active set: those of inactive inequality rows set to zero (the
    solver's may keep tiny positive values there)."""
    return dataclasses.replace(mult, node_in=mult.node_in * active.node_in, link_in=mult.link_in * active.link_in)


def _tangent_solve(nlp, w, p, mult, status, fixed_w, data, params, active, cfg, dparams):
    """(dw, dp, relative residual) of the implicit derivative along ``dparams``."""
    mult = active_multipliers(mult, active)
    sys = kkt_system(nlp, w, p, mult, fixed_w, data, params, active, cfg)
    a_w, a_p, b_n, b_l = parametric_rhs(nlp, w, p, mult, data, params, active, dparams)
    dw, dp, _, _, res = solve_kkt(sys, a_w, a_p, b_n, b_l, cfg.refine)
    # a point that is not a converged KKT point has no implicit derivative: NaN, by a primal factor
    # (a multiplication keeps the rule linear in the tangents, so reverse mode transposes it)
    bad = jnp.where((status == Status.CONVERGED) & sys.ok, 1.0, jnp.nan)
    return dw * bad, dp * bad, res


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _implicit(nlp, w, p, mult, status, fixed_w, data, params, active, cfg):
    return w, p


@_implicit.defjvp
def _implicit_jvp(nlp, primals, tangents):
    w, p, mult, status, fixed_w, data, params, active, cfg = primals
    dparams = tangents[6]
    dw, dp, _ = _tangent_solve(nlp, w, p, mult, status, fixed_w, data, params, active, cfg, dparams)
    return (w, p), (dw, dp)


def implicit_point(nlp: StagewiseNLP, w, p, mult: Multipliers, status, fixed_w, data, params,
                   active: ActiveSet, cfg: ImplicitConfig = ImplicitConfig()):
    """(w, p) as functions of ``params`` with the implicit derivative at this KKT point.

    The values are ``w``, ``p`` (a solver's result; no gradient flows into or through them, nor
    through ``mult``). Differentiating the output along ``params`` solves the active-set KKT
    system of :mod:`this module <jaxgrasp.nlp.implicit>`; NaN unless ``status`` is CONVERGED.
    """
    sg = jax.lax.stop_gradient
    return _implicit(nlp, sg(w), sg(p), sg(mult), sg(status), fixed_w, data, params, sg(active), cfg)


def tangent_residual(nlp: StagewiseNLP, w, p, mult: Multipliers, fixed_w, data, params, active: ActiveSet,
                     dparams, cfg: ImplicitConfig = ImplicitConfig()):
    """Relative residual of the structured KKT solve along ``dparams`` (its accuracy check)."""
    return _tangent_solve(nlp, w, p, mult, jnp.int32(Status.CONVERGED), fixed_w, data, params, active, cfg,
                          dparams)[2]


def kkt_residual(nlp: StagewiseNLP, w, p, mult: Multipliers, data, params, active: ActiveSet):
    """(r_w, r_p, r_n, r_l): the KKT equations of the active set at (w, p, mult): the gradient of
    the Lagrangian over (w, p) and the active rows' values (layout of KKTSystem.Jn, Jl)."""
    mult = active_multipliers(mult, active)
    r_w, r_p = jax.grad(lambda w_, p_: lagrangian(nlp, w_, p_, mult, data, params), argnums=(0, 1))(w, p)
    _, ne, ni, le, li = evaluate(nlp, w, p, data, params)
    return r_w, r_p, jnp.concatenate([ne, ni * active.node_in], 1), jnp.concatenate([le, li * active.link_in], 1)


def newton_polish(nlp: StagewiseNLP, w, p, mult: Multipliers, fixed_w, data, params, active: ActiveSet,
                  steps: int = 3, cfg: ImplicitConfig = ImplicitConfig()):
    """Newton's method on the KKT equations of a fixed active set from (w, p, mult): the KKT point
    of that active set to rounding, beyond the solver's tolerances (a reference for finite
    differences of re-solves). Returns (w, p, mult, max residual before the last step)."""
    m_eq, l_eq = nlp.m_eq, nlp.l_eq
    free_w = (~fixed_w).astype(w.dtype)

    def step(_, carry):
        w, p, mult, _ = carry
        r_w, r_p, r_n, r_l = kkt_residual(nlp, w, p, mult, data, params, active)
        res = _maxabs(r_w * free_w, r_p, r_n, r_l)
        sys = kkt_system(nlp, w, p, mult, fixed_w, data, params, active, cfg)
        dw, dp, ln, ll, _ = solve_kkt(sys, r_w, r_p, r_n, r_l, cfg.refine)
        mult = Multipliers(node_eq=mult.node_eq + ln[:, :m_eq], node_in=mult.node_in + ln[:, m_eq:] * active.node_in,
                           link_eq=mult.link_eq + ll[:, :l_eq], link_in=mult.link_in + ll[:, l_eq:] * active.link_in)
        return w + dw, p + dp, mult, res

    # a loop, not unrolled: one copy of the KKT assembly in the program (this is not differentiated)
    return jax.lax.fori_loop(0, steps, step, (w, p, active_multipliers(mult, active), jnp.zeros((), w.dtype)))


def dense_kkt(sys: KKTSystem):
    """The KKT matrix as a dense array over [w (flattened), p, node rows, link rows] (for tests at
    small N: the structured solve is checked against a dense one of the same matrix)."""
    K, n = sys.free_w.shape
    n_p = sys.free_p.shape[0]
    rn, rl = sys.Jn.shape[1], sys.Jl.shape[1]
    sizes = (K * n, n_p, K * rn, (K - 1) * rl)
    total = sum(sizes)

    def col(e):
        i0 = 0
        parts = []
        for s_, shape in zip(sizes, ((K, n), (n_p,), (K, rn), (K - 1, rl))):
            parts.append(e[i0:i0 + s_].reshape(shape))
            i0 += s_
        out = kkt_apply(sys, *parts)
        return jnp.concatenate([o.reshape(-1) for o in out])

    return jax.vmap(col)(jnp.eye(total)).T


__all__ = ["ActiveSet", "ImplicitConfig", "KKTSystem", "active_multipliers", "active_set", "dense_kkt", "implicit_point", "kkt_apply",
           "kkt_residual", "kkt_system", "lagrangian", "newton_polish", "parametric_rhs", "solve_kkt", "tangent_residual"]
