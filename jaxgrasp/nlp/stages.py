"""Stage functions, their values over all stages, and the per-stage Newton-model derivatives.

Node terms (the expensive path constraints) are differentiated over v = [w_k, p] only; link
terms (the dynamics) over v = [w_k, w_{k+1}, p]. Each stage's derivatives come from one
forward-mode pass, whose primal outputs give the stage's values too: L_A at a point comes
with its derivatives.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxgrasp.nlp.penalty import pen_d1
from jaxgrasp.nlp.types import Multipliers, StagewiseNLP


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class StageDerivatives:
    """Newton-model pieces of one kind of stage (nodes or links), stacked over the K stages."""

    grad: Float[Array, "*K nv"]
    """Gradient over v of the stage's cost and equality-penalty terms."""
    hess: Float[Array, "*K nv nv"]
    """Their Hessian: the cost's (and, with second order, every row's curvature weighted by
    its multiplier estimate) plus rho Je'Je of the equality rows."""
    jac_in: Float[Array, "*K m nv"]
    """Jacobian of the stage's inequality rows (their penalty is added by the piecewise model)."""
    ineq: Float[Array, "*K m"]
    """Values of the inequality rows."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ModelDerivatives:
    """The per-stage derivatives of L_A at one point: nodes over [w_k, p], links over [w_k, w_k+1, p]."""

    node: StageDerivatives
    """K = N+1, nv = n + n_p."""
    link: StageDerivatives
    """K = N, nv = 2n + n_p."""


def tail(data):
    """Per-node data without its last node (the data of the links)."""
    return jax.tree_util.tree_map(lambda a: a[:-1], data)


def features(nlp: StagewiseNLP, x, d, params):
    """point_feature at each point's first coordinate, (n_points, k); (n_points, 0) without one."""
    if nlp.point_feature is None:
        return jnp.zeros((x.shape[0], 0), x.dtype)
    return jax.vmap(lambda s: nlp.point_feature(s, d, params))(x[:, 0])


def node_full(nlp: StagewiseNLP, w, p, d, params):
    """One node's (cost, eq, ineq) with the composite point rows first."""
    c, e, g = nlp.node_fn(w, p, d, params)
    if nlp.point_fn is None:
        return c, e, g
    x = nlp.point_map(w, p, d, params)
    phi = features(nlp, x, d, params)
    gp = jax.vmap(nlp.point_fn, in_axes=(0, 0, None, None))(x, phi, d, params)
    return c, e, jnp.concatenate([gp.reshape(-1), g])


def evaluate(nlp: StagewiseNLP, w, p, data, params):
    """Total cost and every constraint block: (f, ne, ni, le, li)."""
    nc, ne, ni = jax.vmap(lambda w_, d_: node_full(nlp, w_, p, d_, params))(w, data)
    lc, le, li = jax.vmap(nlp.link_fn, in_axes=(0, 0, None, 0, None))(w[:-1], w[1:], p, tail(data), params)
    return jnp.sum(nc) + jnp.sum(lc), ne, ni, le, li


def _feature_taylor(nlp: StagewiseNLP, s0, d, params):
    """(phi, phi', phi'') of point_feature at the scalar s0, by nested forward mode."""
    def f(s):
        return nlp.point_feature(s, d, params)

    def f1(s):
        return jax.jvp(f, (s,), (jnp.ones_like(s),))

    (phi, dphi), (_, ddphi) = jax.jvp(f1, (s0,), (jnp.ones_like(s0),))
    return phi, dphi, ddphi


def stage_derivatives(fn, v, y, z, rho, pbm=False, second_order=True, cost_fn=None):
    """Newton-model pieces of one stage's L_A term at v, with its cost and equality values.

    With pen the penalty of each row, the exact Hessian is
    hess(cost) + sum pen'(c_i) hess(c_i) + J' diag(pen'') J; without ``second_order`` the
    middle (constraint-curvature) term is left out, and hess(cost) is ``cost_fn``'s (the
    stage's cost alone; default fn's first output). Returns
    (StageDerivatives of this one stage, cost, eq).
    """
    def parts(v_):
        out = fn(v_)
        return out, out

    (dc, Je, Ji), (c, e, g) = jax.jacfwd(parts, has_aux=True)(v)
    de = y + rho * e
    grad0 = dc + Je.T @ de
    if second_order:
        wde = jax.lax.stop_gradient(de)
        wdi = jax.lax.stop_gradient(pen_d1(pbm, g, z, rho))

        def second(v_):
            c_, e_, g_ = fn(v_)
            return c_ + jnp.sum(wde * e_) + jnp.sum(wdi * g_)

        H2 = jax.hessian(second)(v)
    else:
        H2 = jax.hessian(cost_fn if cost_fn is not None else (lambda v_: fn(v_)[0]))(v)
    H2 = 0.5 * (H2 + H2.T)
    return StageDerivatives(grad0, H2 + rho * Je.T @ Je, Ji, g), c, e


def _point_rows(nlp: StagewiseNLP, xj, d, params):
    """The rows of one point as a function of the point, the feature through its Taylor
    polynomial about xj[0] (same value, first and second derivatives as the feature at xj)."""
    if nlp.point_feature is None:
        return lambda x_: nlp.point_fn(x_, jnp.zeros((0,), x_.dtype), d, params)
    s0 = jax.lax.stop_gradient(xj[0])
    phi0, dphi, ddphi = jax.lax.stop_gradient(_feature_taylor(nlp, s0, d, params))

    def rows(x_):
        ds = x_[0] - s0
        return nlp.point_fn(x_, phi0 + ds * dphi + 0.5 * ds * ds * ddphi, d, params)

    return rows


