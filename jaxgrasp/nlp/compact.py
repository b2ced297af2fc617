"""A batch without lockstep: a fixed number of slots, each solving one problem of a queue,
one Newton step per round.

A vmapped :func:`~jaxgrasp.nlp.solve_nlp` runs every problem of the batch until the slowest
one stops (a ``while_loop`` under ``vmap`` iterates while any lane is still running), and
inside each outer iteration its inner loop runs until the lane with the most Newton steps
in that iteration stops: a batch of problems unlike each other (new paths) pays about
max_inner steps per outer iteration. Here both loops are one: every round takes one Newton
step in each slot whose inner solve is running; a slot whose inner solve ended makes its
outer update (multipliers, penalty, phase) and starts its next inner solve in the same round
(at most ceil(slots / UPDATE_SHARE) slots a round, computed on gathered copies; the others
wait a round); a slot whose problem stopped writes its result, and the next problem of the
queue takes it. The batch then runs about as long as its average problem's Newton steps (times
``len / slots``) plus the slowest one's tail. Each problem takes exactly the iterations it
takes alone: only the schedule differs (``tests/test_planner.py``, the queue batch).

Memory: the starting states of every problem of the queue and their results are held at
once (a few multiples of the stage vectors and multipliers per problem); the working set
of the iterations (the derivatives and factorisations) is ``slots`` problems'.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from jaxgrasp.nlp import outer
from jaxgrasp.nlp.config import SolverConfig
from jaxgrasp.nlp.newton import InnerState, inner_step, inner_terminate
from jaxgrasp.nlp.outer import OuterProblem, OuterState
from jaxgrasp.nlp.types import NLPResult, StagewiseNLP


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Lane:
    """The per-problem part of an :class:`~jaxgrasp.nlp.outer.OuterProblem` (a pytree, so it can be
    gathered into a slot)."""

    params: Any
    """Parameters of the stage functions."""
    phr_start: OuterState
    """The PHR fallback's start (see OuterProblem)."""
    pbm_retry: OuterState
    """The PBM retry's start (see OuterProblem)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Schedule:
    """Carry of the slot loop."""

    index: jax.Array
    """(slots,) int32: the queue position each slot is solving; ``len`` for an empty slot."""
    lane: Lane
    """(slots, ...) the problems in the slots."""
    state: OuterState
    """(slots, ...) their outer states."""
    inner: InnerState
    """(slots, ...) the inner solves of their current outer iterations."""
    next: jax.Array
    """Queue position of the next problem to start."""
    results: OuterState
    """(len, ...) the final state of every problem (its start until it has run)."""
    rounds: jax.Array
    """Rounds of the slot batch so far (each is one vmapped Newton step)."""


UPDATE_SHARE = 4
"""At most ceil(slots / UPDATE_SHARE) slots make their outer update (and their next inner
start) in one round, on gathered copies: computed for every slot it cost about as much as the
round's Newton step, and in a large batch some slot ends its inner solve in nearly every round
(held-out batch of 64 on the CPU: 0.89-0.90x the time; benchmarks/results/gpu_runs.md)."""


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda a: a[idx], tree)


def _where(mask, a_tree, b_tree):
    def sel(a, b):
        m = mask.reshape(mask.shape + (1,) * (a.ndim - 1))
        return jnp.where(m, a, b)
    return jax.tree_util.tree_map(sel, a_tree, b_tree)


def _turnover(s: Schedule, ist: InnerState, ended, want, lanes: Lane, starts: OuterState, finish,
              begin, K: int) -> Schedule:
    """The ``want`` slots (inner solve ``ended``, or problem stopped: one skipped by its
    certificate starts stopped), at most K of them: outer update, result, refill, next inner
    start, computed on those K gathered slots only. ``lanes`` and ``starts``: the queue's problems
    and their starting states; ``finish`` and ``begin``: a slot's outer update and inner start."""
    B, Q = s.index.shape[0], s.results.it.shape[0]
    sel = jnp.nonzero(want, size=K, fill_value=B)[0]
    valid = sel < B
    g = jnp.minimum(sel, B - 1)
    lane, st0, ist0, idx = _take(s.lane, g), _take(s.state, g), _take(ist, g), s.index[g]
    upd = valid & ended[g]
    st = _where(upd, jax.vmap(finish)(lane, st0, ist0), st0)
    finished = st.done & valid
    results = jax.tree_util.tree_map(
        lambda r, v: r.at[jnp.where(finished, idx, Q)].set(v, mode="drop"), s.results, st)
    # finished slots take the next problems of the queue, in slot order
    pos = s.next + jnp.cumsum(finished.astype(jnp.int32)) - 1
    refill = finished & (pos < Q)
    idx = jnp.where(refill, pos, jnp.where(finished, Q, idx)).astype(jnp.int32)
    take = jnp.clip(idx, 0, Q - 1)
    lane = _where(refill, _take(lanes, take), lane)
    st = _where(refill, _take(starts, take), st)
    again = (upd & ~st.done) | refill
    ist1 = _where(again, jax.vmap(begin)(lane, st), ist0)
    put = jnp.where(valid, sel, B)

    def back(full, part):
        return jax.tree_util.tree_map(lambda a, b: a.at[put].set(b, mode="drop"), full, part)

    return Schedule(s.index.at[put].set(idx, mode="drop"), back(s.lane, lane), back(s.state, st),
                    back(ist, ist1), s.next + jnp.sum(finished, dtype=jnp.int32), results, s.rounds)


