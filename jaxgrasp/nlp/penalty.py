"""The augmented Lagrangian's penalty terms, elementwise.

Equalities c = 0 always carry the quadratic (PHR) term y c + rho/2 c^2. Inequalities
g <= 0 with multipliers z >= 0 carry one of two terms:

* PBM (Ben-Tal and Zibulevsky's penalty/barrier multiplier method, as in PENNON):
  (z/rho) phi(rho g) with phi(t) = -log(1 - t) up to t = 1/2 and its quadratic extension
  beyond. It is C2, so the inner problems have no kinks and Newton converges in a few steps.
* PHR (Powell-Hestenes-Rockafellar): rho/2 max(0, g + z/rho)^2 - z^2 / (2 rho).

``pbm`` selects between them: a Python bool picks one at trace time; a traced one
computes both (elementwise and cheap) and selects.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxgrasp.nlp.types import Multipliers

PBM_T = 0.5
"""Where phi's logarithm hands over to its quadratic extension (phi stays finite everywhere)."""


def phr_eq(c, y, rho):
    """Equality term sum(y c + rho/2 c^2)."""
    return jnp.sum(y * c + 0.5 * rho * c * c)


def pbm_phi(t):
    """phi(t) = -log(1 - t) for t <= 1/2, then the quadratic with the same value, slope and
    curvature at 1/2 (phi(0) = 0, phi'(0) = 1, convex, defined everywhere)."""
    tl = jnp.minimum(t, PBM_T)
    u = t - PBM_T
    return jnp.where(t <= PBM_T, -jnp.log1p(-tl), 2.0 * u * u + 2.0 * u + jnp.log(2.0))


def pbm_d1(t):
    """phi'(t)."""
    tl = jnp.minimum(t, PBM_T)
    return jnp.where(t <= PBM_T, 1.0 / (1.0 - tl), 4.0 * (t - PBM_T) + 2.0)


def pbm_d2(t):
    """phi''(t)."""
    tl = jnp.minimum(t, PBM_T)
    return jnp.where(t <= PBM_T, 1.0 / (1.0 - tl) ** 2, 4.0)


def pick(pbm, f_pbm, f_phr):
    """PBM or PHR by the flag ``pbm`` (a Python bool, or a traced one: both are computed and
    selected)."""
    if pbm is False:
        return f_phr()
    if pbm is True:
        return f_pbm()
    return jnp.where(pbm, f_pbm(), f_phr())


def pen(pbm, g, z, rho):
    """Penalty of the rows g <= 0 with multipliers z."""
    def phr():
        t = jnp.maximum(0.0, g + z / rho)
        return 0.5 * rho * t * t - 0.5 * z * z / rho

    return pick(pbm, lambda: z / rho * pbm_phi(rho * g), phr)


def pen_d1(pbm, g, z, rho):
    """d pen / d g: the rows' multiplier estimate (the first-order update of both kinds)."""
    return pick(pbm, lambda: z * pbm_d1(rho * g), lambda: jnp.maximum(0.0, z + rho * g))


def pen_d2(pbm, g, z, rho):
    """d2 pen / d g2."""
    return pick(pbm, lambda: z * rho * pbm_d2(rho * g),
                lambda: rho * (z + rho * g > 0.0).astype(g.dtype))


def al_value(f, cons, mult: Multipliers, rho, pbm=False):
    """L_A from the cost ``f`` and the constraint blocks ``cons`` = (ne, ni, le, li)."""
    ne, ni, le, li = cons
    return (f + phr_eq(ne, mult.node_eq, rho) + jnp.sum(pen(pbm, ni, mult.node_in, rho))
            + phr_eq(le, mult.link_eq, rho) + jnp.sum(pen(pbm, li, mult.link_in, rho)))
