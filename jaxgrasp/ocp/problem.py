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


import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp.model import arms, friction, hermite
from jaxgrasp.model import uncertainty as rset
from jaxgrasp.model.scenario import Scenario
from jaxgrasp.nlp import StagewiseNLP
from jaxgrasp.ocp.options import Variant, Formulation, N_NOSLIP, N_JOINT, T_MIN, OCPOptions, Scales, Params  # noqa: F401  (the OCP's names in one place)
from jaxgrasp.ocp.integrator import propagate, _rk4_stage, to_physical, to_tau  # noqa: F401  (the OCP's names in one place)
from jaxgrasp.ocp.features import point_features, full_point_features, FEATURE_ORDER, feature_pieces, feature_table, solver_params  # noqa: F401  (the OCP's names in one place)
from jaxgrasp.ocp.guess import initial_time, make_scales, initial_guess, scaled_guess, static_infeasible, unscale_multipliers  # noqa: F401  (the OCP's names in one place)


# ---------------------------------------------------------------------------------------
# Joint speeds
# ---------------------------------------------------------------------------------------


def _joint_speed_ineq(scn: Scenario, qdot12):
    r = qdot12 / jnp.concatenate([scn.qdot_max, scn.qdot_max])
    return jnp.concatenate([r - 1.0, -r - 1.0])


# ---------------------------------------------------------------------------------------
# The NLP
# ---------------------------------------------------------------------------------------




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
        rows = jnp.concatenate([ns / prm.scales.F, _joint_speed_ineq(scn, qd)])
        if prm.backoff is not None:   # tightened where a certificate found the rows above their limits
            rows = rows + prm.backoff[k]
        return rows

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


