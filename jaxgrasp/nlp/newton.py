"""The inner solve: Levenberg-Marquardt trust-region Newton on L_A with the piecewise model.

Each Newton step minimises model + reg/2 |d|^2 (:mod:`.model`) by a few active-set passes,
each one a block-tridiagonal factorisation with the linearisation of the previous pass,
followed by a search along the segment from the current step to the pass's solution (a
pass is kept only when it lowers the regularised model). The step is accepted when the
actual decrease of L_A is at least ``TR_ACCEPT`` of the model's; the shift reg shrinks after
good steps and grows after poor ones. The derivatives are formed at each trial point and L_A
there comes from the same forward pass, so an accepted trial's derivatives serve the next
step: one derivative evaluation per Newton step and no separate one of L_A.

``inner_init`` / ``inner_step`` / ``inner_terminate`` over :class:`InnerState`, carried by
one ``lax.while_loop`` in :func:`inner_solve`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from jaxgrasp.nlp.config import (PASS_GAIN, REG_GROW, REG_GROW_WORSE, REG_MAX, REG_MIN, REG_SHRINK,
                                 SEGMENT_FIRST, SEGMENT_STEPS, TR_ACCEPT, SolverConfig)
from jaxgrasp.nlp.model import NewtonSystem, active_system, model_line
from jaxgrasp.nlp.penalty import al_value
from jaxgrasp.nlp.stages import ModelDerivatives, derivatives
from jaxgrasp.nlp.types import Multipliers, StagewiseNLP


@dataclasses.dataclass(frozen=True)
class Subproblem:
    """One inner problem: min over the free (w, p) of L_A(w, p) + prox/2 |(w, p) - (w_ref, p_ref)|^2.

    Closed over by the inner loop (never carried), so it may hold the static problem."""

    nlp: StagewiseNLP
    """Shapes and stage functions."""
    data: Any
    """Per-node data (leading axis N+1)."""
    params: Any
    """Parameters of the stage functions."""
    cfg: SolverConfig
    """Solver configuration (max_inner, second_order, verbose)."""
    mult: Multipliers
    """Multipliers of this outer iteration."""
    rho: jax.Array
    """Penalty of this outer iteration."""
    pbm: jax.Array
    """True: PBM inequality term; False: PHR."""
    w_ref: jax.Array
    """Proximal anchor: the outer iterate's stage vectors (also the start point)."""
    p_ref: jax.Array
    """Proximal anchor: the outer iterate's global variables."""
    prox: jax.Array
    """Proximal weight."""
    free_w: jax.Array
    """(N+1, n) 1 where w is free, 0 where fixed."""
    free_p: jax.Array
    """(n_p,) 1 where p is free."""
    tol: jax.Array
    """Gradient tolerance (max norm over the free variables) that ends the solve."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Step:
    """A step (dw, dp) from the current iterate."""

    dw: jax.Array
    """(N+1, n) stage-vector part."""
    dp: jax.Array
    """(n_p,) global part."""

    def sq(self):
        """|d|^2."""
        return jnp.sum(self.dw * self.dw) + jnp.sum(self.dp * self.dp)

    def toward(self, other: "Step", a) -> "Step":
        """self + a (other - self)."""
        return Step(self.dw + a * (other.dw - self.dw), self.dp + a * (other.dp - self.dp))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class InnerState:
    """State of the inner (Newton) loop."""

    w: jax.Array
    """Current stage vectors."""
    p: jax.Array
    """Current global variables."""
    value: jax.Array
    """L_A (proximal term included) at (w, p)."""
    grad_norm: jax.Array
    """Max |gradient| over the free variables at the start of the last step (inf before any)."""
    reg: jax.Array
    """Levenberg shift for the next step."""
    it: jax.Array
    """Newton steps taken."""
    done: jax.Array
    """Stopped by itself: gradient within tol, shift above REG_MAX, or no decrease left to gain."""
    failed: jax.Array
    """Stopped because the shift exceeded REG_MAX."""
    derivs: ModelDerivatives
    """Newton-model pieces at (w, p)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trial:
    """A proposed Newton step and what the trial point costs."""

    step: Step
    """The step (zero when the iterate has converged)."""
    reg: jax.Array
    """Levenberg shift the step was computed with."""
    ok: jax.Array
    """The factorisation succeeded."""
    pred: jax.Array
    """Decrease of L_A predicted by the model."""
    derivs: ModelDerivatives
    """Newton-model pieces at the trial point."""
    value: jax.Array
    """L_A at the trial point."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _Passes:
    """Carry of the active-set passes of one Newton step."""

    count: jax.Array
    """Passes made (the first one is made before the loop)."""
    step: Step
    """Best step so far."""
    value: jax.Array
    """Regularised model at that step."""
    moved: jax.Array
    """The last pass improved the step (else stop)."""


_derivatives = jax.jit(derivatives, static_argnums=(0, 8))


def model_at(sp: Subproblem, w, p):
    """Newton-model pieces at (w, p) and L_A there, proximal term included."""
    derivs, f, cons = _derivatives(sp.nlp, w, p, sp.data, sp.params, sp.mult, sp.rho, sp.pbm,
                                  sp.cfg.second_order is not False)
    prox = 0.5 * sp.prox * (jnp.sum(sp.free_w * (w - sp.w_ref) ** 2) + jnp.sum(sp.free_p * (p - sp.p_ref) ** 2))
    return derivs, al_value(f, cons, sp.mult, sp.rho, sp.pbm) + prox


def newton_system(sp: Subproblem, derivs: ModelDerivatives, w, p, d: Step) -> NewtonSystem:
    """The model's Newton system at the step d from (w, p), proximal term included."""
    s = active_system(derivs, sp.mult, sp.rho, d.dw, d.dp, sp.pbm)
    return dataclasses.replace(s, g_w=s.g_w + sp.prox * (w - sp.w_ref), g_p=s.g_p + sp.prox * (p - sp.p_ref),
                               D=s.D + sp.prox * jnp.eye(sp.nlp.n), P=s.P + sp.prox * jnp.eye(sp.nlp.n_p))


