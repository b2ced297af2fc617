"""The outer loop: augmented-Lagrangian multiplier and penalty updates, the PBM -> PHR phases,
termination on the KKT residuals of the original problem.

``init`` / ``step`` / ``terminate`` over :class:`OuterState`, carried by one
``lax.while_loop`` in :func:`solve_nlp`; each step runs one inner solve (:mod:`.newton`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxgrasp.nlp import kkt
from jaxgrasp.nlp.config import (FEAS_DECREASE, INNER_TOL0, INNER_TOL_FACTOR, PBM_INNER_TOL0, PROX0, PROX_DECAY,
                                 PROX_MIN, REG_MIN, REG_RESET, RHO_DROP_MIN, RHO_GROWTH, RHO_MAX, SolverConfig, Status)
from jaxgrasp.nlp.newton import InnerState, Subproblem, inner_init, inner_solve
from jaxgrasp.nlp.types import Multipliers, NLPResult, Residuals, StagewiseNLP


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class OuterState:
    """State of the outer (multiplier) loop."""

    w: jax.Array
    """Stage vectors of the last inner solution (kept at the previous ones if it was non-finite)."""
    p: jax.Array
    """Global variables, likewise."""
    mult: Multipliers
    """Multipliers of the next inner problem."""
    rho: jax.Array
    """Penalty of the next inner problem."""
    infeas: jax.Array
    """Progress measure (ALGENCAN's infeasibility) at the last outer iteration that made progress."""
    residuals: Residuals
    """KKT residuals at (w, p, mult)."""
    reg: jax.Array
    """Levenberg shift the last inner solve ended with (the next one starts at most REG_RESET)."""
    inner_tol: jax.Array
    """Gradient tolerance of the next inner solve."""
    prox: jax.Array
    """Proximal weight of the next inner solve."""
    it: jax.Array
    """Outer iterations of all phases."""
    inner_total: jax.Array
    """Newton steps of all phases."""
    status: jax.Array
    """int32 :class:`Status` code."""
    done: jax.Array
    """Stop (converged, infeasible, non-finite, limit, or skipped)."""
    stall: jax.Array
    """Consecutive settled outer iterations at RHO_MAX without progress."""
    acceptable: jax.Array
    """Consecutive outer iterations at an acceptable point (:func:`kkt.kkt_acceptable`)."""
    pbm: jax.Array
    """The current phase is PBM (else PHR)."""
    it0: jax.Array
    """``it`` when the current phase started (max_outer counts per phase)."""
    inner0: jax.Array
    """``inner_total`` when the current phase started (pbm_budget counts per phase)."""
    retried: jax.Array
    """The PBM phase has been restarted once already."""
    f: jax.Array
    """Cost at (w, p)."""


@dataclasses.dataclass(frozen=True)
class OuterProblem:
    """What the outer loop closes over: the problem and the two phase starts it may return to."""

    nlp: StagewiseNLP
    """Shapes and stage functions (static)."""
    data: Any
    """Per-node data (leading axis N+1)."""
    params: Any
    """Parameters of the stage functions."""
    cfg: SolverConfig
    """Solver configuration."""
    free_w: jax.Array
    """(N+1, n) 1 where w is free, 0 where fixed."""
    free_p: jax.Array
    """(n_p,) ones (every global variable is free)."""
    phr_start: OuterState
    """The PHR phase from the initial point (zero multipliers): the fallback."""
    pbm_retry: OuterState
    """The PBM phase from the initial point with the penalty pbm_retry_rho0: the one retry."""


def _phase_start(nlp, w0, p0, data, params, cfg, mult: Multipliers, rho, pbm: bool, start) -> OuterState:
    """The state at the initial point for a phase with the given multipliers and penalty;
    ``start`` = (f, cons, dual, primal) of the initial point under these multipliers."""
    f_start, cons_start, dual, primal_start = start
    dt = w0.dtype
    res = Residuals(primal_start, dual, kkt.complementarity(cons_start, mult))
    zero = jnp.array(0)
    return OuterState(
        w=w0, p=p0, mult=mult, rho=rho,
        infeas=jnp.maximum(kkt.infeasibility(cons_start, mult, rho), 1e-300), residuals=res,
        reg=jnp.asarray(REG_MIN, dt), inner_tol=jnp.asarray(PBM_INNER_TOL0 if pbm else INNER_TOL0, dt),
        prox=jnp.asarray(PROX0, dt), it=zero, inner_total=zero, status=jnp.int32(Status.MAX_ITERATIONS),
        done=jnp.array(False), stall=jnp.array(0), acceptable=jnp.array(0), pbm=jnp.array(pbm), it0=zero, inner0=zero,
        retried=jnp.array(False), f=f_start)


def init(nlp, w0, p0, fixed_w, data, params, cfg: SolverConfig, mult0, rho0, skip):
    """(OuterProblem, first OuterState): the PBM phase (or PHR without ``pbm_first``) at (w0, p0)."""
    dt = w0.dtype
    free_w = (~fixed_w).astype(dt)
    free_p = jnp.ones((nlp.n_p,), dt)
    if mult0 is None:
        mult0 = Multipliers.zeros(nlp, dt)
    # the PBM phase's multipliers must start positive
    mult0_pbm = dataclasses.replace(mult0, node_in=jnp.maximum(mult0.node_in, cfg.pbm_z0),
                                    link_in=jnp.maximum(mult0.link_in, cfg.pbm_z0))
    rho_init = jnp.asarray(cfg.rho0 if rho0 is None else rho0, dt)
    # the start point's cost, constraints and pullback, shared by both phases; the
    # stationarity under each phase's starting multipliers in one batched reverse pass
    f_start, cons_start, pull_start = kkt.evaluate_vjp(nlp, w0, p0, data, params)
    dual_pbm, dual_phr = kkt.stationarity_pair(pull_start, f_start, mult0_pbm, mult0, free_w, free_p)
    primal_start = kkt.primal_residual(cons_start)
    at_pbm = (f_start, cons_start, dual_pbm, primal_start)
    at_phr = (f_start, cons_start, dual_phr, primal_start)
    args = (nlp, w0, p0, data, params, cfg)
    phr0 = _phase_start(*args, mult0, rho_init, False, at_phr)
    pbm1 = _phase_start(*args, mult0_pbm, jnp.asarray(cfg.pbm_retry_rho0, dt), True, at_pbm)
    st0 = jax.lax.cond(cfg.pbm_first, lambda: _phase_start(*args, mult0_pbm, jnp.asarray(cfg.pbm_rho0, dt), True,
                                                           at_pbm), lambda: phr0)
    st0 = dataclasses.replace(st0, status=jnp.where(skip, jnp.int32(Status.INFEASIBLE), st0.status),
                              done=jnp.asarray(skip, bool))
    return OuterProblem(nlp, data, params, cfg, free_w, free_p, phr0, pbm1), st0


def _kkt(pr: OuterProblem, st: OuterState, cons, pull, f, primal):
    """(multipliers, residuals, converged) after the inner solve: the updated multipliers, or
    their cleaned copy (:func:`kkt.clean_multipliers`) when only that one passes the test."""
    mult_raw = kkt.update_multipliers(st.mult, cons, st.rho, st.pbm)
    mult_c = kkt.clean_multipliers(mult_raw, cons)
    dual, dual_c = kkt.stationarity_pair(pull, f, mult_raw, mult_c, pr.free_w, pr.free_p)
    compl, compl_c = kkt.complementarity(cons, mult_raw), kkt.complementarity(cons, mult_c)
    ok_raw = kkt.kkt_ok(pr.cfg, mult_raw, primal, dual, compl)
    use_c = ~ok_raw & kkt.kkt_ok(pr.cfg, mult_c, primal, dual_c, compl_c)
    mult = jax.tree_util.tree_map(lambda a, b: jnp.where(use_c, b, a), mult_raw, mult_c)
    res = Residuals(primal, jnp.where(use_c, dual_c, dual), jnp.where(use_c, compl_c, compl))
    return mult, res, ok_raw | use_c


def _next_phase(pr: OuterProblem, st: OuterState, new: OuterState, converged) -> OuterState:
    """A PBM phase that fails in any way (or runs over pbm_budget) starts again once from the
    initial point with the penalty pbm_retry_rho0 (if > 0), then hands over to PHR from there."""
    pbm_fail = st.pbm & ~converged & (new.done | (new.inner_total - st.inner0 >= pr.cfg.pbm_budget))
    retry = pbm_fail & ~st.retried & (pr.cfg.pbm_retry_rho0 > 0.0)
    restart = pbm_fail & ~retry
    counters = dict(it=new.it, it0=new.it, inner_total=new.inner_total, inner0=new.inner_total)
    fresh = dataclasses.replace(pr.phr_start, retried=st.retried, **counters)
    again = dataclasses.replace(pr.pbm_retry, retried=jnp.array(True), **counters)
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(retry, a, b), again, new)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(restart, a, b), fresh, new)


