"""Grasp statics (eqs. 1-11): wrench identities, pseudo-inverses, closed form vs W^dagger."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.model import grasp
from jaxgrasp.model.frames import R_BL
from jaxgrasp.model.path import object_motion
from jaxgrasp.model.scenario import GRAVITY, bundled_path, load_scenario


@pytest.fixture(scope="module")
def scn():
    return load_scenario(bundled_path("6D2"))


def _random_state(seed, k=16):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(rng.uniform(0, 1, k)), jnp.asarray(rng.uniform(-1, 1.5, k)),
            jnp.asarray(rng.uniform(-3, 3, k)), jnp.asarray(rng.uniform(0, 60, k)))


@jax.jit
def _all(scn, s, sd, sdd, fp):
    m = object_motion(scn, s, sd, sdd)
    hb = grasp.net_wrench(scn, m)
    _, rl, rr = grasp.contact_frame(scn, m.R)
    return m, hb, rl, rr, grasp.contact_wrenches(scn, m, fp), grasp.contact_wrenches_pinv(scn, m, fp)


def test_inertia_of_the_box(scn):
    a, b, c = np.asarray(scn.size)
    m = float(scn.mass)
    np.testing.assert_allclose(np.diag(grasp.inertia_body(scn)),
                               m / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b]))
    # independent: integrate x^2 + y^2 etc. over a sampled uniform box
    pts = (np.random.default_rng(0).uniform(-0.5, 0.5, (200_000, 3)) * [a, b, c])
    Ixx = m * np.mean(pts[:, 1] ** 2 + pts[:, 2] ** 2)
    np.testing.assert_allclose(grasp.inertia_body(scn)[0, 0], Ixx, rtol=1e-2)


def test_pinv_and_internal_basis_identities():
    rng = np.random.default_rng(1)
    rl, rr = jnp.asarray(rng.normal(size=(5, 3))), jnp.asarray(rng.normal(size=(5, 3)))
    W = grasp.grasp_matrix(rl, rr)
    Wp = grasp.grasp_pinv(rl, rr)
    V = grasp.internal_basis(rl, rr)
    Vp = grasp.internal_pinv(rl, rr)
    assert W.shape == (5, 6, 12) and Wp.shape == (5, 12, 6) and V.shape == (5, 12, 6)
    I6 = np.broadcast_to(np.eye(6), (5, 6, 6))
    np.testing.assert_allclose(W @ Wp, I6, atol=1e-14)
    np.testing.assert_allclose(W @ V, 0.0, atol=1e-14)
    np.testing.assert_allclose(Vp @ V, I6, atol=1e-14)
    # W^dagger = G W^T (W G W^T)^-1 with G of eq. (6)
    Z, I = np.zeros((3, 3)), np.eye(3)
    G = np.block([[Z, I, Z, Z], [I, Z, Z, Z], [Z, Z, Z, I], [Z, Z, I, Z]])
    for k in range(5):
        Wk = np.asarray(W[k])
        ref = G @ Wk.T @ np.linalg.inv(Wk @ G @ Wk.T)
        np.testing.assert_allclose(Wp[k], ref, atol=1e-12)
    # V spans the null space of W (rank 6)
    assert np.linalg.matrix_rank(np.asarray(V[0])) == 6


@pytest.mark.slow
def test_net_wrench_by_newton_euler_in_body_frame(scn):
    s, sd, sdd, _ = _random_state(2)
    m, (f_b, t_b), *_ = _all(scn, s, sd, sdd, 0.0)
    np.testing.assert_allclose(f_b, float(scn.mass) * (m.r_ddot + np.array([0, 0, GRAVITY])), atol=1e-12)
    # Euler's equations in F_b: Theta_b w_b' + w_b x Theta_b w_b, with w_b = R^T w
    Rt = jnp.swapaxes(m.R, -1, -2)
    wb = jnp.einsum("...ij,...j->...i", Rt, m.omega)
    wbd = jnp.einsum("...ij,...j->...i", Rt, m.omega_dot)  # (R^T w)' = R^T w_dot
    Tb = grasp.inertia_body(scn)
    tb_body = wbd @ Tb.T + jnp.cross(wb, wb @ Tb.T)
    np.testing.assert_allclose(jnp.einsum("...ij,...j->...i", Rt, t_b), tb_body, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 4])
def test_contact_wrench_identities(scn, seed):
    s, sd, sdd, fp = _random_state(seed)
    m, (f_b, t_b), rl, rr, cw, cw_ref = _all(scn, s, sd, sdd, fp)
    h = grasp.stacked(cw)
    W = grasp.grasp_matrix(rl, rr)
    np.testing.assert_allclose(jnp.einsum("...ij,...j->...i", W, h),
                               jnp.concatenate([f_b, t_b], -1), atol=1e-12)
    np.testing.assert_allclose(cw.f_l + cw.f_r, f_b, atol=1e-12)
    np.testing.assert_allclose(cw.t_l + cw.t_r + jnp.cross(rl, cw.f_l) + jnp.cross(rr, cw.f_r),
                               t_b, atol=1e-12)
    # closed form == W^dagger h_b + V h_p, field by field
    for name in ("f_l", "t_l", "f_r", "t_r", "f_l_local", "t_l_local", "f_r_local", "t_r_local"):
        np.testing.assert_allclose(getattr(cw, name), getattr(cw_ref, name), atol=1e-12, err_msg=name)
    # V^dagger recovers the prestress h_p = [f_p z_l; 0]
    hp = jnp.einsum("...ij,...j->...i", grasp.internal_pinv(rl, rr), h)
    z_l = (m.R @ R_BL)[..., :, 2]
    np.testing.assert_allclose(hp[..., :3], fp[:, None] * z_l, atol=1e-12)
    np.testing.assert_allclose(hp[..., 3:], 0.0, atol=1e-12)
    # local projection: the prestress is purely normal
    np.testing.assert_allclose(cw.f_l_local[..., 2] - cw.f_r_local[..., 2], 2 * fp, atol=1e-12)
    np.testing.assert_allclose(cw.f_l_local[..., :2], cw.f_r_local[..., :2], atol=1e-12)


def test_rest_upright_pad_forces(scn):
    scn0 = scn.replace(com_offset=jnp.array([0.02, 0.0]))
    # upright (theta = 0) at rest: each pad carries half the weight tangentially (along x_l = z_0)
    up = scn0.replace(euler_xyz=jnp.zeros_like(scn0.euler_xyz))
    cw = grasp.contact_wrenches(up, object_motion(up, 0.3, 0.0, 0.0), 7.0)
    half = float(up.mass) * GRAVITY / 2
    np.testing.assert_allclose(cw.f_l_local, [half, 0.0, 7.0], atol=1e-12)
    np.testing.assert_allclose(cw.f_r_local, [half, 0.0, -7.0], atol=1e-12)
    # no contact torque about z_l when e_y = 0 (the weight's lever arm e_x is along x_l = z_0)
    np.testing.assert_allclose(cw.t_l_local[2], 0.0, atol=1e-12)
    np.testing.assert_allclose(cw.t_r_local[2], 0.0, atol=1e-12)


def test_jit_vmap_over_scenario_batch(scn):
    masses = jnp.array([1.0, 2.0, 3.5])
    batch = jax.vmap(lambda mm: scn.replace(mass=mm))(masses)
    fb = jax.jit(jax.vmap(lambda c: grasp.net_wrench(c, object_motion(c, 0.4, 0.5, 0.2))[0]))(batch)
    one = grasp.net_wrench(scn, object_motion(scn, 0.4, 0.5, 0.2))[0] / scn.mass
    np.testing.assert_allclose(fb, masses[:, None] * one, atol=1e-12)
