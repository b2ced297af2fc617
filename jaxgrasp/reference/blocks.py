"""One block of the reference's NLP chain: its variables, RK4 steps, cost and rows, and the
exact first and second derivatives of its rows.

Reduced formulation: a block is an interval (M RK4 steps), z = [x_k, u_k, t_e (, f_p)].
Full formulation: a block is one RK4 sub-step, z = [x, u_k, K, t_e (, f_p)], with the sub-step
start state and the four RK4 slopes K_1..K_4 of q lifted, and the rows
J(q_stage) K_i - xi(stage) = 0 (K_i = J^-1 xi exactly as in explicit RK4, without a symbolic
6x6 inverse). The expensive rows (no-slip, joint speeds, kinematic residuals) see z only
through 4 or 26 point variables y: their derivatives are formed in y and chained through
y(z) by hand, which is what keeps the build to seconds.
"""

from __future__ import annotations

import dataclasses

from jaxgrasp.runtime.extras import require
from jaxgrasp.reference.layout import N_JOINTS, Layout
from jaxgrasp.reference.model import Model
from jaxgrasp.reference.params import Params

ca = require("casadi", "reference", "jaxgrasp.reference (the IPOPT reference)")


@dataclasses.dataclass(frozen=True)
class PointRows:
    """Rows of one kind of point, as Functions of the point variables y and p."""

    value: ca.Function
    """(y, p) -> the rows."""
    jacobian: ca.Function
    """(y, p) -> d rows / d y (dense)."""
    hessian: ca.Function
    """(y, p, lam) -> d^2 (lam' rows) / d y^2 (dense)."""


@dataclasses.dataclass(frozen=True)
class PointKinds:
    """The three kinds of point rows of the NLP."""

    node: PointRows
    """y = [s, s_dot, s_ddot, f_p] at a node: no-slip (8) (+ joint speeds (12), reduced)."""
    interior: PointRows
    """the same at an interior RK4 point, + the f_p bound (vary: f_p is no variable there)."""
    kinematic: PointRows
    """y = [q_l, q_r, s, s_dot, v] -> J(q) v - xi (12), full only."""


@dataclasses.dataclass(frozen=True)
class BlockRows:
    """The rows of one block: cheap rows (differentiated directly) and point rows (chain rule)."""

    z: object
    """SX of the block's variables."""
    cheap: tuple
    """SX rows differentiated in z directly (the RK4 end state of the defect rows)."""
    points: tuple[tuple[PointRows, object], ...]
    """(kind, y(z)) of each point, in row order."""


def point_of_state(layout: Layout, x, fp):
    """(s, s_dot, s_ddot, f_p) of an internal state ``x`` (``fp``: the constant f_p, const)."""
    if layout.const:
        return x[0], x[1], x[2], fp
    return x[0], x[2], x[4], x[1]


def rhs_s(layout: Layout, x, u):
    """Time derivative of the (s, f_p) triple integrator under the jerks ``u``."""
    if layout.const:
        return ca.vertcat(x[1], x[2], u[0])
    return ca.vertcat(x[2], x[3], x[4], x[5], u[0], u[1])


def _point_function(mdl: Model, layout: Layout, p, with_fp: bool) -> ca.Function:
    """y = [s, s_dot, s_ddot, f_p] -> no-slip (8) [, joint speeds (12), reduced] [, f_p]."""
    y = ca.SX.sym("y", 4)
    rows = [mdl.no_slip(y[0], y[1], y[2], y[3], p)]
    if not layout.full:
        rows.append(mdl.qpath(y[0], p)[1] * y[1])
    if with_fp:
        rows.append(y[3])
    return ca.Function("pt", [y, p], [ca.vertcat(*rows)])


def _kin_function(mdl: Model, p) -> ca.Function:
    """y = [q_l, q_r, s, s_dot, v] -> J(q) v - xi (12)."""
    y = ca.SX.sym("y", 26)
    return ca.Function("kin", [y, p], [mdl.kin_res(y[:6], y[6:12], y[12], y[13], y[14:], p)])


def _point_rows(name: str, Fp: ca.Function, p) -> PointRows:
    """``Fp`` with its y-Jacobian and the y-Hessian of lam' rows."""
    y = ca.SX.sym("y", Fp.size1_in(0))
    out = Fp(y, p)
    lam_y = ca.SX.sym("lam", out.size1())
    return PointRows(
        value=Fp,
        jacobian=ca.Function(name + "_jac", [y, p], [ca.densify(ca.jacobian(out, y))]),
        hessian=ca.Function(name + "_hess", [y, p, lam_y],
                            [ca.densify(ca.hessian(ca.dot(lam_y, out), y)[0])]),
    )


def point_kinds(mdl: Model, layout: Layout, p) -> PointKinds:
    """The point rows of the NLP with their derivatives in y."""
    return PointKinds(node=_point_rows("node", _point_function(mdl, layout, p, False), p),
                      interior=_point_rows("int", _point_function(mdl, layout, p, not layout.const), p),
                      kinematic=_point_rows("kin", _kin_function(mdl, p), p))


def block_rows_expr(blk: BlockRows, p):
    """The block's rows (cheap rows first, then the points') as one SX column."""
    out = list(blk.cheap)
    out += [kind.value(yv, p) for kind, yv in blk.points]
    return ca.vertcat(*out) if out else ca.SX.zeros(0, 1)