def _print(st: OuterState, inner: InnerState, res, infeas, p):
    jax.debug.print(
        "outer {it:3d} inner {ni:3d} gnorm {g:.2e} tol {tl:.1e} reg {reg:.1e} | primal {p:.2e} dual {d:.2e} "
        "compl {c:.2e} rho {rho:.1e} infeas {inf:.2e} p {pp} pbm {pbm}",
        it=st.it + 1, ni=inner.it, g=inner.grad_norm, tl=st.inner_tol, reg=inner.reg, p=res.primal,
        d=res.dual, c=res.compl, rho=st.rho, inf=infeas, pp=p, pbm=st.pbm)


def subproblem(pr: OuterProblem, st: OuterState) -> Subproblem:
    """The inner problem of the outer iteration at ``st``."""
    return Subproblem(pr.nlp, pr.data, pr.params, pr.cfg, st.mult, st.rho, st.pbm, st.w, st.p, st.prox,
                      pr.free_w, pr.free_p, st.inner_tol)


def inner_start(pr: OuterProblem, st: OuterState) -> InnerState:
    """The first state of the inner solve of the outer iteration at ``st`` (its shift at most
    REG_RESET; no step to take when ``st`` has stopped)."""
    return inner_init(subproblem(pr, st), jnp.minimum(st.reg, REG_RESET), stopped=st.done)


