"""The reference's grasp model: pad wrenches (eq. 10), the no-slip rows (eqs. 12, 15), the
IK branch followed along the path, and the CasADi Functions of one scenario bundled.

Symbolic in the NLP parameters p (:class:`~jaxgrasp.reference.params.Params`), so one
build is re-solved for new masses, frictions, offsets and weights.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxgrasp.runtime.extras import require
from jaxgrasp.reference.kinematics import (base_np, contact_offsets_expr, fk_expr, flange_base_expr,
                                           ik_expr, jacobian_expr, twist_base_expr, wrap_to)
from jaxgrasp.reference.params import PARAM_NAMES, R_BL, Params, scenario_params
from jaxgrasp.reference.path import motion_function, path_function
from jaxgrasp.model.scenario import GRAVITY

ca = require("casadi", "reference", "jaxgrasp.reference (the IPOPT reference)")


@dataclasses.dataclass(frozen=True)
class Wrenches:
    """Pad wrenches of one state, N and N m (F_0 unless ``_local``: projected on F_l)."""

    f_b: object
    """(3,) net force on the box, m (r_ddot - g)."""
    t_b: object
    """(3,) net torque about its centre, Theta omega_dot + omega x Theta omega."""
    f_l: object
    """(3,) left pad force f_b/2 + f_p z_l."""
    f_r: object
    """(3,) right pad force f_b/2 - f_p z_l."""
    t_l: object
    """(3,) left pad torque t_b/2 - r_BEl x f_l."""
    t_r: object
    """(3,) right pad torque t_b/2 - r_BEr x f_r."""
    r_BEl: object
    """(3,) m, box centre to the left contact."""
    r_BEr: object
    """(3,) m, box centre to the right contact."""
    f_l_local: object
    """(3,) f_l on F_l (its z: the normal force)."""
    f_r_local: object
    """(3,) f_r on F_l."""
    t_l_local: object
    """(3,) t_l on F_l (its z: the torsion)."""
    t_r_local: object
    """(3,) t_r on F_l."""


def wrenches_expr(R, r_ddot, omega, omega_dot, f_p, prm: Params) -> Wrenches:
    """Pad wrenches in F_0 and projected on F_l (docs/model.md "Wrenches", eq. 10, t_p = 0).

    f_b = m (r_ddot - g), t_b = Theta omega_dot + omega x Theta omega, Theta = R Theta_b R',
    f_l = f_b/2 + f_p z_l, f_r = f_b/2 - f_p z_l, t_l = t_b/2 - r_BEl x f_l,
    t_r = t_b/2 - r_BEr x f_r.
    """
    m, a, b, c = prm.mass, prm.size_a, prm.size_b, prm.size_c
    theta_b = ca.diag(ca.vertcat(b**2 + c**2, a**2 + c**2, a**2 + b**2)) * (m / 12.0)
    Theta = ca.mtimes([R, theta_b, R.T])
    g = ca.DM([0.0, 0.0, -GRAVITY])
    f_b = m * (r_ddot - g)
    t_b = ca.mtimes(Theta, omega_dot) + ca.cross(omega, ca.mtimes(Theta, omega))
    R0l = ca.mtimes(R, ca.DM(R_BL))
    z_l = R0l[:, 2]
    rl_l, rr_l = contact_offsets_expr(prm)
    r_l, r_r = ca.mtimes(R0l, rl_l), ca.mtimes(R0l, rr_l)
    f_l = 0.5 * f_b + f_p * z_l
    f_r = 0.5 * f_b - f_p * z_l
    t_l = 0.5 * t_b - ca.cross(r_l, f_l)
    t_r = 0.5 * t_b - ca.cross(r_r, f_r)
    loc = lambda v: ca.mtimes(R0l.T, v)  # noqa: E731
    return Wrenches(f_b=f_b, t_b=t_b, f_l=f_l, f_r=f_r, t_l=t_l, t_r=t_r, r_BEl=r_l, r_BEr=r_r,
                    f_l_local=loc(f_l), f_r_local=loc(f_r), t_l_local=loc(t_l), t_r_local=loc(t_r))


def no_slip_expr(w: Wrenches, prm: Params, eps: float):
    """(8,) no-slip rows of :data:`~jaxgrasp.reference.layout.NO_SLIP_ROWS`, N, each <= 0
    when the grasp holds.

    mu* = safety mu, c = 2/3 mu* R, f_T = sqrt(f_Tx^2 + f_Ty^2 + eps^2).
    """
    mu_s = prm.safety * prm.mu
    cc = (2.0 / 3.0) * mu_s * prm.pad_radius
    fl, fr = w.f_l_local, w.f_r_local
    tlN, trN = w.t_l_local[2], w.t_r_local[2]
    flT = ca.sqrt(fl[0] ** 2 + fl[1] ** 2 + eps**2)
    frT = ca.sqrt(fr[0] ** 2 + fr[1] ** 2 + eps**2)
    return ca.vertcat(
        -fl[2], fr[2], flT / mu_s - fl[2], frT / mu_s + fr[2],
        tlN / cc - fl[2], -tlN / cc - fl[2], trN / cc + fr[2], -trN / cc + fr[2],
    )


WRENCH_OUTPUTS = ("f_l_local", "f_r_local", "t_l_local", "t_r_local", "f_l", "f_r", "t_l", "t_r")
"""Outputs of :attr:`Model.wrench`, in order."""


@dataclasses.dataclass(frozen=True)
class Model:
    """CasADi Functions of one scenario's frozen data, symbolic in the parameters p."""

    path: ca.Function
    """s -> r, r', r'', theta, theta', theta''."""
    motion: ca.Function
    """(s, s_dot, s_ddot) -> r, r_dot, r_ddot, R, omega, omega_dot."""
    fk: ca.Function
    """q (6) -> T (4x4) flange pose in the base frame."""
    jac: ca.Function
    """q (6) -> J (6x6) geometric Jacobian."""
    ik: ca.Function
    """T (4x4) -> (8, 6) closed-form IK, one row per branch."""
    flange_base: ca.Function
    """(s, p) -> T_l, T_r (4x4) flange targets in the base frames."""
    wrench: ca.Function
    """(s, s_dot, s_ddot, f_p, p) -> :data:`WRENCH_OUTPUTS`."""
    no_slip: ca.Function
    """(s, s_dot, s_ddot, f_p, p) -> (8,) no-slip rows."""
    qdot_jinv: ca.Function
    """(q_l, q_r, s, s_dot, p) -> (12,) joint speeds J(q)^-1 xi."""
    kin_res: ca.Function
    """(q_l, q_r, s, s_dot, v (12), p) -> (12,) kinematic residual J(q) v - xi."""
    qpath: ca.Function
    """(s, p) -> q (12), dq/ds (12) on the followed IK branch."""
    branch: tuple[int, int]
    """IK branch (of 8) followed by the left and the right arm."""
    centres: np.ndarray
    """(2, 6) rad, re-centring angle of each joint (the middle of its range over the path)."""
    eps: float
    """N, smoothing of the friction-cone norm."""