def block_derivatives(blk: BlockRows, p, cost_expr, lam_f, lam):
    """(Jacobian of the rows, triu Hessian of lam_f cost + lam' rows) in z.

    The point rows' derivatives come from their y-derivatives: J = J_y Dy, and the Hessian
    Dy' H_y Dy plus the curvature of y(z) weighted by J_y' lam.
    """
    zz = blk.z
    ncheap = sum(c.size1() for c in blk.cheap)
    cheap = ca.vertcat(*blk.cheap) if blk.cheap else ca.SX.zeros(0, 1)
    J_rows = [ca.jacobian(cheap, zz)] if ncheap else []
    L = ca.SX(0)
    if cost_expr is not None:
        L = L + lam_f * cost_expr
    if ncheap:
        L = L + ca.dot(lam[:ncheap], cheap)
    H = ca.hessian(L, zz)[0]
    o = ncheap
    for kind, yv in blk.points:
        nr = kind.value.size1_out(0)
        lj = lam[o:o + nr]
        o += nr
        Dy = ca.jacobian(yv, zz)
        Jp = kind.jacobian(yv, p)
        J_rows.append(ca.mtimes(Jp, Dy))
        H = H + ca.mtimes([Dy.T, kind.hessian(yv, p, lj), Dy])
        weight = ca.SX.sym("w_y", yv.size1())
        Hy = ca.hessian(ca.dot(weight, yv), zz)[0]
        if Hy.nnz():
            H = H + ca.substitute(Hy, weight, ca.mtimes(Jp.T, lj))
    return ca.vertcat(*J_rows), ca.triu(H)


def make_block(layout: Layout, kinds: PointKinds, prm: Params, node: bool):
    """(z, cost, rows) of a block; ``node``: it starts at a node (its point is a node point).

    Reduced: a whole interval (M RK4 steps); full: one RK4 step, slopes lifted.
    """
    nx, nu, nKb, ns = layout.nx, layout.nu, layout.nKb, layout.ns
    full, const = layout.full, layout.const
    nz = layout.nz
    z = ca.SX.sym("z", nz)
    x, u = z[:nx], z[nx:nx + nu]
    K = z[nx + nu:nx + nu + nKb]
    te = z[nx + nu + nKb]
    fp = z[nz - 1] if const else None
    dt = te / (layout.N * layout.M)
    steps = 1 if full else layout.M
    xs, pts, kin_pts = x, [], []
    for j in range(steps):
        if full:
            Ki = [K[N_JOINTS * i:N_JOINTS * i + N_JOINTS] for i in range(4)]
            kk, xst = [], xs
            for i in range(4):
                if i > 0:
                    xst = xs + (0.5 if i < 3 else 1.0) * dt * ca.vertcat(kk[-1], Ki[i - 1])
                s_, sd_, _, _ = point_of_state(layout, xst, fp)
                kin_pts.append(ca.vertcat(xst[ns:ns + N_JOINTS], s_, sd_, Ki[i]))
                kk.append(rhs_s(layout, xst, u))
            ks = [ca.vertcat(kk[i], Ki[i]) for i in range(4)]
        else:
            k1 = rhs_s(layout, xs, u)
            k2 = rhs_s(layout, xs + 0.5 * dt * k1, u)
            k3 = rhs_s(layout, xs + 0.5 * dt * k2, u)
            k4 = rhs_s(layout, xs + dt * k3, u)
            ks = [k1, k2, k3, k4]
        xs = xs + dt / 6.0 * (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3])
        if j < steps - 1:
            pts.append(xs)
    tau = dt * steps                                     # time span of the block
    if const:
        cost = tau * (1.0 + prm.k1 * fp + prm.k2 * ca.sumsqr(u))
    else:   # exact: f_p is a cubic in t on the block
        int_fp = x[1] * tau + x[3] * tau**2 / 2 + x[5] * tau**3 / 6 + u[1] * tau**4 / 24
        cost = tau * (1.0 + prm.k2 * ca.sumsqr(u)) + prm.k1 * int_fp
    y_at = lambda xx: ca.vertcat(*point_of_state(layout, xx, fp))  # noqa: E731
    points = [(kinds.kinematic, yv) for yv in kin_pts]           # J K - xi at the RK4 stages
    points.append((kinds.node if node else kinds.interior, y_at(x)))
    points += [(kinds.interior, y_at(q_)) for q_ in pts]        # interior RK4 points
    return z, cost, BlockRows(z=z, cheap=(xs,), points=tuple(points))


def make_final_block(layout: Layout, kinds: PointKinds):
    """(z_N, rows) of the final node: [x_N (, V_N) (, f_p)] -> [kinematic residual (full);
    node rows]."""
    nx, ns = layout.nx, layout.ns
    nzN = layout.nz_final
    zN = ca.SX.sym("zN", nzN)
    xN = zN[:nx]
    fpN = zN[nzN - 1] if layout.const else None
    points = []
    if layout.full:
        s_, sd_, _, _ = point_of_state(layout, xN, fpN)
        points.append((kinds.kinematic, ca.vertcat(xN[ns:ns + N_JOINTS], s_, sd_, zN[nx:nx + N_JOINTS])))
    points.append((kinds.node, ca.vertcat(*point_of_state(layout, xN, fpN))))
    return zN, BlockRows(z=zN, cheap=(), points=tuple(points))
