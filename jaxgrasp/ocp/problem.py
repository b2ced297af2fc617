"""The time-optimal control problem of the paper (eqs. 27-30) as a stage-structured NLP.

Transcription
-------------
* Normalised time tau = t / t_e in [0, 1], N intervals of length 1/N (h = t_e / N in real
  time). Derivatives in tau are primes: s' = t_e s_dot, s'' = t_e^2 s_ddot, and the control
  v = t_e^3 u is the tau-jerk, constant on each interval. Stage vector w_k = [x_k, v_k] with
  the paper's state order x = [s, f_p, s', f_p', s'', f_p'' (, q_l (6), q_r (6))]; the last
  stage carries a dummy control fixed at zero. The global variable is log(t_e / T0), so
  t_e > 0 by construction. In tau the
  dynamics do not involve t_e at all: the defects of the (s, f_p) chain are linear with
  constant coefficients, and t_e enters only the cost and the path constraints.
* The (s, f_p) triple integrator is discretised **exactly**: with constant jerk on an
  interval the motion is a cubic, x(tau_k + d) = Phi(d) x_k + Gamma(d) v_k. The running
  cost is integrated exactly on that cubic as well.
* **reduced** formulation: the joints follow the path through the IK, q_j = q_j(s), so
  q_dot = q_j'(s) s_dot with q_j' the exact derivative of the closed-form IK. Its point
  rows depend on s only through :func:`point_features` (q'(s) and the pad wrench
  coefficients); inside the solver these come from a quintic Hermite table
  (``OCPOptions.feature_pieces``, :mod:`jaxgrasp.model.hermite`) built once per solve by the
  set-up program, so the solver program never evaluates the path (:func:`solver_params`).
* **full** formulation (the paper's): q_l, q_r are states obeying q_dot = J(q)^-1 xi(s, s_dot),
  integrated by M classical RK4 steps per interval along the exact cubic s(t) (multiple
  shooting); the defect q_{k+1} - RK4(q_k) = 0 is an equality constraint. Only these
  q-dynamics carry discretisation error (in tau, dq/dtau = J^-1 xi(s, s'), free of t_e).
  Its s-only features (:func:`full_point_features`: the flange twists per unit s', xi being
  linear in s', and the pad wrench coefficients) come from the same kind of Hermite table,
  so its solver program does not evaluate the path either; the RK4's derivative pushes the
  16 stage variables it reads through it once (a custom JVP), whatever the tangent count.
* Path constraints (no-slip set of :mod:`jaxgrasp.model.friction`, f_p bounds, joint speeds) are
  imposed at M points per interval, tau = j h / M (j = 0..M-1), and at the last node.
  ``constraint_points = 1`` (``--node-only``) constrains the nodes alone, as the paper
  does; the default M = 4 keeps the continuous trajectory within the joint-speed and
  friction tolerances between the nodes (checked by :mod:`jaxgrasp.ocp.verify`).
* Boundary conditions are fixed variables: s, s_dot, s_ddot (and fp_dot, fp_ddot for
  **vary**) at both ends, q(0) from the IK; f_p(0), f_p(t_e), q(t_e) are free. In the
  **const** variant fp_dot, fp_ddot and the f_p jerk are fixed at zero at every stage, so
  f_p is a single value (its redundant end conditions are left out: docs/model.md, section 6).

Scaling: variables are divided by reference values (t_e by an initial estimate T0, forces
by the static requirement F = m g / (2 mu*) floored at fp_min..fp_max scale), constraints
are in units of F (no-slip), of qdot_max (joint speeds) and of jerk_max; the objective is
divided by J0 = T0 (1 + k1 F). Multipliers in :class:`jaxgrasp.nlp.Multipliers` refer
to that scaled problem; :func:`unscale_multipliers` gives them in SI units.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero
from jaxtyping import Array, Float

from jaxgrasp.model import arms, frames, friction, hermite, kinematics, path
from jaxgrasp.model import uncertainty as rset
from jaxgrasp.model.scenario import GRAVITY, Scenario
from jaxgrasp.nlp import StagewiseNLP

Variant = Literal["const", "vary"]
Formulation = Literal["reduced", "full"]

N_NOSLIP = 10
N_JOINT = 24
T_MIN = 0.05
"""s, a lower bound on t_e that keeps h > 0 (never active on a sensible problem)."""


@dataclasses.dataclass(frozen=True)
class OCPOptions:
    """Static transcription options (they fix shapes; one compilation per value)."""

    variant: Variant = "const"
    """'const': one f_p for the whole motion; 'vary': f_p(t) optimised."""
    formulation: Formulation = "reduced"
    """'reduced': q(s) from IK; 'full': q as states integrated through J^-1 xi."""
    N: int = 100
    """Number of intervals."""
    constraint_points: int = 4
    """Constraint points (and RK4 steps of the full formulation) per interval; 1 = nodes only."""
    eps: float = 1e-3
    """N, smoothing of the friction-cone norm (conservative by eps/mu*)."""
    feature_pieces: int = 256
    """Reduced form: rows of the quintic Hermite table (:mod:`jaxgrasp.model.hermite`) of the s-only
    point features (q'(s) of the IK, the pad wrench coefficients) that the solver evaluates
    instead of the closed-form IK. The table has ``spans * (feature_pieces // spans)`` pieces
    (no piece straddles one of the path's B-spline spans), padded to ``feature_pieces`` rows,
    so paths of every control-point count share one solver program. Its error on the bundled
    paths is <= 4e-10 of each feature's range in value, <= 1e-7 in the first and <= 1.2e-5 in
    the second s-derivative (which only shape the Newton model; tests/test_hermite.py); plans
    are re-checked with the exact IK on the fine grid. 0: the exact features at every point
    and iteration."""
    robust: int = 0
    """Realisations R of an uncertainty set (:mod:`jaxgrasp.model.uncertainty`) whose contact rows are
    imposed at every point, sharing one motion and f_p (``Params.robust``); 0: the nominal
    problem. The point rows become 8 R contact rows, the f_p bounds and the joint speeds."""

    def __post_init__(self):
        if self.variant not in ("const", "vary"):
            raise ValueError(f"variant = {self.variant!r}: expected 'const' or 'vary'")
        if self.formulation not in ("reduced", "full"):
            raise ValueError(f"formulation = {self.formulation!r}: expected 'reduced' or 'full'")
        if not isinstance(self.N, int) or self.N < 2:
            raise ValueError(f"N = {self.N!r}: expected an integer >= 2")
        if not isinstance(self.constraint_points, int) or self.constraint_points < 1:
            raise ValueError(f"constraint_points = {self.constraint_points!r}: expected an integer >= 1")
        if not isinstance(self.feature_pieces, int) or self.feature_pieces < 0:
            raise ValueError(f"feature_pieces = {self.feature_pieces!r}: expected an integer >= 0")
        if not isinstance(self.robust, int) or self.robust < 0:
            raise ValueError(f"robust = {self.robust!r}: expected an integer >= 0 (realisations)")

    @property
    def n_x(self) -> int:
        return 6 if self.formulation == "reduced" else 18

    @property
    def n(self) -> int:
        return self.n_x + 2

    @property
    def n_contact(self) -> int:
        """No-slip rows per point: 8 per realisation (one for the nominal problem), then the f_p bounds."""
        return friction.N_SLIP * max(self.robust, 1) + 2


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Scales:
    """Reference values of the scaled problem (traced: they depend on the scenario)."""

    T0: jax.Array
    """s, initial estimate of t_e (scale of time)."""
    F: jax.Array
    """N, force scale."""
    J0: jax.Array
    """objective scale."""
    w: Float[Array, "*b n"]
    """scale of each stage-vector entry."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Params:
    """Everything numeric the stage functions need (the scenario and the scales)."""

    scn: Scenario
    scales: Scales
    features: Float[Array, "*b R 6 44"] | None = None
    """Hermite table of :func:`point_features` (reduced form, ``feature_pieces`` > 0), padded
    to R rows."""
    pieces: jax.Array | None = None
    """() number of pieces of ``features`` (its rows beyond are padding)."""
    robust: rset.RobustSet | None = None
    """The realisations whose contact rows are imposed (``OCPOptions.robust`` > 0), else None."""


# ---------------------------------------------------------------------------------------
# Exact triple integrator
# ---------------------------------------------------------------------------------------


def propagate(x6: Float[Array, "*b 6"], u: Float[Array, "*b 2"], tau) -> Float[Array, "*b 6"]:
    """Exact solution of the (s, f_p) triple integrator after tau with constant jerk u."""
    tau = jnp.asarray(tau)[..., None]
    sig, sd, sdd = x6[..., 0:2], x6[..., 2:4], x6[..., 4:6]
    sig1 = sig + tau * sd + tau**2 / 2 * sdd + tau**3 / 6 * u
    sd1 = sd + tau * sdd + tau**2 / 2 * u
    sdd1 = sdd + tau * u
    return jnp.concatenate([sig1, sd1, sdd1], -1)


# ---------------------------------------------------------------------------------------
# Joint speeds
# ---------------------------------------------------------------------------------------


def _joint_speed_ineq(scn: Scenario, qdot12):
    r = qdot12 / jnp.concatenate([scn.qdot_max, scn.qdot_max])
    return jnp.concatenate([r - 1.0, -r - 1.0])


# ---------------------------------------------------------------------------------------
# The NLP
# ---------------------------------------------------------------------------------------


_RK4_A = (0.0, 0.5, 0.5, 1.0)
"""Classical RK4: where each stage evaluates (fractions of the step)."""
_RK4_B = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)
"""Classical RK4: each stage's weight."""


def _rk4_step(f, y, d0, dt):
    """One classical RK4 step of dy/dtau = f(y, d) from tau-offset d0 (y a pytree): the four
    stages as one ``lax.scan``, so the stage (the full form's J^-1 xi and its derivatives) is
    traced once instead of four times (a smaller program to compile, at some run time:
    ``benchmarks/results/solver_vs_casadi_full.md``)."""
    def stage(c, ab):
        acc, k = c
        a, b = ab
        k = f(jax.tree_util.tree_map(lambda y_, k_: y_ + (a * dt) * k_, y, k), d0 + a * dt)
        return (jax.tree_util.tree_map(lambda s_, k_: s_ + (b * dt) * k_, acc, k), k), None

    zero = jax.tree_util.tree_map(jnp.zeros_like, y)
    (acc, _), _ = jax.lax.scan(stage, (y, zero), (jnp.asarray(_RK4_A), jnp.asarray(_RK4_B)))
    return acc


def _rk4_q(twist, x6, v, q12, M: int, N: int, steps: int | None = None):
    """RK4 (``steps`` of the M steps over one interval of tau-length 1/N; all M by default)
    of dq/dtau = J^-1 xi(s, s') along the exact cubic, with ``twist(s)`` the (12,) flange
    twists per unit s' (xi is linear in s'); returns q at the steps + 1 points."""
    dt = 1.0 / (N * M)

    def rhs(q, d):
        xs = propagate(x6, v, d)
        xi = twist(xs[0]) * xs[2]
        return arms.joint_velocities_from_twists(q[:6], q[6:], xi[:6], xi[6:])

    def step(q, j):
        q1 = _rk4_step(rhs, q, j * dt, dt)
        return q1, q1

    steps = M if steps is None else steps
    if steps == 0:
        return q12[None]
    _, qs = jax.lax.scan(step, q12, jnp.arange(steps, dtype=x6.dtype))
    return jnp.concatenate([q12[None], qs], 0)


def _path_state(sig):
    """(x6, v) of :func:`propagate` for the s-jet sig = (s, s', s'', s-jerk), f_p's entries zero
    (the RK4 reads s alone)."""
    zero = jnp.zeros_like(sig[0])
    return jnp.stack([sig[0], zero, sig[1], zero, sig[2], zero]), jnp.stack([sig[3], zero])


def _rk4_table_core(table, pieces, z, M: int, N: int, steps: int):
    """:func:`_rk4_q` with the twists from the feature table's first 12 columns, as a function
    of z = (s, s', s'', s-jerk, q_l, q_r) (16,): everything of the stage the RK4 reads."""
    x6, v = _path_state(z[:4])
    return _rk4_q(lambda s: hermite.evaluate(table, s, pieces), x6, v, z[4:], M, N, steps)


@functools.partial(jax.custom_jvp, nondiff_argnums=(3, 4, 5))
def _rk4_table(table, pieces, z, M: int, N: int, steps: int):
    """:func:`_rk4_table_core`, whose forward-mode derivative pushes z's 16 directions through the
    RK4 once, whatever the number of tangents (jacfwd over a link's 41 variables would push
    all 41; ``benchmarks/full_form_profile.py``)."""
    return _rk4_table_core(table, pieces, z, M, N, steps)


def _qdot_sensitivity(table, pieces, sig, q, dq, d):
    """dq/dtau = J(q)^-1 xi at tau-offset d of the interval (xi = the table's twists at s(d)
    times s'(d), as :func:`_rk4_q`), and its derivative (12, 16) for a q whose derivative in
    z = (sig, q_0) is dq (12, 16). Along q: -J^-1 (dJ/dq . q_dot) dq, with dJ/dq from six
    forward directions per arm; along the s-jet sig (s, s', s'', s-jerk): J^-1 dxi, the same
    factors' solves. (Forward mode through the RK4 pushes all 16 directions through the
    kinematics instead: ``benchmarks/full_form_profile.py``'s link derivatives.)"""
    one = jnp.ones_like(d)
    cs = jnp.stack([one, d, d * d / 2, d * d * d / 6])      # d s(d) / d sig
    cv = jnp.stack([0.0 * one, one, d, d * d / 2])          # d s'(d) / d sig
    xs = propagate(*_path_state(sig), d)
    T, dT = jax.jvp(lambda s_: hermite.evaluate(table, s_, pieces), (xs[0],), (jnp.ones_like(xs[0]),))
    xi = (T * xs[2]).reshape(2, 6)
    dxi = (dT[:, None] * xs[2] * cs + T[:, None] * cv).reshape(2, 6, 4)
    dJ, J = jax.vmap(jax.jacfwd(lambda q_: (kinematics.jacobian(q_),) * 2, has_aux=True))(q.reshape(2, 6))
    factors = frames.factor_small(J)
    qd = frames.solve_factored(factors, xi[..., None])[..., 0]                      # (2, 6)
    G = jnp.einsum("...abi,...b->...ai", dJ, qd)                                     # d(J x)/dq at x = q_dot
    rhs = jnp.concatenate([dxi, jnp.zeros((2, 6, 12), dxi.dtype)], -1) - G @ dq.reshape(2, 6, 16)
    return qd.reshape(12), frames.solve_factored(factors, rhs).reshape(12, 16)


def _rk4_table_sensitivity(table, pieces, z, M: int, N: int, steps: int):
    """(:func:`_rk4_table_core`, its Jacobian in z (steps+1, 12, 16)): the RK4's sensitivity
    recursion, each stage's derivative from :func:`_qdot_sensitivity`."""
    dt = 1.0 / (N * M)
    sig, q0 = z[:4], z[4:]
    dq0 = jnp.concatenate([jnp.zeros((12, 4), z.dtype), jnp.eye(12, dtype=z.dtype)], -1)

    def rhs(y, d):
        return _qdot_sensitivity(table, pieces, sig, y[0], y[1], d)

    def step(c, j):
        c1 = _rk4_step(rhs, c, j * dt, dt)
        return c1, c1

    if steps == 0:
        return q0[None], dq0[None]
    _, (qs, dqs) = jax.lax.scan(step, (q0, dq0), jnp.arange(steps, dtype=z.dtype))
    return jnp.concatenate([q0[None], qs], 0), jnp.concatenate([dq0[None], dqs], 0)


def _rk4_table_jvp(M, N, steps, primals, tangents):
    table, pieces, z = primals
    d_table, d_pieces, dz = tangents
    if isinstance(dz, SymbolicZero):
        y = _rk4_table_core(table, pieces, z, M, N, steps)
        dy = jnp.zeros_like(y)
    else:
        y, J = _rk4_table_sensitivity(table, pieces, z, M, N, steps)
        dy = J @ dz                                                       # (steps+1, 12, 16) @ (16,)
    if not (isinstance(d_table, SymbolicZero) and isinstance(d_pieces, SymbolicZero)):
        # the table's own tangent (a derivative in the scenario's numeric fields)
        d_table = jnp.zeros_like(table) if isinstance(d_table, SymbolicZero) else d_table
        d_pieces = jnp.zeros_like(pieces) if isinstance(d_pieces, SymbolicZero) else d_pieces
        dy = dy + jax.jvp(lambda t, k: _rk4_table_core(t, k, z, M, N, steps), (table, pieces),
                          (d_table, d_pieces))[1]
    return y, dy


_rk4_table.defjvp(_rk4_table_jvp, symbolic_zeros=True)


def _rk4_stage(prm, x6, v, q12, M: int, N: int, steps: int | None = None):
    """:func:`_rk4_q` of a stage: through :func:`_rk4_table` when the twists come from the
    table, else with the exact path's twists per unit s'."""
    steps = M if steps is None else steps
    if prm.features is None or steps == 0:
        def twist(s):
            return jnp.concatenate(arms.flange_twists(prm.scn, s, jnp.ones_like(s)))

        return _rk4_q(twist, x6, v, q12, M, N, steps)
    z = jnp.concatenate([jnp.stack([x6[0], x6[2], x6[4], v[0]]), q12])
    return _rk4_table(prm.features[..., :12], prm.pieces, z, M, N, steps)


def to_physical(x_tau, v, T):
    """Convert tau-derivative states and tau-jerks to time derivatives (s, f_p unchanged)."""
    T = jnp.asarray(T)[..., None]
    fac6 = jnp.concatenate([jnp.ones_like(T), jnp.ones_like(T), 1 / T, 1 / T, 1 / T**2, 1 / T**2], -1)
    x6 = x_tau[..., :6] * fac6[..., None, :]
    x = jnp.concatenate([x6, x_tau[..., 6:]], -1)
    return x, v / T[..., None] ** 3


def to_tau(x, u, T):
    """Inverse of :func:`to_physical`."""
    T = jnp.asarray(T)[..., None]
    fac6 = jnp.concatenate([jnp.ones_like(T), jnp.ones_like(T), T, T, T**2, T**2], -1)
    x6 = x[..., :6] * fac6[..., None, :]
    return jnp.concatenate([x6, x[..., 6:]], -1), u * T[..., None] ** 3


def build_nlp(opts: OCPOptions) -> StagewiseNLP:
    """The stage functions of the OCP for the given static options."""
    N, M, n_x = opts.N, opts.constraint_points, opts.n_x
    full = opts.formulation == "full"
    eps = opts.eps
    taus = np.arange(M) / (M * N)
    dtau = 1.0 / N

    R = opts.robust
    features_of = full_point_features if full else point_features

    def unpack(wt, pt, k, prm: Params):
        sc = prm.scales
        w = wt * sc.w
        x, v = w[:n_x], w[n_x:]
        T = sc.T0 * jnp.exp(pt[0])
        last = k == N
        return w, x, v, T, last

    def point_map(wt, pt, k, prm: Params):
        """Motion state z = (s, f_p, s_dot, s_ddot) in SI units at the M instants of interval k,
        then (full form) q_l, q_r there from the RK4 sub-steps."""
        _, x, v, T, last = unpack(wt, pt, k, prm)
        offs = jnp.where(last, 0.0, jnp.asarray(taus))
        xs = jax.vmap(lambda o: propagate(x[:6], v, o))(offs)
        z = jnp.stack([xs[:, 0], xs[:, 1], xs[:, 2] / T, xs[:, 4] / T**2], -1)
        if not full:
            return z
        qs = _rk4_stage(prm, x[:6], v, x[6:18], M, N, steps=M - 1)
        qs = jnp.where(last, jnp.broadcast_to(x[6:18], qs.shape), qs)
        return jnp.concatenate([z, qs], -1)

    def point_feature(s, k, prm: Params):
        if prm.features is None:
            return features_of(prm.scn, s)
        return hermite.evaluate(prm.features, s, prm.pieces)

    def point_fn(z, phi, k, prm: Params):
        scn = prm.scn
        fp, sd, sdd = z[1], z[2], z[3]
        local = phi[12:].reshape(8, 4) @ jnp.stack([sd * sd, sdd, jnp.ones_like(sd), fp])
        if R:
            ns = rset.contact_rows(scn, prm.robust, local, fp, eps)
        else:
            ns = friction.no_slip_from_local(scn, local, fp, eps=eps)
        if full:   # q_dot = J(q)^-1 xi, xi = the twists per unit s' times s_dot
            xi = phi[:12] * sd
            qd = arms.joint_velocities_from_twists(z[4:10], z[10:16], xi[:6], xi[6:])
        else:      # q_dot = q'(s) s_dot
            qd = phi[:12] * sd
        return jnp.concatenate([ns / prm.scales.F, _joint_speed_ineq(scn, qd)])

    def node_fn(wt, pt, k, prm: Params):
        scn, sc = prm.scn, prm.scales
        w, x, v, T, last = unpack(wt, pt, k, prm)
        d = jnp.where(last, 0.0, dtau)
        fp, fpd, fpdd = x[1], x[3], x[5]
        int_fp = d * fp + d**2 / 2 * fpd + d**3 / 6 * fpdd + d**4 / 24 * v[1]
        cost = (T * (d + scn.k1 * int_fp) + scn.k2 * d * jnp.sum(v * v) / T**5) / sc.J0
        jscale = scn.jerk_max * sc.T0**3
        jb = scn.jerk_max * T**3
        jerk = jnp.concatenate([(v - jb) / jscale, (-v - jb) / jscale])
        tmin = jnp.where(last, (T_MIN - T) / sc.T0, -1.0)
        ineq = jnp.concatenate([jerk, tmin[None]])
        return cost, jnp.zeros((0,)), ineq

    def link_fn(wt, wt1, pt, k, prm: Params):
        sc = prm.scales
        w, w1 = wt * sc.w, wt1 * sc.w
        x, v, x1 = w[:n_x], w[n_x:], w1[:n_x]
        eq = (x1[:6] - propagate(x[:6], v, dtau)) / sc.w[:6]
        if full:
            qs = _rk4_stage(prm, x[:6], v, x[6:18], M, N)
            eq = jnp.concatenate([eq, x1[6:18] - qs[-1]])
        return link_cost(wt, wt1, pt, k, prm), eq, jnp.zeros((0,))

    def link_cost(wt, wt1, pt, k, prm: Params):
        return jnp.zeros((), wt.dtype)   # the cost is integrated at the nodes

    m_pt = opts.n_contact + N_JOINT
    m_in = M * m_pt + 4 + 1
    l_eq = 6 + (12 if full else 0)
    return StagewiseNLP(N=N, n=opts.n, n_p=1, m_eq=0, m_in=m_in, l_eq=l_eq, l_in=0,
                        node_fn=node_fn, link_fn=link_fn, point_map=point_map, point_fn=point_fn, n_points=M,
                        m_pt=m_pt, point_feature=point_feature, link_cost=link_cost)


def point_features(scn: Scenario, s) -> Float[Array, "44"]:
    """Everything the point rows need from s alone (44,): q'(s) of both arms (the joint
    speeds are q'(s) s_dot), then the (8, 4) coefficients of the pad wrench components in
    [s_dot^2, s_ddot, 1, f_p] (:func:`friction.local_coefficients`), row-major."""
    dql, dqr = arms.joint_path_derivative(scn, s)
    coef = friction.local_coefficients(scn, path.path_geometry(scn, s))
    return jnp.concatenate([dql, dqr, coef.reshape(-1)])


def full_point_features(scn: Scenario, s) -> Float[Array, "44"]:
    """The full formulation's s-only features (44,): the flange twists per unit s' of both arms
    in their base frames (xi_j(s, s_dot) = this times s_dot, :func:`arms.flange_twists`), then
    the pad wrench coefficients as in :func:`point_features`."""
    xl, xr = arms.flange_twists(scn, s, jnp.ones_like(s))
    coef = friction.local_coefficients(scn, path.path_geometry(scn, s))
    return jnp.concatenate([xl, xr, coef.reshape(-1)])


FEATURE_ORDER = 32
"""Degree of the per-span Chebyshev interpolant the feature table is read from: at 32 the
table's error is the quintic's own on every bundled path (24 left 3D2's 20x above it)."""


def feature_pieces(n_ctrl: int, degree: int, opts: OCPOptions) -> tuple[int, int]:
    """(pieces, rows) of the feature table for a path of ``n_ctrl`` control points: a whole
    number of pieces per B-spline span, at most ``opts.feature_pieces`` rows (more only when
    the path has more spans than that)."""
    spans = n_ctrl - degree
    per_span = max(1, opts.feature_pieces // spans)
    return spans * per_span, max(opts.feature_pieces, spans)


def feature_table(scn: Scenario, opts: OCPOptions) -> tuple[Float[Array, "R 6 44"], jax.Array] | None:
    """The Hermite table of the s-only point features (:func:`point_features`, or
    :func:`full_point_features` for the full form) and its piece count (None for
    ``feature_pieces = 0``)."""
    if opts.feature_pieces == 0:
        return None
    pieces, rows = feature_pieces(scn.n_ctrl, scn.degree, opts)
    spans = scn.n_ctrl - scn.degree
    fn = full_point_features if opts.formulation == "full" else point_features
    table = hermite.tabulate_spans(lambda s: fn(scn, s), spans, pieces // spans,
                                   FEATURE_ORDER, rows=rows)
    return table, jnp.asarray(pieces, dtype=jnp.float64)


def solver_params(prm: Params, opts: OCPOptions) -> Params:
    """The parameters as the solver program takes them: with a feature table (the reduced
    form) the stage functions never evaluate the path, so its control points are dropped and
    problems on paths of every shape share one program (their set-up programs differ)."""
    if prm.features is None:
        return prm
    scn = prm.scn
    core = dataclasses.replace(scn, position=scn.position[..., :0, :], euler_xyz=scn.euler_xyz[..., :0, :],
                               degree=0, has_seeds=False, name="", source="")
    return dataclasses.replace(prm, scn=core)


def fixed_mask(opts: OCPOptions) -> np.ndarray:
    """(N+1, n) bool: entries held at their initial values (boundary conditions)."""
    n_x, N = opts.n_x, opts.N
    fx = np.zeros((N + 1, opts.n), bool)
    # x = [s, fp, s', fp', s'', fp'', q...]
    fx[0, [0, 2, 4]] = True
    fx[-1, [0, 2, 4]] = True
    fx[-1, n_x:] = True  # dummy control of the last stage
    if opts.variant == "vary":
        fx[0, [3, 5]] = True
        fx[-1, [3, 5]] = True
    else:
        fx[:, [3, 5]] = True
        fx[:, n_x + 1] = True
    if opts.formulation == "full":
        fx[0, 6:18] = True
    return fx


# ---------------------------------------------------------------------------------------
# Initial guess
# ---------------------------------------------------------------------------------------


def _septic(tau):
    """Rest-to-rest polynomial with zero velocity, acceleration and jerk at both ends."""
    s = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
    ds = 140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6
    dds = 420 * tau**2 - 1680 * tau**3 + 2100 * tau**4 - 840 * tau**5
    ddds = 840 * tau - 5040 * tau**2 + 8400 * tau**3 - 4200 * tau**4
    return s, ds, dds, ddds


_T_FACTORS = np.array([1.0, 1.15, 1.3, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0, 6.0, 10.0])
_GUESS_GRID = 201


def initial_time(scn: Scenario, eps: float = 1e-3):
    """Deterministic t_e estimate for the septic rest-to-rest profile s(t/T).

    T is the smallest value for which the profile respects the joint-speed and jerk limits
    and needs at most 80 % of fp_max to hold the box (tried on a fixed ladder of factors).
    Returns (T0, f_p needed along that profile).
    """
    tau = jnp.linspace(0.0, 1.0, _GUESS_GRID)
    s, ds, dds, ddds = _septic(tau)
    qd = jax.vmap(lambda a, b: arms.joint_speeds_path(scn, a, b))(s, ds)  # T = 1
    ratio = jnp.max(jnp.abs(qd) / jnp.concatenate([scn.qdot_max, scn.qdot_max]))
    T_q = ratio
    T_j = (jnp.max(jnp.abs(ddds)) / scn.jerk_max[0]) ** (1.0 / 3.0)
    T_base = jnp.maximum(jnp.maximum(T_q, T_j), 0.2)

    def need(T):
        req = jax.vmap(lambda a, b, c: friction.required_fp(scn, a, b, c, eps=eps))(s, ds / T, dds / T**2)
        return jnp.max(req)

    Ts = T_base * jnp.asarray(_T_FACTORS)
    needs = jax.vmap(need)(Ts)
    ok = needs <= 0.8 * scn.fp_max
    idx = jnp.where(jnp.any(ok), jnp.argmax(ok), len(_T_FACTORS) - 1)
    return Ts[idx], needs[idx]


def make_scales(scn: Scenario, opts: OCPOptions, T0) -> Scales:
    """Reference values: forces by F = m g / (2 mu*) (clipped into [0.1, 1] fp_max), time by T0,
    tau-jerks by their bounds jerk_max T0^3, the objective by J0 = T0 (1 + k1 F)."""
    F = jnp.clip(scn.mass * GRAVITY / (2.0 * scn.mu_star), 0.1 * scn.fp_max, scn.fp_max)
    J0 = T0 * (1.0 + scn.k1 * F)
    one = jnp.ones(())
    xs = [one, F, one, F, 4.0 * one, F]
    if opts.formulation == "full":
        xs += [one] * 12
    w = jnp.stack(xs + [scn.jerk_max[0] * T0**3, scn.jerk_max[1] * T0**3])
    return Scales(T0=T0, F=F, J0=J0, w=w)


def initial_guess(scn: Scenario, opts: OCPOptions):
    """(w0 scaled (N+1, n), p0 scaled (1,), Params) — deterministic, no per-scenario tuning.

    The septic rest-to-rest profile s(tau) over the time of :func:`initial_time`, a constant
    f_p 10 % above what that profile needs, q from the IK (full formulation).
    """
    N = opts.N
    T0, need = initial_time(scn, opts.eps)
    fp0 = jnp.clip(1.1 * need + 0.5, scn.fp_min, scn.fp_max)
    tau = jnp.linspace(0.0, 1.0, N + 1)
    s, ds, dds, _ = _septic(tau)
    _, _, _, ddds_mid = _septic((jnp.arange(N) + 0.5) / N)
    vmax = scn.jerk_max[0] * T0**3
    v_s = jnp.concatenate([jnp.clip(ddds_mid, -vmax, vmax), jnp.zeros(1)])
    z = jnp.zeros_like(s)
    cols = [s, jnp.full_like(s, fp0), ds, z, dds, z]
    if opts.formulation == "full":
        ql, qr = jax.vmap(lambda a: arms.joint_path(scn, a))(s)
        cols_q = [ql, qr]
    else:
        cols_q = []
    w = jnp.concatenate([jnp.stack(cols, -1)] + cols_q + [jnp.stack([v_s, z], -1)], -1)
    w = w.at[-1, 2].set(0.0).at[-1, 4].set(0.0).at[-1, 0].set(1.0)
    scales = make_scales(scn, opts, T0)
    table = feature_table(scn, opts)
    features, pieces = (None, None) if table is None else table
    return w / scales.w, jnp.array([0.0]), Params(scn=scn, scales=scales, features=features, pieces=pieces)


def scaled_guess(scn: Scenario, opts: OCPOptions, scales: Scales, t_e, x, u):
    """(w0 scaled (N+1, n), p0 scaled (1,)) of a guess in SI units, for the problem scaled by
    ``scales`` (those of :func:`initial_guess`, so both guesses start the same scaled NLP).

    ``x`` (N+1, 6): [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot]; ``u`` (N, 2): the jerks; the
    full form's q are the IK's at the node values of s. The entries :func:`fixed_mask`
    holds (boundary conditions, the last stage's dummy control, the const variant's f_p
    derivatives) are taken from ``x`` and ``u`` as they are: the guess must meet them.
    """
    N = opts.N
    x = jnp.asarray(x, dtype=jnp.float64)
    u = jnp.asarray(u, dtype=jnp.float64)
    if x.shape != (N + 1, 6) or u.shape != (N, 2):
        raise ValueError(f"guess: x {x.shape}, u {u.shape}: expected ({N + 1}, 6) and ({N}, 2) for N = {N}")
    x_tau, v = to_tau(x, u, t_e)
    cols = [x_tau]
    if opts.formulation == "full":
        ql, qr = jax.vmap(lambda a: arms.joint_path(scn, a))(x[:, 0])
        cols += [ql, qr]
    w = jnp.concatenate(cols + [jnp.concatenate([v, jnp.zeros((1, 2))])], -1)
    return w / scales.w, jnp.log(jnp.asarray(t_e, dtype=jnp.float64) / scales.T0)[None]


def static_infeasible(scn: Scenario, eps: float = 1e-3) -> jax.Array:
    """True when holding the box at rest at s = 0 or s = 1 needs more than fp_max.

    Both ends are at rest by the boundary conditions, so this is a certificate of
    infeasibility of the whole problem, whatever the motion.
    """
    req0 = friction.required_fp(scn, 0.0, 0.0, 0.0, eps=eps)
    req1 = friction.required_fp(scn, 1.0, 0.0, 0.0, eps=eps)
    return jnp.maximum(req0, req1) > scn.fp_max


def unscale_multipliers(mult, prm: Params, opts: OCPOptions):
    """Multipliers in SI units: objective units per constraint unit (N for no-slip rows,
    joint-speed ratio, tau-jerk, tau-state defects). Same layout as ``mult``."""
    sc = prm.scales
    M = opts.constraint_points
    per_point = jnp.concatenate([jnp.full(opts.n_contact, sc.F), jnp.ones(N_JOINT)])
    in_scale = jnp.concatenate([jnp.tile(per_point, M), prm.scn.jerk_max * sc.T0**3,
                                prm.scn.jerk_max * sc.T0**3, sc.T0[None]])
    eq_scale = sc.w[:6]
    if opts.formulation == "full":
        eq_scale = jnp.concatenate([eq_scale, jnp.ones(12)])
    return type(mult)(
        node_eq=mult.node_eq,
        node_in=mult.node_in * sc.J0 / in_scale,
        link_eq=mult.link_eq * sc.J0 / eq_scale,
        link_in=mult.link_in,
    )