def build_model(scn, eps: float) -> Model:
    """The CasADi model of ``scn`` (path, kinematics, wrenches, rows, IK branch)."""
    position = np.asarray(scn.position, dtype=float)
    euler = np.asarray(scn.euler_xyz, dtype=float)
    path = path_function(position, euler, int(scn.degree))
    motion = motion_function(path)
    q = ca.SX.sym("q", 6)
    T = ca.SX.sym("T", 4, 4)
    fk = ca.Function("fk", [q], [fk_expr(q)], ["q"], ["T"])
    jac = ca.Function("jacobian", [q], [jacobian_expr(q)], ["q"], ["J"])
    ik = ca.Function("ik", [T], [ca.horzcat(*[ik_expr(T, b) for b in range(8)]).T], ["T"], ["Q"])

    p = ca.SX.sym("p", len(PARAM_NAMES))
    prm = Params.of(p)
    s, sd, sdd, fp = (ca.SX.sym(n) for n in ("s", "s_dot", "s_ddot", "f_p"))
    r, r_dot, r_ddot, R, omega, omega_dot = motion(s, sd, sdd)
    bases = [base_np(scn, j) for j in (0, 1)]
    Tb = [flange_base_expr(R, r, j, prm, *bases[j]) for j in (0, 1)]
    flange_base = ca.Function("flange_base", [s, p], Tb, ["s", "p"], ["T_l", "T_r"])
    w = wrenches_expr(R, r_ddot, omega, omega_dot, fp, prm)
    wrench = ca.Function("wrench", [s, sd, sdd, fp, p], [getattr(w, k) for k in WRENCH_OUTPUTS],
                         ["s", "s_dot", "s_ddot", "f_p", "p"], list(WRENCH_OUTPUTS))
    no_slip = ca.Function("no_slip", [s, sd, sdd, fp, p], [no_slip_expr(w, prm, eps)],
                          ["s", "s_dot", "s_ddot", "f_p", "p"], ["g"])
    ql, qr = ca.SX.sym("q_l", 6), ca.SX.sym("q_r", 6)
    v = ca.SX.sym("v", 12)
    qd, res = [], []
    for j, qj in ((0, ql), (1, qr)):
        xi = twist_base_expr(R, r, r_dot, omega, j, prm, bases[j][0])
        Jq = jacobian_expr(qj)
        qd.append(ca.solve(Jq, xi))
        res.append(ca.mtimes(Jq, v[6 * j:6 * j + 6]) - xi)
    qdot_jinv = ca.Function("qdot_jinv", [ql, qr, s, sd, p], [ca.vertcat(*qd)],
                            ["q_l", "q_r", "s", "s_dot", "p"], ["q_dot"])
    kin_res = ca.Function("kin_res", [ql, qr, s, sd, v, p], [ca.vertcat(*res)],
                          ["q_l", "q_r", "s", "s_dot", "v", "p"], ["res"])

    branch, centres = choose_branches(scn, ik, flange_base, jac)
    qs = []
    for j in (0, 1):
        raw = ik_expr(Tb[j], branch[j])
        qs.append(ca.vertcat(*[wrap_to(raw[i], float(centres[j, i])) for i in range(6)]))
    qv = ca.vertcat(*qs)
    qpath = ca.Function("qpath", [s, p], [qv, ca.jacobian(qv, s)], ["s", "p"], ["q", "dq_ds"])
    return Model(path=path, motion=motion, fk=fk, jac=jac, ik=ik, flange_base=flange_base,
                 wrench=wrench, no_slip=no_slip, qdot_jinv=qdot_jinv, kin_res=kin_res, qpath=qpath,
                 branch=branch, centres=centres, eps=eps)


