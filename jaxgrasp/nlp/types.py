"""The problem a solver is given and what it returns: shapes, multipliers, residuals, result."""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

StageFn = Callable[..., tuple[jax.Array, jax.Array, jax.Array]]


@dataclasses.dataclass(frozen=True)
class StagewiseNLP:
    """Shapes and stage functions of a stage-structured NLP (static, hashable by identity).

    ``node_fn(w_k, p, data_k, params) -> (cost, eq (m_eq,), ineq)`` for k = 0..N
    (``data`` is a pytree of per-node arrays with leading axis N+1);
    ``link_fn(w_k, w_k1, p, data_k, params) -> (cost, eq (l_eq,), ineq (l_in,))`` for
    k = 0..N-1 (``data_k`` is the node data of k).

    Composite point constraints (optional, the expensive path constraints): with
    ``point_map(w_k, p, data_k, params) -> x (n_points, d)`` (cheap, e.g. the motion state
    at a few instants of the interval), an optional ``point_feature(x_0, data_k, params)
    -> phi (k,)`` of the point's first coordinate alone, and ``point_fn(x_j, phi_j,
    data_k, params) -> (m_pt,)``, the node's inequality vector is ``[point_fn(x_0, phi_0),
    ..., point_fn(x_{P-1}, phi_{P-1}), node_fn's ineq]`` (so ``m_in = n_points m_pt +
    len(node_fn's ineq)``; phi is an empty vector without a feature). Their derivatives
    are taken by the chain rule: point_fn is differentiated over its d inputs only (d is
    smaller than the stage width), point_map over the stage. The feature (in the OCP, the
    IK path derivative q'(s), which costs more than everything else) enters the
    derivatives through its second-order Taylor polynomial in x_0, whose coefficients
    come from one nested forward-mode pass: exact first and second derivatives for the
    price of one scalar jet instead of a Hessian over d directions.
    """

    N: int
    """Number of links (intervals); there are N+1 nodes."""
    n: int
    """Width of a stage vector w_k."""
    n_p: int
    """Number of global variables p."""
    m_eq: int
    """Equality rows per node."""
    m_in: int
    """Inequality rows per node (point rows included)."""
    l_eq: int
    """Equality rows per link."""
    l_in: int
    """Inequality rows per link."""
    node_fn: StageFn
    """(w_k, p, data_k, params) -> (cost, eq, ineq) of node k."""
    link_fn: StageFn
    """(w_k, w_k1, p, data_k, params) -> (cost, eq, ineq) of link k."""
    point_map: Callable[..., jax.Array] | None = None
    """(w_k, p, data_k, params) -> the n_points points (n_points, d) of node k, or None."""
    point_fn: Callable[..., jax.Array] | None = None
    """(x_j, phi_j, data_k, params) -> the m_pt inequality rows of one point, or None."""
    n_points: int = 0
    """Points per node."""
    m_pt: int = 0
    """Inequality rows per point."""
    point_feature: Callable[..., jax.Array] | None = None
    """(x_j[0], data_k, params) -> phi_j, a feature of a point's first coordinate, or None."""
    link_cost: StageFn | None = None
    """(w_k, w_k1, p, data_k, params) -> link k's cost alone (link_fn's first output), or None.
    The Gauss-Newton curvature (``second_order`` False) is this one's Hessian: differentiating
    link_fn's cost instead traces its constraints twice over (the full form's RK4:
    ``benchmarks/results/solver_vs_casadi_full.md``)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Multipliers:
    """Lagrange multipliers (scaled problem): equality ones y free in sign, inequality ones z >= 0."""

    node_eq: Float[Array, "*b nodes m_eq"]
    """y of the node equalities."""
    node_in: Float[Array, "*b nodes m_in"]
    """z of the node inequalities (point rows first)."""
    link_eq: Float[Array, "*b nodes-1 l_eq"]
    """y of the link equalities."""
    link_in: Float[Array, "*b nodes-1 l_in"]
    """z of the link inequalities."""

    @staticmethod
    def zeros(nlp: StagewiseNLP, dtype=jnp.float64) -> "Multipliers":
        N = nlp.N
        return Multipliers(jnp.zeros((N + 1, nlp.m_eq), dtype), jnp.zeros((N + 1, nlp.m_in), dtype),
                           jnp.zeros((N, nlp.l_eq), dtype), jnp.zeros((N, nlp.l_in), dtype))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Residuals:
    """KKT residuals of the original (scaled) problem."""

    primal: jax.Array
    """max |eq| and max(ineq, 0)."""
    dual: jax.Array
    """max |grad of the Lagrangian| over the free variables."""
    compl: jax.Array
    """max |min(-ineq, z)|."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NLPResult:
    """Result of :func:`jaxgrasp.nlp.solve_nlp` (the last iterate when not converged)."""

    w: Float[Array, "*b nodes n"]
    """Stage vectors."""
    p: Float[Array, "*b n_p"]
    """Global variables."""
    mult: Multipliers
    """Multipliers (the cleaned copy when that is the one that passed the KKT test)."""
    residuals: Residuals
    """KKT residuals at (w, p, mult)."""
    objective: jax.Array
    """Cost at (w, p)."""
    status: jax.Array
    """int code of :class:`jaxgrasp.nlp.Status`."""
    outer_iterations: jax.Array
    """Outer iterations of all phases."""
    inner_iterations: jax.Array
    """Newton steps of all phases."""
    rho: jax.Array
    """Final penalty."""
    pbm: jax.Array
    """True when the result is the PBM phase's, False when PHR's."""