def solve_free(sp: Subproblem, sys: NewtonSystem, reg):
    """(Step, ok): the system's step over the free variables with the shift reg."""
    dw, dp, ok = sys.masked(sp.free_w, sp.free_p, reg).solve(sp.cfg.linear_solver)
    return Step(dw * sp.free_w, dp * sp.free_p), ok


def first_solve(sp: Subproblem, sys: NewtonSystem, reg_try, zero: Step):
    """(reg, ok, Step): the step with the smallest shift reg_try g^k that factorises
    (g = ``cfg.factor_growth``, k = 0, 1, ... up to REG_MAX, at most ``cfg.factor_attempts``
    values of k when that is > 0); a zero step, ok False and the next shift to try when none does."""
    attempts = jnp.asarray(sp.cfg.factor_attempts)
    attempts = jnp.where(attempts > 0, attempts, jnp.iinfo(jnp.int32).max)

    def unsolved(c):
        reg, ok, k, _ = c
        return (~ok) & (reg <= REG_MAX) & (k < attempts)

    def attempt(c):
        reg, _, k, _ = c
        d, ok = solve_free(sp, sys, reg)
        return jnp.where(ok, reg, reg * sp.cfg.factor_growth), ok, k + 1, d

    reg, ok, _, d = jax.lax.while_loop(unsolved, attempt, (reg_try, jnp.array(False), jnp.array(0), zero))
    return reg, ok, Step(jnp.where(ok, d.dw, 0.0), jnp.where(ok, d.dp, 0.0))


def regularised_extra(sp: Subproblem, w, p, reg, d: Step):
    """The proximal and Levenberg terms of the regularised model at the step d from (w, p)."""
    prox = sp.prox * (jnp.sum(sp.free_w * (w - sp.w_ref) * d.dw) + jnp.sum(sp.free_p * (p - sp.p_ref) * d.dp)) \
        + 0.5 * sp.prox * d.sq()
    return prox + 0.5 * reg * d.sq()