def solve_nlp_compacted(nlp: StagewiseNLP, w0, p0, fixed_w, data, params, cfg: SolverConfig = SolverConfig(),
                        skip=None, *, slots: int) -> tuple[NLPResult, jax.Array]:
    """Solve a queue of problems (leading axis of ``w0``, ``p0``, ``params``, ``skip``; ``fixed_w``,
    ``data`` and ``cfg`` shared) with ``slots`` of them in flight at a time.

    Returns the batched :class:`NLPResult` in queue order, the same as a vmapped
    :func:`~jaxgrasp.nlp.solve_nlp` (each problem's iterates are its own), and the number of
    rounds (vmapped Newton steps) the schedule ran.
    """
    Q = int(jnp.shape(w0)[0])
    B = max(1, min(int(slots), Q))
    if skip is None:
        skip = jnp.zeros((Q,), bool)

    def start(w0_i, p0_i, prm_i, skip_i):
        pr, st = outer.init(nlp, w0_i, p0_i, fixed_w, data, prm_i, cfg, None, None, skip_i)
        return Lane(pr.params, pr.phr_start, pr.pbm_retry), st

    lanes, starts = jax.vmap(start)(w0, p0, params, skip)
    free_w, free_p = (~fixed_w).astype(w0.dtype), jnp.ones((nlp.n_p,), w0.dtype)

    def problem(lane: Lane) -> OuterProblem:
        return OuterProblem(nlp, data, lane.params, cfg, free_w, free_p, lane.phr_start, lane.pbm_retry)

    def newton(lane: Lane, st: OuterState, ist: InnerState):
        """(inner state after this round's step, whether its inner solve has ended)."""
        sp = outer.subproblem(problem(lane), st)
        # under vmap a select: an ended slot's step is computed and discarded
        ist = jax.lax.cond(inner_terminate(sp, ist), lambda: ist, lambda: inner_step(sp, ist))
        return ist, inner_terminate(sp, ist)

    def finish(lane: Lane, st: OuterState, ist: InnerState) -> OuterState:
        return outer.finish(problem(lane), st, ist)

    def begin(lane: Lane, st: OuterState) -> InnerState:
        return outer.inner_start(problem(lane), st)

    first = jnp.arange(B, dtype=jnp.int32)
    lane0, state0 = _take(lanes, first), _take(starts, first)
    sched0 = Schedule(first, lane0, state0, jax.vmap(begin)(lane0, state0), jnp.int32(B), starts, jnp.int32(0))
    K = -(-B // UPDATE_SHARE)     # ceil(B / UPDATE_SHARE) >= 1

    def running(s: Schedule):
        return jnp.any(s.index < Q)

    def body(s: Schedule) -> Schedule:
        ist, ended = jax.vmap(newton)(s.lane, s.state, s.inner)
        active = s.index < Q
        ended = ended & ~s.state.done & active
        want = (ended | s.state.done) & active
        # a slot whose inner solve ended and that is not among this round's K waits (its inner
        # state stays ended: it takes no step) for a later round
        s = jax.lax.cond(jnp.any(want), lambda: _turnover(s, ist, ended, want, lanes, starts, finish, begin, K),
                         lambda: dataclasses.replace(s, inner=ist))
        return dataclasses.replace(s, rounds=s.rounds + 1)

    s = jax.lax.while_loop(running, body, sched0)
    r = s.results
    res = NLPResult(w=r.w, p=r.p, mult=r.mult, residuals=r.residuals, objective=r.f, status=r.status,
                    outer_iterations=r.it, inner_iterations=r.inner_total, rho=r.rho, pbm=r.pbm)
    return res, s.rounds
