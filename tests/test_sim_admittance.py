"""The admittance controller (jaxgrasp.sim.admittance): its internal wrench against the
grasp model (eqs. 5-9), its steady state against K^-1, its joint command against finite
differences of the forward kinematics, jit and vmap.
"""

from __future__ import annotations

import pytest
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np


from jaxgrasp.model import arms, frames, grasp, path
from jaxgrasp.sim import admittance
from jaxgrasp.sim.admittance import AdmittanceGains, AdmittanceState, ControlReference, Robots



def _model_reference(scn, s, s_dot, s_ddot, f_p):
    mo = path.object_motion(scn, jnp.asarray(s), jnp.asarray(s_dot), jnp.asarray(s_ddot))
    R0l, rl, rr = grasp.contact_frame(scn, mo.R)
    cw = grasp.contact_wrenches(scn, mo, jnp.asarray(f_p))
    E = jnp.stack([mo.r + rl, mo.r + rr])
    Rd = jnp.stack([R0l @ frames.R_L_TOOL_LEFT, R0l @ frames.R_L_TOOL_RIGHT])
    w = jnp.broadcast_to(mo.omega, (2, 3))
    v = mo.r_dot + jnp.cross(w, E - mo.r)
    ref = ControlReference(p_d=E, R_d=Rd, v_d=v, w_d=w, f_pd=jnp.asarray(f_p), z_l=R0l[:, 2],
                           r_BE=jnp.stack([rl, rr]))
    h = jnp.stack([jnp.concatenate([cw.f_l, cw.t_l]), jnp.concatenate([cw.f_r, cw.t_r])])
    return ref, h


@pytest.mark.slow
def test_internal_wrench_of_the_model_distribution_is_f_p(scn_6d1):
    """With the model's pad wrenches (eq. 10) the measured internal wrench is exactly
    [f_p z_l; 0] (V^dagger W^dagger = 0, V^dagger V = I), so the error vanishes; a 3 N
    extra squeeze on both pads shows up as Delta f_p = -3 N along z_l, +-3 N per robot."""
    ref, h = _model_reference(scn_6d1, 0.37, 0.8, -1.3, 21.0)
    dh_p, dh = admittance.internal_wrench_error(ref, h)
    assert np.abs(np.asarray(dh_p)).max() < 1e-12
    assert np.abs(np.asarray(dh)).max() < 1e-12
    z = ref.z_l
    h2 = h.at[0, :3].add(3.0 * z).at[1, :3].add(-3.0 * z)
    dh_p, dh = admittance.internal_wrench_error(ref, h2)
    assert np.allclose(np.asarray(dh_p[:3]), -3.0 * np.asarray(z), atol=1e-12)
    assert np.allclose(np.asarray(dh[0, :3]), -3.0 * np.asarray(z), atol=1e-12)
    assert np.allclose(np.asarray(dh[1, :3]), 3.0 * np.asarray(z), atol=1e-12)


def test_admittance_steady_state_is_compliance():
    """A constant wrench error drives the offsets to K_t^-1 Delta f and K'_r eps = Delta t
    (eqs. 31-32), integrated for 400 s (the slowest mode, D_z / K_z, is 36 s)."""
    g = AdmittanceGains()
    st = AdmittanceState.initial(jnp.zeros((2, 6)))
    df = jnp.array([[2.0, -1.0, 3.0], [0.5, 0.0, -1.0]])
    dt_ = jnp.array([[0.4, 0.0, -0.2], [0.0, 0.1, 0.0]])

    def body(s, _):
        return admittance.admittance_update(g, s, df, dt_), None

    st, _ = jax.jit(lambda s: jax.lax.scan(body, s, None, length=200_000))(st)
    assert np.allclose(np.asarray(st.dr), np.asarray(df / g.K_t), rtol=1e-4)
    eta, eps = st.q_cd[..., :1], st.q_cd[..., 1:]
    Ke = g.K_r * eps
    k_eps = 2.0 * (eta * Ke + jnp.cross(eps, Ke))
    assert np.allclose(np.asarray(k_eps), np.asarray(dt_), atol=1e-9)
    assert np.allclose(np.linalg.norm(np.asarray(st.q_cd), axis=-1), 1.0, atol=1e-12)
    # the steady state is a fixed point of one step
    st1 = admittance.admittance_update(g, dataclasses.replace(st, dr=df / g.K_t,
                                                              dr_dot=0 * df), df, dt_)
    assert np.abs(np.asarray(st1.dr - df / g.K_t)).max() < 1e-15


@pytest.mark.slow
def test_joint_command_reproduces_the_commanded_twist(scn_6d1):
    """J(q) q_dot_c = flange twist: finite differences of the forward kinematics along
    q_dot_c give the commanded pad-centre velocity and angular velocity."""
    robots = Robots.from_scenario(scn_6d1)
    q = jnp.stack([jnp.asarray(a) for a in arms.joint_path(scn_6d1, jnp.asarray(0.3))])
    R_f, p_f = admittance.flange_pose(robots, q)
    p_tcp = p_f + robots.pad_offset * R_f[..., :, 2]
    v = jnp.array([[0.1, -0.2, 0.05], [0.0, 0.3, -0.1]])
    w = jnp.array([[0.2, 0.1, -0.3], [-0.1, 0.0, 0.4]])
    qd = admittance.joint_velocity_command(robots, q, p_tcp, R_f, v, w, pose_gain=0.0)
    h = 1e-6
    R1, p1 = admittance.flange_pose(robots, q + h * qd)
    R0, p0 = admittance.flange_pose(robots, q - h * qd)
    tcp1 = p1 + robots.pad_offset * R1[..., :, 2]
    tcp0 = p0 + robots.pad_offset * R0[..., :, 2]
    assert np.abs(np.asarray((tcp1 - tcp0) / (2 * h) - v)).max() < 1e-7
    W = (R1 - R0) / (2 * h) @ jnp.swapaxes(R_f, -1, -2)
    w_fd = jnp.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], -1)
    assert np.abs(np.asarray(w_fd - w)).max() < 1e-7


@pytest.mark.slow
def test_control_step_jit_vmap(scn_3d1):
    ref, h = _model_reference(scn_3d1, 0.2, 0.5, 0.0, 20.0)
    q = jnp.stack([jnp.asarray(a) for a in arms.joint_path(scn_3d1, jnp.asarray(0.2))])
    robots, g = Robots.from_scenario(scn_3d1), AdmittanceGains()
    st = AdmittanceState.initial(q)
    f = jax.jit(lambda s, r, w, qq: admittance.control_step(g, robots, s, r, w, qq))
    one = f(st, ref, h, q)
    B = 3
    bat = lambda x: jnp.broadcast_to(x, (B,) + x.shape)  # noqa: E731
    many = jax.jit(jax.vmap(lambda s, r, w, qq: admittance.control_step(g, robots, s, r, w, qq)))(
        jax.tree.map(bat, st), jax.tree.map(bat, ref), bat(h), bat(q))
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(many)):
        assert np.allclose(np.asarray(b), np.asarray(a)[None], atol=1e-12)
    # the model wrenches at the planned pose: only the feed-forward twist is commanded
    xl, xr = arms.flange_twists(scn_3d1, jnp.asarray(0.2), jnp.asarray(0.5))
    qd_model = arms.joint_velocities(scn_3d1, q[0], q[1], jnp.asarray(0.2), jnp.asarray(0.5))
    assert np.abs(np.asarray(one[1]).ravel() - np.asarray(qd_model)).max() < 1e-3
    del xl, xr