def segment_search(sp: Subproblem, derivs: ModelDerivatives, w, p, reg, d0: Step, d1: Step):
    """(Step, value): the best point of the regularised model on the segment from d0 to d1
    over the lengths 1, 1/2, ..., 2^-(SEGMENT_STEPS-1) (the model is convex along it, and a
    full step into rows that the linearisation switches on can raise it by orders of
    magnitude). The short lengths are evaluated only when the shortest of the first
    SEGMENT_FIRST is the best (along a convex line the later ones cannot then be better)."""
    alphas = 0.5 ** jnp.arange(SEGMENT_STEPS)
    line = model_line(derivs, sp.mult, sp.rho, d0.dw, d0.dp, d1.dw, d1.dp, sp.pbm)

    def values(al):
        ms_ = line(al) + jax.vmap(lambda a: regularised_extra(sp, w, p, reg, d0.toward(d1, a)))(al)
        return jnp.where(jnp.isfinite(ms_), ms_, jnp.inf)

    k0 = min(SEGMENT_FIRST, SEGMENT_STEPS)
    m_a = values(alphas[:k0])
    if k0 < SEGMENT_STEPS:
        m_b = jax.lax.cond(jnp.argmin(m_a) == k0 - 1, lambda: values(alphas[k0:]),
                           lambda: jnp.full((SEGMENT_STEPS - k0,), jnp.inf, m_a.dtype))
        ms = jnp.concatenate([m_a, m_b])
    else:
        ms = m_a
    j = jnp.argmin(ms)
    return d0.toward(d1, alphas[j]), ms[j]


def active_set_passes(sp: Subproblem, derivs: ModelDerivatives, w, p, reg, start: _Passes) -> _Passes:
    """Further active-set passes (same reg), each a factorisation at the linearisation of the
    current step and a segment search towards its solution, while a pass still buys
    PASS_GAIN of the regularised model and fewer than ``cfg.model_passes`` were made."""
    def more(c: _Passes):
        return (c.count < sp.cfg.model_passes) & c.moved

    def one_pass(c: _Passes) -> _Passes:
        d1, ok1 = solve_free(sp, newton_system(sp, derivs, w, p, c.step), reg)
        d1, m1 = segment_search(sp, derivs, w, p, reg, c.step, d1)
        better = ok1 & jnp.isfinite(m1) & (m1 < c.value - PASS_GAIN * jnp.abs(c.value))
        return _Passes(c.count + 1, jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), d1, c.step),
                       jnp.where(better, m1, c.value), better)

    return jax.lax.while_loop(more, one_pass, start)


def newton_step(sp: Subproblem, st: InnerState, sys0: NewtonSystem, reg_try) -> Trial:
    """The Newton step from ``st`` (its system ``sys0`` at the zero step), the trial's
    derivatives and L_A."""
    zero = Step(jnp.zeros_like(st.w), jnp.zeros_like(st.p))
    reg, ok, d = first_solve(sp, sys0, reg_try, zero)
    dn0 = jnp.sqrt(d.sq())
    d, m0 = segment_search(sp, st.derivs, st.w, st.p, reg, zero, d)
    alpha0 = jnp.sqrt(d.sq()) / jnp.maximum(dn0, 1e-300)
    passes = active_set_passes(sp, st.derivs, st.w, st.p, reg, _Passes(jnp.array(1), d, m0, ok))
    d = passes.step
    dd = d.sq()
    # the segment search's value is the regularised model at the kept step: without the
    # Levenberg term it is the model's (no second evaluation of every row's penalty)
    pred = -(passes.value - 0.5 * reg * dd)
    derivs_t, val = model_at(sp, st.w + d.dw, st.p + d.dp)
    if sp.cfg.verbose > 1:
        jax.debug.print("   inner {i:3d} |d| {d:.2e} pred {pr:.2e} trial {tv:.6e} a0 {a0:.2e} passes {np}",
                        i=st.it, d=jnp.sqrt(dd), pr=pred, tv=val, a0=alpha0, np=passes.count)
    return Trial(d, reg, ok, pred, derivs_t, val)


def shift_update(rule: str | None, reg, ratio, accept):
    """The next Levenberg shift from the ratio of actual to predicted decrease
    (:attr:`SolverConfig.reg_update`; None is "classic")."""
    if rule in (None, "classic"):
        return jnp.where(ratio > 0.75, reg / REG_SHRINK, jnp.where(ratio < 0.25, reg * REG_GROW, reg))
    if rule != "nielsen":
        raise ValueError(f"SolverConfig.reg_update = {rule!r}: expected 'classic' or 'nielsen'")
    r = jnp.clip(ratio, 0.0, 1.0)
    shrink = jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * r - 1.0) ** 3)
    grown = jnp.where(ratio < 0.0, reg * REG_GROW_WORSE, reg * REG_GROW)
    return jnp.where(accept & (ratio > 0.5), reg * shrink, jnp.where(ratio < 0.25, grown, reg))


