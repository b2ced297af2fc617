"""The time discretisation: the exact (s, f_p) triple integrator under constant jerk, the
conversions between normalised and physical time, and the full form's RK4 of the joint
angles (q_dot = J^-1 xi along the exact cubic s(t)) with its custom JVP."""

from __future__ import annotations
import functools
import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero
from jaxtyping import Array, Float
from jaxgrasp.model import arms, frames, hermite, kinematics


def propagate(x6: Float[Array, "*b 6"], u: Float[Array, "*b 2"], tau) -> Float[Array, "*b 6"]:
    """Exact solution of the (s, f_p) triple integrator after tau with constant jerk u."""
    tau = jnp.asarray(tau)[..., None]
    sig, sd, sdd = x6[..., 0:2], x6[..., 2:4], x6[..., 4:6]
    sig1 = sig + tau * sd + tau**2 / 2 * sdd + tau**3 / 6 * u
    sd1 = sd + tau * sdd + tau**2 / 2 * u
    sdd1 = sdd + tau * u
    return jnp.concatenate([sig1, sd1, sdd1], -1)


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
