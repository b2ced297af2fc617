"""XYZ Euler kinematics (eqs. 21-22) against scipy and finite differences of R(theta(t))."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from jaxgrasp.model import orientation as ori
from jaxgrasp.model.path import path_point
from jaxgrasp.model.scenario import bundled_path, load_scenario

rotation_xyz = jax.jit(ori.rotation_xyz)
A_fn = jax.jit(ori.euler_rate_matrix)
A_dot_fn = jax.jit(ori.euler_rate_matrix_dot)
omega_fn = jax.jit(ori.angular_velocity)
omega_dot_fn = jax.jit(ori.angular_acceleration)


def vee(S):
    """Axial vector of the skew part of S."""
    return 0.5 * jnp.stack([S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0],
                            S[..., 1, 0] - S[..., 0, 1]], -1)


def fd_omega(R_of_t, t, h=1e-5):
    """omega = vee(R_dot R^T) with a central difference for R_dot (F_0 components)."""
    R_dot = (R_of_t(t + h) - R_of_t(t - h)) / (2 * h)
    return vee(R_dot @ jnp.swapaxes(R_of_t(t), -1, -2))


def test_rotation_matches_scipy_intrinsic_xyz():
    theta = np.random.default_rng(0).uniform(-np.pi, np.pi, size=(50, 3))
    want = Rotation.from_euler("XYZ", theta).as_matrix()  # intrinsic X, then Y, then Z
    np.testing.assert_allclose(rotation_xyz(theta), want, atol=1e-14)


def test_A_matches_eq22_columns():
    th = jnp.array([0.3, -0.7, 1.1])
    A = A_fn(th)
    cx, sx, cy, sy = np.cos(0.3), np.sin(0.3), np.cos(-0.7), np.sin(-0.7)
    np.testing.assert_allclose(A, [[1, 0, sy], [0, cx, -sx * cy], [0, sx, cx * cy]], atol=1e-15)


def test_omega_and_omega_dot_vs_finite_differences_random_theta():
    rng = np.random.default_rng(1)
    c0, c1, c2, c3 = (jnp.asarray(rng.normal(size=(20, 3))) for _ in range(4))
    theta = lambda t: c0 + c1 * t + c2 * t**2 + c3 * jnp.sin(t)  # noqa: E731
    theta_d = lambda t: c1 + 2 * c2 * t + c3 * jnp.cos(t)  # noqa: E731
    theta_dd = lambda t: 2 * c2 - c3 * jnp.sin(t)  # noqa: E731
    t = 0.37
    R = lambda t: rotation_xyz(theta(t))  # noqa: E731
    w = omega_fn(theta(t), theta_d(t))
    np.testing.assert_allclose(w, fd_omega(R, t), atol=1e-8)
    # A_dot vs a central difference of A(theta(t))
    h = 1e-5
    A_dot_fd = (A_fn(theta(t + h)) - A_fn(theta(t - h))) / (2 * h)
    np.testing.assert_allclose(A_dot_fn(theta(t), theta_d(t)), A_dot_fd, atol=1e-8)
    # omega_dot vs a central difference of omega(t) = vee(R_dot R^T) (FD only)
    h2 = 1e-3
    wd_fd = (fd_omega(R, t + h2) - fd_omega(R, t - h2)) / (2 * h2)
    wd = omega_dot_fn(theta(t), theta_d(t), theta_dd(t))
    np.testing.assert_allclose(wd, wd_fd, atol=1e-5 * (1 + np.abs(wd_fd).max()))
    # without the A_dot term the check must fail (the test is not vacuous)
    wd_wrong = jnp.einsum("...ij,...j->...i", A_fn(theta(t)), theta_dd(t))
    assert np.abs(wd_wrong - wd_fd).max() > 1e-2


def test_omega_along_6D1_path_with_smooth_motion_law():
    scn = load_scenario(bundled_path("6D1"))
    # smooth motion law s(t) inside (0, 1)
    s_of_t = lambda t: 0.5 + 0.35 * jnp.sin(1.7 * t + 0.3) + 0.05 * t**2  # noqa: E731
    sd_of_t = lambda t: 0.35 * 1.7 * jnp.cos(1.7 * t + 0.3) + 0.1 * t  # noqa: E731
    sdd_of_t = lambda t: -0.35 * 1.7**2 * jnp.sin(1.7 * t + 0.3) + 0.1  # noqa: E731
    pp = jax.jit(lambda s: path_point(scn, s))
    R = lambda t: rotation_xyz(pp(s_of_t(t)).theta)  # noqa: E731
    ts = jnp.linspace(-0.6, 0.9, 9)
    p = pp(s_of_t(ts))
    th_d = p.dtheta * sd_of_t(ts)[:, None]
    th_dd = p.ddtheta * sd_of_t(ts)[:, None] ** 2 + p.dtheta * sdd_of_t(ts)[:, None]
    w = omega_fn(p.theta, th_d)
    assert np.abs(w).max() > 0.5  # the path really rotates
    np.testing.assert_allclose(w, fd_omega(R, ts), atol=1e-7)
    h2 = 1e-3
    wd_fd = (fd_omega(R, ts + h2) - fd_omega(R, ts - h2)) / (2 * h2)
    wd = omega_dot_fn(p.theta, th_d, th_dd)
    np.testing.assert_allclose(wd, wd_fd, atol=1e-5 * (1 + np.abs(wd_fd).max()))


def test_batching_and_vmap():
    th = jnp.asarray(np.random.default_rng(2).normal(size=(4, 5, 3)))
    thd = jnp.asarray(np.random.default_rng(3).normal(size=(4, 5, 3)))
    assert rotation_xyz(th).shape == (4, 5, 3, 3)
    v = jax.vmap(jax.vmap(ori.angular_acceleration))(th, thd, thd)
    np.testing.assert_allclose(v, omega_dot_fn(th, thd, thd), atol=1e-14)