def trust_region_update(sp: Subproblem, st: InnerState, trial: Trial, gnorm, converged) -> InnerState:
    """Accept or reject the trial by the ratio of actual to predicted decrease, and update the shift.

    A trial with a non-finite merit, or a step the model itself does not find better than
    staying, counts as a failed step: the shift grows and the step shrinks (a NaN ratio
    would leave reg unchanged and retry the same step forever)."""
    reg, val, pred = trial.reg, trial.value, trial.pred
    ratio = jnp.where(jnp.isfinite(val) & (pred > 0), (st.value - val) / jnp.maximum(pred, 1e-300), -jnp.inf)
    accept = trial.ok & jnp.isfinite(val) & (ratio >= TR_ACCEPT) & ~converged & (pred > 0)
    reg_next = shift_update(sp.cfg.reg_update, reg, ratio, accept)
    # no factorisation: first_solve has grown the shift past its last failed try
    reg_next = jnp.where(trial.ok, reg_next, reg)
    reg_next = jnp.where(converged, reg, jnp.maximum(reg_next, REG_MIN))
    failed = ~converged & (reg_next > REG_MAX)
    # nothing left to gain: the model predicts a relative decrease below rounding
    tiny = ~converged & trial.ok & (pred >= 0.0) & (pred <= 1e-15 * jnp.maximum(jnp.abs(st.value), 1.0))
    v_new = jnp.where(accept, val, st.value)
    if sp.cfg.verbose > 1:
        jax.debug.print("   inner {i:3d} merit {m:.12e} gnorm {g:.2e} reg {r:.1e} ratio {ra:.2e} acc {acc}",
                        i=st.it, m=v_new, g=gnorm, r=reg, ra=ratio, acc=accept)
    return InnerState(
        w=jnp.where(accept, st.w + trial.step.dw, st.w), p=jnp.where(accept, st.p + trial.step.dp, st.p),
        value=v_new, grad_norm=gnorm, reg=reg_next, it=st.it + 1, done=converged | failed | tiny, failed=failed,
        derivs=jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), trial.derivs, st.derivs))


def inner_init(sp: Subproblem, reg0, stopped=False) -> InnerState:
    """The state at the anchor (w_ref, p_ref), where the proximal term is 0; ``stopped``
    (traced bool) marks it done at once (a lane of a vmapped batch whose outer loop has stopped)."""
    w, p = sp.w_ref, sp.p_ref
    derivs, v0 = model_at(sp, w, p)
    return InnerState(w, p, v0, jnp.array(jnp.inf), jnp.asarray(reg0, w.dtype), jnp.array(0),
                      jnp.asarray(stopped, bool), jnp.array(False), derivs)


def inner_step(sp: Subproblem, st: InnerState) -> InnerState:
    """One Newton iteration; an iterate whose gradient is within tol stops before any factorisation."""
    zero = Step(jnp.zeros_like(st.w), jnp.zeros_like(st.p))
    sys0 = newton_system(sp, st.derivs, st.w, st.p, zero)
    gnorm = jnp.maximum(jnp.max(jnp.abs(sys0.g_w * sp.free_w)), jnp.max(jnp.abs(sys0.g_p * sp.free_p)))
    converged = gnorm <= sp.tol
    reg_try = jnp.clip(st.reg, REG_MIN, REG_MAX)

    def stay():
        return Trial(zero, reg_try, jnp.array(True), jnp.zeros_like(st.value), st.derivs, st.value)

    # under vmap this is a select and both run; alone, a converged iterate pays no step
    trial = jax.lax.cond(converged, stay, lambda: newton_step(sp, st, sys0, reg_try))
    return trust_region_update(sp, st, trial, gnorm, converged)


def inner_terminate(sp: Subproblem, st: InnerState):
    """Stopped by itself, or max_inner steps taken."""
    return st.done | (st.it >= sp.cfg.max_inner)


def inner_solve(sp: Subproblem, start: InnerState) -> InnerState:
    """Run the inner loop from ``start`` (:func:`inner_init`).

    A start marked ``stopped`` takes no step: under ``vmap`` a stopped lane's outer step is
    still computed (and discarded), and its inner loop from the final state could otherwise
    run to max_inner in every later outer iteration of the batch (``benchmarks/results/gpu_runs.md``,
    the held-out batch)."""
    return jax.lax.while_loop(lambda st: ~inner_terminate(sp, st), lambda st: inner_step(sp, st), start)
