"""KKT residuals of the original problem, the multiplier updates and the penalty's progress
measure, over the constraint blocks ``cons`` = (ne, ni, le, li) of :func:`.stages.evaluate`."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxgrasp.nlp.config import ACCEPT_DUAL_FACTOR, LAM_MAX, PBM_Z_RATIO, S_MAX, SolverConfig
from jaxgrasp.nlp.penalty import pen_d1
from jaxgrasp.nlp.stages import evaluate
from jaxgrasp.nlp.types import Multipliers


def _maxabs(a):
    return jnp.max(jnp.abs(a), initial=0.0)


def primal_residual(cons):
    """Primal infeasibility: max |eq| and max(ineq, 0)."""
    ne, ni, le, li = cons
    return jnp.max(jnp.stack([_maxabs(ne), _maxabs(le)] + [jnp.max(jnp.maximum(g, 0.0), initial=0.0)
                                                           for g in (ni, li)]))


def complementarity(cons, mult: Multipliers):
    """max |min(-g, z)| over the inequality rows."""
    _, ni, _, li = cons
    return jnp.max(jnp.stack([_maxabs(jnp.minimum(-ni, mult.node_in)), _maxabs(jnp.minimum(-li, mult.link_in))]))


def infeasibility(cons, mult: Multipliers, rho):
    """ALGENCAN's progress measure max(|c|, |max(g, -z/rho)|): violation and complementarity."""
    ne, ni, le, li = cons
    return jnp.max(jnp.stack([_maxabs(ne), _maxabs(le), _maxabs(jnp.maximum(ni, -mult.node_in / rho)),
                              _maxabs(jnp.maximum(li, -mult.link_in / rho))]))


_evaluate = jax.jit(evaluate, static_argnums=0)


def evaluate_vjp(nlp, w, p, data, params):
    """(cost, constraint blocks, pullback) at (w, p): one forward and one reverse pass serve the
    multiplier update (the constraints) and the stationarity residual (the updated multipliers)."""
    out, pull = jax.vjp(lambda w_, p_: _evaluate(nlp, w_, p_, data, params), w, p)
    return out[0], tuple(out[1:]), pull


def stationarity(pull, f, mult: Multipliers, free_w, free_p):
    """Max |grad of the Lagrangian| over the free variables, from :func:`evaluate_vjp`'s pullback."""
    gw, gp = pull((jnp.ones_like(f), mult.node_eq, mult.node_in, mult.link_eq, mult.link_in))
    return jnp.maximum(jnp.max(jnp.abs(gw * free_w)), jnp.max(jnp.abs(gp * free_p)))


def stationarity_pair(pull, f, mult_a: Multipliers, mult_b: Multipliers, free_w, free_p):
    """:func:`stationarity` for two multiplier sets at one point, in one batched reverse pass."""
    both = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), mult_a, mult_b)
    d = jax.vmap(lambda m: stationarity(pull, f, m, free_w, free_p))(both)
    return d[0], d[1]


def clean_multipliers(mult: Multipliers, cons) -> Multipliers:
    """The multipliers with those of inequality rows slacker than their multiplier (-g > z) set
    to zero: a candidate KKT pair with exact complementarity on those rows (the PBM
    multipliers of inactive rows only shrink by PBM_Z_RATIO per update)."""
    _, ni, _, li = cons
    return dataclasses.replace(mult, node_in=jnp.where(-ni > mult.node_in, 0.0, mult.node_in),
                               link_in=jnp.where(-li > mult.link_in, 0.0, mult.link_in))


def update_multipliers(mult: Multipliers, cons, rho, pbm) -> Multipliers:
    """First-order updates: y + rho c for the equalities, the penalty's slope pen'(g) for the
    inequalities (PHR: max(0, z + rho g); PBM: z phi'(rho g), kept above PBM_Z_RATIO z),
    safeguarded by LAM_MAX."""
    ne, ni, le, li = cons

    def ineq(g, z):
        new = pen_d1(pbm, g, z, rho)
        new = jnp.where(pbm, jnp.maximum(new, PBM_Z_RATIO * z), new)
        return jnp.clip(new, 0.0, LAM_MAX)

    return Multipliers(node_eq=jnp.clip(mult.node_eq + rho * ne, -LAM_MAX, LAM_MAX), node_in=ineq(ni, mult.node_in),
                       link_eq=jnp.clip(mult.link_eq + rho * le, -LAM_MAX, LAM_MAX), link_in=ineq(li, mult.link_in))


def kkt_ok(cfg: SolverConfig, mult: Multipliers, primal, dual, compl):
    """The convergence test, stationarity scaled as IPOPT's s_d (by the mean multiplier size
    once it exceeds S_MAX)."""
    leaves = jax.tree_util.tree_leaves(mult)
    m_mean = sum(jnp.sum(jnp.abs(x)) for x in leaves) / max(sum(x.size for x in leaves), 1)
    s_d = jnp.maximum(S_MAX, m_mean) / S_MAX
    return (primal <= cfg.tol_primal) & (dual <= cfg.tol_dual * s_d) & (compl <= cfg.tol_compl)


def kkt_acceptable(cfg: SolverConfig, mult: Multipliers, res) -> jax.Array:
    """The acceptable-point test: primal feasibility and complementarity to tolerance,
    stationarity within ACCEPT_DUAL_FACTOR of it (IPOPT's acceptable_tol / tol)."""
    loose = dataclasses.replace(cfg, tol_dual=cfg.tol_dual * ACCEPT_DUAL_FACTOR)
    return kkt_ok(loose, mult, res.primal, res.dual, res.compl)
