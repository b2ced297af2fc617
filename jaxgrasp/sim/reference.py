"""What the controller should do at every control instant: the plan sampled for a rollout.

The motion follows the exact cubic pieces of the plan between its nodes
(:func:`jaxgrasp.ocp.verify.sample_trajectory`); before it, the squeeze-up ramps f_p and
releases the support (:mod:`jaxgrasp.sim.config`). Pure JAX: jitted once per rollout.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxgrasp.model import arms, frames, grasp, path
from jaxgrasp.sim.admittance import ControlReference
from jaxgrasp.sim.config import RolloutConfig
from jaxgrasp.sim.plan import Plan
from jaxgrasp.ocp.verify import sample_trajectory


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Reference:
    """Planned quantities at every control instant t_k = -t_squeeze + k dt (leading axis n)."""

    t: Float[Array, "n"]
    """s, time (0 = motion start)."""
    s: Float[Array, "n"]
    """path parameter s (0 before the motion)."""
    s_dot: Float[Array, "n"]
    """1/s, path speed (0 outside the motion)."""
    f_p: Float[Array, "n"]
    """N, desired internal force (squeeze ramp before the motion)."""
    ctrl: ControlReference
    """desired pad poses, twists, f_pd, z_l, r_BE (n leading)."""
    box_c: Float[Array, "n 3"]
    """m, planned position of the box centre C."""
    box_R: Float[Array, "n 3 3"]
    """planned box orientation R."""
    R_0l: Float[Array, "n 3 3"]
    """planned contact frame F_l in F_0."""
    f_model: Float[Array, "n 2 3"]
    """N, model pad forces in F_l, [f_Tx, f_Ty, f_N] (eq. 10-11), [left, right]."""
    t_model: Float[Array, "n 2 3"]
    """N m, model pad torques in F_l."""
    support: Float[Array, "n"]
    """N, upward supporting force on the box COM (squeeze-up only), per unit m_true g."""
    in_motion: Float[Array, "n"]
    """1.0 for 0 <= t <= t_e."""
    qdd_d: Float[Array, "n 2 6"]
    """rad/s^2, planned joint accelerations q''(s) s_dot^2 + q'(s) s_ddot (feed-forward)."""


def _smoothstep(x):
    """0 -> 1 on [0, 1] with zero first and second derivatives at both ends (no force jerk)."""
    x = jnp.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def reference(scn, plan: Plan, n_steps: int, cfg: RolloutConfig = RolloutConfig()) -> Reference:
    """The :class:`Reference` of ``plan`` on ``n_steps`` control instants (pure JAX)."""
    dt, T = cfg.dt, cfg.t_squeeze
    t = -T + dt * jnp.arange(n_steps)
    tc = jnp.clip(t, 0.0, plan.t_e)
    xs = sample_trajectory(plan.t_e, plan.x, plan.u, tc)
    moving = (t >= 0.0) & (t <= plan.t_e)
    s = jnp.where(t < 0.0, 0.0, xs[:, 0])
    sd = jnp.where(moving, xs[:, 2], 0.0)
    sdd = jnp.where(moving, xs[:, 4], 0.0)
    f_p = jnp.where(t < 0.0, plan.x[0, 1] * _smoothstep((t + T) / (0.5 * T)), xs[:, 1])
    support = 1.0 - _smoothstep((t + 0.5 * T) / (0.25 * T))
    mo = path.object_motion(scn, jnp.clip(s, 0.0, 1.0), sd, sdd)
    R0l, r_l, r_r = grasp.contact_frame(scn, mo.R)
    cw = grasp.contact_wrenches(scn, mo, f_p)
    E = jnp.stack([mo.r + r_l, mo.r + r_r], 1)                                  # (n, 2, 3)
    R_d = jnp.stack([R0l @ frames.R_L_TOOL_LEFT, R0l @ frames.R_L_TOOL_RIGHT], 1)
    w = jnp.broadcast_to(mo.omega[:, None, :], E.shape)
    v = mo.r_dot[:, None, :] + jnp.cross(w, E - mo.r[:, None, :])
    ctrl = ControlReference(p_d=E, R_d=R_d, v_d=v, w_d=w, f_pd=f_p, z_l=R0l[..., :, 2],
                            r_BE=jnp.stack([r_l, r_r], 1))
    box_c = mo.r - jnp.einsum("nij,j->ni", mo.R, jnp.asarray(_com_in_box(scn)))
    s_c = jnp.clip(s, 0.0, 1.0)

    def qpath(x):
        return jnp.stack(arms.joint_path(scn, x), -2)

    def dq(x):
        return jax.jvp(qpath, (x,), (jnp.ones_like(x),))

    _, q1 = dq(s_c)
    _, q2 = jax.jvp(lambda x: dq(x)[1], (s_c,), (jnp.ones_like(s_c),))
    qdd = q2 * (sd**2)[:, None, None] + q1 * sdd[:, None, None]
    return Reference(t=t, s=s, s_dot=sd, f_p=f_p, ctrl=ctrl, box_c=box_c, box_R=mo.R, R_0l=R0l,
                     f_model=jnp.stack([cw.f_l_local, cw.f_r_local], 1),
                     t_model=jnp.stack([cw.t_l_local, cw.t_r_local], 1),
                     support=support, in_motion=moving.astype(jnp.float64), qdd_d=qdd)


def _com_in_box(scn) -> Array:
    """(3,) m, planned COM B from the box centre C in F_b (traceable twin of scene.com_in_box)."""
    ex, ey = scn.com_offset[0], scn.com_offset[1]
    return jnp.stack([0.0 * ex, ey, -ex])


def start_joints(scn) -> tuple[np.ndarray, np.ndarray]:
    """q_left(0), q_right(0) from the scenario's IK branches (rad)."""
    ql, qr = arms.joint_path(scn, jnp.asarray(0.0))
    return np.asarray(ql), np.asarray(qr)

def control_reference_at(ref: Reference, k) -> ControlReference:
    """The controller's reference at control instant ``k`` (traceable index)."""
    return jax.tree.map(lambda a: a[k], ref.ctrl)


__all__ = ["Reference", "reference", "start_joints", "control_reference_at"]