def point_derivatives(nlp: StagewiseNLP, v, d, params, z_pts, rho, pbm=False, second_order=True):
    """Chain-rule derivatives of a node's composite point rows at v = [w_k, p].

    With x_j = X_j(v) and rows g_j = G(x_j): Jacobian dG/dx dX/dv, and the weighted
    curvature sum_i u_i hess_v g_ji = dX' (sum_i u_i hess_x G_i) dX + sum_a (u' dG/dx_a) hess_v X_a
    with u = pen'(g) (the weights of :func:`stage_derivatives`).
    Returns (Ji (n_points m_pt, nv), g (n_points m_pt,), H (nv, nv)).
    """
    n = nlp.n

    def xmap(v_):
        return nlp.point_map(v_[:n], v_[n:], d, params)

    x = xmap(v)                                               # (P, d)
    Jx = jax.jacfwd(xmap)(v)                                  # (P, d, nv)
    # forward over forward: xmap has few inputs and more outputs, and reverse mode over
    # its vmapped polynomial costs ~10x more here
    Hx = jax.jacfwd(jax.jacfwd(xmap))(v) if second_order else None  # (P, d, nv, nv)

    def one(xj, zj):
        rows = _point_rows(nlp, xj, d, params)

        def parts(x_):
            out = rows(x_)
            return out, out

        G, g = jax.jacfwd(parts, has_aux=True)(xj)            # (m_pt, d), (m_pt,)
        if not second_order:
            return G, g
        wdi = jax.lax.stop_gradient(pen_d1(pbm, g, zj, rho))
        Hxx = jax.hessian(lambda x_: jnp.sum(wdi * rows(x_)))(xj)
        return G, g, Hxx, wdi @ G

    G, g, *second = jax.vmap(one)(x, z_pts)
    Ji = jnp.einsum("pma,pav->pmv", G, Jx).reshape(-1, v.shape[0])
    if not second_order:
        return Ji, g.reshape(-1), jnp.zeros((v.shape[0], v.shape[0]), v.dtype)
    Hxx, wG = second
    H = jnp.einsum("pav,pab,pbw->vw", Jx, Hxx, Jx) + jnp.einsum("pa,pavw->vw", wG, Hx)
    return Ji, g.reshape(-1), 0.5 * (H + H.T)


def node_derivatives(nlp: StagewiseNLP, w, p, data, params, mult: Multipliers, rho, pbm=False, second_order=True):
    """(StageDerivatives, cost, eq) of the N+1 nodes over [w_k, p], composite point rows first."""
    n, n_p, N = nlp.n, nlp.n_p, nlp.N
    n_pt = nlp.n_points * nlp.m_pt if nlp.point_fn is not None else 0

    def node_d(v, d, y, z):
        sd, c, e = stage_derivatives(lambda v_: nlp.node_fn(v_[:n], v_[n:], d, params), v, y, z[n_pt:],
                                     rho, pbm, second_order)
        if nlp.point_fn is None:
            return sd, c, e
        Jp, gp, Hp = point_derivatives(nlp, v, d, params, z[:n_pt].reshape(nlp.n_points, nlp.m_pt),
                                       rho, pbm, second_order)
        return StageDerivatives(sd.grad, sd.hess + Hp, jnp.concatenate([Jp, sd.jac_in], 0),
                                jnp.concatenate([gp, sd.ineq])), c, e

    Vn = jnp.concatenate([w, jnp.broadcast_to(p, (N + 1, n_p))], -1)
    return jax.vmap(node_d)(Vn, data, mult.node_eq, mult.node_in)


def link_derivatives(nlp: StagewiseNLP, w, p, data, params, mult: Multipliers, rho, pbm=False, second_order=True):
    """(StageDerivatives, cost, eq) of the N links over [w_k, w_k+1, p]."""
    n, n_p, N = nlp.n, nlp.n_p, nlp.N

    def link_d(v, d, y, z):
        cost = None if nlp.link_cost is None else (
            lambda v_: nlp.link_cost(v_[:n], v_[n:2 * n], v_[2 * n:], d, params))
        return stage_derivatives(lambda v_: nlp.link_fn(v_[:n], v_[n:2 * n], v_[2 * n:], d, params),
                                 v, y, z, rho, pbm, second_order, cost)

    Vl = jnp.concatenate([w[:-1], w[1:], jnp.broadcast_to(p, (N, n_p))], -1)
    return jax.vmap(link_d)(Vl, tail(data), mult.link_eq, mult.link_in)


def derivatives(nlp: StagewiseNLP, w, p, data, params, mult: Multipliers, rho, pbm=False, second_order=True):
    """The Newton-model pieces of L_A at (w, p), and from the same forward pass the total
    cost and the constraint blocks (ne, ni, le, li) in the layout of :func:`evaluate`:
    returns (ModelDerivatives, f, cons)."""
    args = (nlp, w, p, data, params, mult, rho, pbm, second_order)
    node, node_c, node_e = node_derivatives(*args)
    link, link_c, link_e = link_derivatives(*args)
    f = jnp.sum(node_c) + jnp.sum(link_c)
    return ModelDerivatives(node, link), f, (node_e, node.ineq, link_e, link.ineq)