def step(pr: OuterProblem, st: OuterState) -> OuterState:
    """One outer iteration: an inner solve, then :func:`finish`."""
    return finish(pr, st, inner_solve(subproblem(pr, st), inner_start(pr, st)))


def finish(pr: OuterProblem, st: OuterState, inner: InnerState) -> OuterState:
    """The rest of an outer iteration after its inner solve ended at ``inner``: the multiplier
    update and KKT test, the penalty and inner-tolerance updates, the status, and a change of
    phase when PBM failed."""
    cfg = pr.cfg
    w, p = inner.w, inner.p
    f, cons, pull = kkt.evaluate_vjp(pr.nlp, w, p, pr.data, pr.params)
    primal = kkt.primal_residual(cons)
    infeas = kkt.infeasibility(cons, st.mult, st.rho)
    mult, res, converged = _kkt(pr, st, cons, pull, f, primal)
    # IPOPT's acceptable termination (SolverConfig.acceptable_iter)
    acceptable = jnp.where(kkt.kkt_acceptable(cfg, mult, res), st.acceptable + 1, 0)
    converged = converged | ((cfg.acceptable_iter > 0) & (acceptable >= cfg.acceptable_iter))
    # settled: the inner solve stopped by itself (solved, or no further decrease possible),
    # not at max_inner; an unsolved one says nothing about whether the multipliers or the
    # penalty are to blame, so only a settled one grows the penalty
    settled = (inner.grad_norm <= st.inner_tol) | inner.done
    progress = infeas <= FEAS_DECREASE * st.infeas
    grow = ~progress & (infeas > cfg.tol_primal) & settled
    rho = jnp.where(grow, jnp.minimum(st.rho * RHO_GROWTH, RHO_MAX), st.rho)
    # SolverConfig.floor_drop: at the rounding floor (the inner solve found no decrease above
    # rounding while its gradient was above tolerance) at a feasible, complementary point, a large
    # penalty holds stationarity above tol_dual; with accurate multipliers a smaller one has the
    # same minimiser (benchmarks/results/floor_drop_default.md)
    floor = inner.done & ~inner.failed & (inner.grad_norm > st.inner_tol)
    drop = (cfg.floor_drop & floor & (primal <= cfg.tol_primal) & (res.compl <= cfg.tol_compl) & ~converged
            & (st.rho > RHO_DROP_MIN))
    rho = jnp.where(drop, jnp.maximum(st.rho / RHO_GROWTH, RHO_DROP_MIN), rho)
    # infeasible: penalty already maximal, inner problem solved, violation no longer
    # decreasing: a stationary point of the infeasibility
    stall = jnp.where((st.rho >= RHO_MAX) & ~progress & (res.primal > cfg.tol_primal) & settled, st.stall + 1, 0)
    infeasible = (stall >= 2) & ~converged
    nonfinite = ~(jnp.all(jnp.isfinite(w)) & jnp.all(jnp.isfinite(p)) & jnp.isfinite(res.dual))
    it = st.it + 1
    limit = it - st.it0 >= cfg.max_outer
    status = jnp.select([nonfinite, converged, infeasible, limit],
                        [Status.NONFINITE, Status.CONVERGED, Status.INFEASIBLE, Status.MAX_ITERATIONS],
                        default=Status.MAX_ITERATIONS)
    if cfg.verbose:
        _print(st, inner, res, infeas, p)
    keep = ~nonfinite
    inner_tol = jnp.where(settled, jnp.maximum(st.inner_tol * INNER_TOL_FACTOR, 0.1 * cfg.tol_dual), st.inner_tol)
    new = OuterState(
        w=jnp.where(keep, w, st.w), p=jnp.where(keep, p, st.p), mult=mult, rho=rho,
        infeas=jnp.where(progress, infeas, st.infeas), residuals=res, reg=inner.reg, inner_tol=inner_tol,
        prox=jnp.where(settled, jnp.maximum(st.prox * PROX_DECAY, PROX_MIN), st.prox), it=it,
        inner_total=st.inner_total + inner.it, status=jnp.asarray(status, jnp.int32),
        done=nonfinite | converged | infeasible | limit, stall=stall, acceptable=acceptable, pbm=st.pbm, it0=st.it0, inner0=st.inner0,
        retried=st.retried, f=jnp.where(keep, f, st.f))
    return _next_phase(pr, st, new, converged)


def terminate(st: OuterState):
    """Whether the loop stops."""
    return st.done


def solve_nlp(
    nlp: StagewiseNLP,
    w0: Float[Array, "nodes n"],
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
    ``data`` is a pytree of per-node arrays (leading axis N+1). ``mult0``, ``rho0``: initial
    multipliers (default zero) and PHR penalty (default ``cfg.rho0``). ``skip`` (traced
    bool): return the initial point at once with status INFEASIBLE, for problems already
    known to be infeasible (a certificate), so that they cost no iterations in a batch.
    """
    pr, st0 = init(nlp, w0, p0, fixed_w, data, params, cfg, mult0, rho0, skip)
    st = jax.lax.while_loop(lambda s: ~terminate(s), lambda s: step(pr, s), st0)
    return NLPResult(w=st.w, p=st.p, mult=st.mult, residuals=st.residuals, objective=st.f, status=st.status,
                     outer_iterations=st.it, inner_iterations=st.inner_total, rho=st.rho, pbm=st.pbm)
