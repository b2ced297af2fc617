"""The set-up's start: the septic rest-to-rest initial guess, the initial t_e, the scales,
a user's guess in the solver's scaling, the static certificate, and multipliers in SI units."""

from __future__ import annotations
import jax
import jax.numpy as jnp
import numpy as np
from jaxgrasp.model import arms, friction
from jaxgrasp.model.scenario import GRAVITY, Scenario
from jaxgrasp.ocp.features import feature_table
from jaxgrasp.ocp.integrator import to_tau
from jaxgrasp.ocp.options import N_JOINT, OCPOptions, Params, Scales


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