def choose_branches(scn, ik: ca.Function, flange_base: ca.Function, jac: ca.Function,
                     n_samples: int = 1001) -> tuple[tuple[int, int], np.ndarray]:
    """IK branch per arm and the re-centring angles (2, 6) (see the package docstring)."""
    p = scenario_params(scn)
    ss = np.linspace(0.0, 1.0, n_samples)
    fb = flange_base.map(n_samples)
    Tl, Tr = fb(ss[None, :], p)
    Tl, Tr = np.asarray(Tl).reshape(4, n_samples, 4), np.asarray(Tr).reshape(4, n_samples, 4)
    seeds = [np.asarray(scn.q0_left, dtype=float), np.asarray(scn.q0_right, dtype=float)]
    has_seeds = bool(getattr(scn, "has_seeds", False))
    branches, centres = [], np.zeros((2, 6))
    for j, Tj in enumerate((Tl, Tr)):
        Q = np.stack([np.asarray(ik(Tj[:, k, :])) for k in range(n_samples)])  # (n, 8, 6)
        good = [b for b in range(8) if np.all(np.isfinite(Q[:, b, :]))]
        if not good:
            raise ValueError(f"{scn.source}: arm {'lr'[j]}: no IK branch reaches the whole path")
        if has_seeds:
            def dist(b):
                d = seeds[j] - Q[0, b]
                return np.linalg.norm(d - 2 * np.pi * np.round(d / (2 * np.pi)))
            cand = [b for b in range(8) if np.all(np.isfinite(Q[0, b]))]
            b = min(cand, key=dist)
            if b not in good:
                raise ValueError(f"{scn.source}: arm {'lr'[j]}: the seeded IK branch {b} "
                                 "does not reach the whole path")
        else:
            def smin(b):
                return min(np.linalg.svd(np.asarray(jac(Q[k, b])), compute_uv=False)[-1]
                           for k in range(0, n_samples, 10))
            b = max(good, key=smin)
        traj = np.unwrap(Q[:, b, :], axis=0)
        if has_seeds:
            d = seeds[j] - traj[0]
            traj = traj + 2 * np.pi * np.round(d / (2 * np.pi))
        lo, hi = traj.min(0), traj.max(0)
        if np.any(hi - lo > 2 * np.pi - 0.2):
            raise ValueError(f"{scn.source}: arm {'lr'[j]}: a joint turns by almost 2 pi")
        branches.append(b)
        centres[j] = 0.5 * (lo + hi)
    return (branches[0], branches[1]), centres


