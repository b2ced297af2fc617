"""The piecewise Newton model of L_A and its arrowhead Newton system.

The model of L_A around an iterate, as a function of the step d = (dw, dp), is the quadratic
of the cost and the equality penalties plus the inequality penalty (PHR or PBM) of the
*linearised* rows c + J d. For PHR it is piecewise quadratic: it knows the kinks that a step
switches on or off, where a plain quadratic model only knows the rows active now (and with
thousands of rows whose gradients reach ~100 it fails on short steps).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxgrasp.nlp.blocktri import bordered_solve
from jaxgrasp.nlp.penalty import pen, pen_d1, pen_d2
from jaxgrasp.nlp.stages import ModelDerivatives, StageDerivatives
from jaxgrasp.nlp.types import Multipliers


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NewtonSystem:
    """The arrowhead block-tridiagonal system H [dw; dp] = -[g_w; g_p] (see :mod:`.blocktri`)."""

    g_w: Float[Array, "K n"]
    """Gradient over the stage vectors."""
    g_p: Float[Array, "n_p"]
    """Gradient over the global variables."""
    D: Float[Array, "K n n"]
    """Diagonal blocks d2/dw_k2."""
    E: Float[Array, "K-1 n n"]
    """Off-diagonal blocks d2/dw_k dw_k+1."""
    B: Float[Array, "K n n_p"]
    """Border blocks d2/dw_k dp."""
    P: Float[Array, "n_p n_p"]
    """Corner block d2/dp2."""

    def masked(self, free_w, free_p, reg) -> "NewtonSystem":
        """The system over the free variables alone (fixed ones get a unit diagonal and a zero
        gradient), with the Levenberg shift ``reg`` on the free diagonal."""
        fw = free_w.astype(self.D.dtype)
        fp = free_p.astype(self.D.dtype)
        D = self.D * fw[:, :, None] * fw[:, None, :]
        P = self.P * fp[:, None] * fp[None, :]
        D = D + jnp.eye(D.shape[-1]) * (reg * fw[:, :, None] + (1.0 - fw[:, :, None]))
        P = P + jnp.eye(P.shape[0]) * (reg * fp[:, None] + (1.0 - fp[:, None]))
        return NewtonSystem(g_w=self.g_w * fw, g_p=self.g_p * fp, D=D,
                            E=self.E * fw[:-1, :, None] * fw[1:, None, :],
                            B=self.B * fw[:, :, None] * fp[None, None, :], P=P)

    def solve(self, method: str = "sequential"):
        """(dw, dp, ok): the Newton step; ``ok`` False when H is not numerically positive definite.
        ``method``: the block-tridiagonal solve (:func:`jaxgrasp.nlp.blocktri.bordered_solve`)."""
        return bordered_solve(self.D, self.E, self.B, self.P, self.g_w, self.g_p, method)


def stage_steps(dw, dp):
    """Stage-vector views of a step: node (N+1, n+n_p), link (N, 2n+n_p)."""
    K = dw.shape[0]
    vn = jnp.concatenate([dw, jnp.broadcast_to(dp, (K, dp.shape[0]))], -1)
    vl = jnp.concatenate([dw[:-1], dw[1:], jnp.broadcast_to(dp, (K - 1, dp.shape[0]))], -1)
    return vn, vl


def piecewise_model(derivs: ModelDerivatives, mult: Multipliers, rho, dw, dp, pbm=False):
    """Value of the Newton model at the step (dw, dp), relative to the step 0."""
    dn, dl = derivs.node, derivs.link
    vn, vl = stage_steps(dw, dp)
    quad = (jnp.sum(dn.grad * vn) + 0.5 * jnp.einsum("ki,kij,kj->", vn, dn.hess, vn)
            + jnp.sum(dl.grad * vl) + 0.5 * jnp.einsum("ki,kij,kj->", vl, dl.hess, vl))

    def pen_sum(c, z):
        return jnp.sum(pen(pbm, c, z, rho))

    lin_n = dn.ineq + jnp.einsum("kmi,ki->km", dn.jac_in, vn)
    lin_l = dl.ineq + jnp.einsum("kmi,ki->km", dl.jac_in, vl)
    return (quad + pen_sum(lin_n, mult.node_in) - pen_sum(dn.ineq, mult.node_in)
            + pen_sum(lin_l, mult.link_in) - pen_sum(dl.ineq, mult.link_in))


def _parabola(sd: StageDerivatives, a, b):
    """Coefficients (c0, c1, c2) of the quadratic part of one stage kind along a + t b."""
    Hb = jnp.einsum("kij,kj->ki", sd.hess, b)
    return (jnp.sum(sd.grad * a) + 0.5 * jnp.einsum("ki,kij,kj->", a, sd.hess, a),
            jnp.sum(sd.grad * b) + jnp.sum(a * Hb), 0.5 * jnp.sum(b * Hb))


def _penalty_line(sd: StageDerivatives, z, rho, a, b, pbm):
    """t -> penalty of the linearised rows at a + t b, relative to the step 0 (vectorised in t)."""
    la = sd.ineq + jnp.einsum("kmi,ki->km", sd.jac_in, a)
    lb = jnp.einsum("kmi,ki->km", sd.jac_in, b)
    base = jnp.sum(pen(pbm, sd.ineq, z, rho))
    return lambda alphas: jax.vmap(lambda t: jnp.sum(pen(pbm, la + t * lb, z, rho)) - base)(alphas)


def model_line(derivs: ModelDerivatives, mult: Multipliers, rho, dw0, dp0, dw1, dp1, pbm=False):
    """The function a -> :func:`piecewise_model` at d0 + a (d1 - d0), over a vector of a.

    The quadratic is a parabola in a and the linearised rows are affine in a, so the stage
    products (H v, J v) are formed once for d0 and once for the direction, here, and each
    call only evaluates the penalty of the rows at its steps."""
    an, al = stage_steps(dw0, dp0)
    bn, bl = stage_steps(dw1 - dw0, dp1 - dp0)
    q = [x + y for x, y in zip(_parabola(derivs.node, an, bn), _parabola(derivs.link, al, bl))]
    pen_n = _penalty_line(derivs.node, mult.node_in, rho, an, bn, pbm)
    pen_l = _penalty_line(derivs.link, mult.link_in, rho, al, bl, pbm)

    def at(alphas):
        return q[0] + alphas * q[1] + alphas * alphas * q[2] + pen_n(alphas) + pen_l(alphas)

    return at


def _with_penalty(sd: StageDerivatives, z, rho, v, pbm):
    """Stage gradient and Hessian plus the penalty's slope and curvature at the rows
    linearised at the step v (for PHR: the active set at v)."""
    Jd = jnp.einsum("kmi,ki->km", sd.jac_in, v)
    lin = sd.ineq + Jd
    w2 = pen_d2(pbm, lin, z, rho)
    # slope at l minus curvature times J d: the constant term of the linearisation of
    # pen'(c + J x) at x = d (for PHR on the active set, z + rho c)
    w1 = pen_d1(pbm, lin, z, rho) - w2 * Jd
    g = sd.grad + jnp.einsum("kmi,km->ki", sd.jac_in, w1)
    H = sd.hess + jnp.einsum("kmi,km,kmj->kij", sd.jac_in, w2, sd.jac_in)
    return g, H


def arrowhead(n, gn, Hn, gl, Hl) -> NewtonSystem:
    """Sum per-stage gradients/Hessians (node stages over (w_k, p), link stages over
    (w_k, w_k+1, p)) into the arrowhead block-tridiagonal form."""
    n_p = gn.shape[-1] - n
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
    return NewtonSystem(g_w, g_p, D, E, B, P)


def active_system(derivs: ModelDerivatives, mult: Multipliers, rho, dw, dp, pbm=False) -> NewtonSystem:
    """Newton system, for the total step from 0, of the model linearised at (dw, dp)."""
    vn, vl = stage_steps(dw, dp)
    g_n, H_n = _with_penalty(derivs.node, mult.node_in, rho, vn, pbm)
    g_l, H_l = _with_penalty(derivs.link, mult.link_in, rho, vl, pbm)
    return arrowhead(dw.shape[-1], g_n, H_n, g_l, H_l)