def casadi_model_functions(scn, eps: float = 1e-3) -> dict[str, ca.Function]:
    """CasADi Functions of the model with the scenario's numbers baked in.

    - ``path``: s -> r, r', r'', theta, theta', theta'' (3 each)
    - ``motion``: (s, s_dot, s_ddot) -> r, r_dot, r_ddot, R (3x3), omega, omega_dot
    - ``contact_forces``: (s, s_dot, s_ddot, f_p) -> f_l_local, f_r_local, t_l_local,
      t_r_local (3 each, on F_l), then f_l, f_r, t_l, t_r (F_0)
    - ``no_slip``: (s, s_dot, s_ddot, f_p) -> (8,) rows of :data:`~jaxgrasp.reference.layout.NO_SLIP_ROWS`
    - ``joint_velocities``: (q_l, q_r, s, s_dot) -> (12,) J^-1 xi
    - ``joint_velocities_ik``: (s, s_dot) -> (12,) (dq/ds) s_dot along the followed branch
    - ``q_path``: s -> q (12,) on the followed IK branch, dq/ds (12,)
    - ``flange_base``: s -> T_l, T_r (4x4 flange poses in the base frames)
    - ``fk``: q -> T (4x4, base frame); ``jacobian``: q -> J (6x6); ``ik``: T -> (8, 6)
    """
    mdl = build_model(scn, eps)
    return numeric_functions(mdl, scenario_params(scn))


def numeric_functions(mdl: Model, pnum: np.ndarray) -> dict[str, ca.Function]:
    """The Functions of :func:`casadi_model_functions` for the parameter values ``pnum``."""
    P = ca.DM(pnum)
    s, sd, sdd, fp = (ca.SX.sym(n) for n in ("s", "s_dot", "s_ddot", "f_p"))
    ql, qr = ca.SX.sym("q_l", 6), ca.SX.sym("q_r", 6)
    out = dict(path=mdl.path, motion=mdl.motion, fk=mdl.fk, jacobian=mdl.jac, ik=mdl.ik)
    out["contact_forces"] = ca.Function(
        "contact_forces", [s, sd, sdd, fp], mdl.wrench(s, sd, sdd, fp, P),
        ["s", "s_dot", "s_ddot", "f_p"], mdl.wrench.name_out())
    out["no_slip"] = ca.Function("no_slip", [s, sd, sdd, fp], [mdl.no_slip(s, sd, sdd, fp, P)],
                                 ["s", "s_dot", "s_ddot", "f_p"], ["g"])
    out["joint_velocities"] = ca.Function(
        "joint_velocities", [ql, qr, s, sd], [mdl.qdot_jinv(ql, qr, s, sd, P)],
        ["q_l", "q_r", "s", "s_dot"], ["q_dot"])
    q, dq = mdl.qpath(s, P)
    out["joint_velocities_ik"] = ca.Function("joint_velocities_ik", [s, sd], [dq * sd],
                                             ["s", "s_dot"], ["q_dot"])
    out["q_path"] = ca.Function("q_path", [s], [q, dq], ["s"], ["q", "dq_ds"])
    out["flange_base"] = ca.Function("flange_base", [s], mdl.flange_base(s, P), ["s"],
                                     ["T_l", "T_r"])
    return out
