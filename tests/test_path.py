"""Path geometry and object motion (eqs. 17-21) against finite differences in time."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.model import path
from jaxgrasp.model.orientation import rotation_xyz
from jaxgrasp.model.scenario import BUNDLED, bundled_path, load_scenario


@pytest.fixture(scope="module")
def scenarios():
    return {n: load_scenario(bundled_path(n)) for n in BUNDLED}


@pytest.mark.slow
def test_path_ends_interpolate_control_points(scenarios):
    for scn in scenarios.values():
        pp = path.path_point(scn, jnp.array([0.0, 1.0]))
        np.testing.assert_allclose(pp.r[0], scn.position[0], atol=1e-14)
        np.testing.assert_allclose(pp.r[1], scn.position[-1], atol=1e-14)
        np.testing.assert_allclose(pp.theta[1], scn.euler_xyz[-1], atol=1e-14)
        r, R = path.object_pose(scn, 1.0)
        np.testing.assert_allclose(r, scn.position[-1], atol=1e-14)
        np.testing.assert_allclose(R, rotation_xyz(scn.euler_xyz[-1]), atol=1e-14)


def test_path_point_derivatives_vs_finite_differences(scenarios):
    scn = scenarios["6D2"]
    f = jax.jit(lambda s: path.path_point(scn, s))
    s = jnp.linspace(0.05, 0.95, 7) + 0.013  # off the knots
    h = 1e-5
    a, b, m = f(s + h), f(s - h), f(s)
    for v, dv in (("r", "dr"), ("dr", "ddr"), ("ddr", "dddr"), ("theta", "dtheta"),
                  ("dtheta", "ddtheta"), ("ddtheta", "dddtheta")):
        fd = (getattr(a, v) - getattr(b, v)) / (2 * h)
        scale = 1 + np.abs(getattr(m, dv)).max()
        np.testing.assert_allclose(getattr(m, dv), fd, atol=1e-6 * scale, err_msg=dv)


@pytest.mark.parametrize("name", ["3D2", "6D1"])
def test_object_motion_vs_time_finite_differences(scenarios, name):
    scn = scenarios[name]
    # smooth motion law s(t) = s0 + v t + a t^2 + b t^3 through the middle of the path
    s0, v, a, b = 0.45, 0.6, -0.4, 0.3
    s_t = lambda t: s0 + v * t + a * t**2 + b * t**3  # noqa: E731
    sd_t = lambda t: v + 2 * a * t + 3 * b * t**2  # noqa: E731
    sdd_t = lambda t: 2 * a + 6 * b * t  # noqa: E731
    motion = jax.jit(lambda t: path.object_motion(scn, s_t(t), sd_t(t), sdd_t(t)))
    ts = jnp.array([-0.3, -0.1, 0.0, 0.2, 0.35])
    m = motion(ts)
    h = 1e-4
    mp, mm = motion(ts + h), motion(ts - h)
    fd = lambda x: (getattr(mp, x) - getattr(mm, x)) / (2 * h)  # noqa: E731
    tol = lambda x: 1e-6 * (1 + np.abs(x).max())  # noqa: E731
    np.testing.assert_allclose(m.r_dot, fd("r"), atol=tol(m.r_dot))
    np.testing.assert_allclose(m.r_ddot, fd("r_dot"), atol=tol(m.r_ddot))
    np.testing.assert_allclose(m.theta_dot, fd("theta"), atol=tol(m.theta_dot))
    np.testing.assert_allclose(m.theta_ddot, fd("theta_dot"), atol=tol(m.theta_ddot))
    np.testing.assert_allclose(m.omega_dot, fd("omega"), atol=tol(m.omega_dot))
    # omega from R_dot R^T
    R_dot = fd("R")
    S = R_dot @ jnp.swapaxes(m.R, -1, -2)
    w = 0.5 * jnp.stack([S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0],
                         S[..., 1, 0] - S[..., 0, 1]], -1)
    np.testing.assert_allclose(m.omega, w, atol=tol(m.omega))
    np.testing.assert_allclose(m.R, rotation_xyz(m.theta), atol=1e-15)


@pytest.mark.slow
def test_broadcasting_batches_and_scenario_vmap(scenarios):
    scn = scenarios["6D1"]
    s = jnp.linspace(0, 1, 12).reshape(3, 4)
    m = path.object_motion(scn, s, 0.7, jnp.full((3, 4), 0.2))
    assert m.r.shape == (3, 4, 3) and m.R.shape == (3, 4, 3, 3) and m.omega_dot.shape == (3, 4, 3)
    one = path.object_motion(scn, s[1, 2], 0.7, 0.2)
    np.testing.assert_allclose(m.omega_dot[1, 2], one.omega_dot, atol=1e-14)
    # batch of scenarios with shifted paths, vmapped over the Scenario pytree
    shifts = jnp.array([0.0, 0.1, -0.2])
    batch = jax.vmap(lambda d: scn.replace(position=scn.position + d))(shifts)
    rb = jax.jit(jax.vmap(lambda c: path.object_motion(c, 0.3, 0.5, 0.1).r))(batch)
    np.testing.assert_allclose(rb - rb[0], jnp.broadcast_to(shifts[:, None], (3, 3)), atol=1e-14)


@pytest.mark.slow
def test_path_rates_match_motion_over_s_dot(scenarios):
    scn = scenarios["6D2"]
    s = jnp.linspace(0, 1, 5)
    dr, dw = path.path_rates(scn, s)
    m = path.object_motion(scn, s, 0.8, 0.0)
    np.testing.assert_allclose(0.8 * dr, m.r_dot, atol=1e-14)
    np.testing.assert_allclose(0.8 * dw, m.omega, atol=1e-14)


@pytest.mark.slow
def test_motion_from_geometry_equals_the_chain_rule(scenarios):
    """The s-only geometry (what object_motion and the planner's wrench coefficients are
    built from) rebuilds the motion of eqs. 19-21 written out directly with the time
    derivatives theta_dot = theta' s_dot, theta_ddot = theta'' s_dot^2 + theta' s_ddot,
    inside and slightly outside [0, 1]."""
    from jaxgrasp.model.orientation import angular_acceleration, angular_velocity

    s = jnp.linspace(-0.01, 1.01, 41)
    sd = jnp.linspace(0.1, 0.9, 41)
    sdd = jnp.linspace(-2.0, 2.0, 41)
    for scn in scenarios.values():
        pp = path.path_point(scn, s)
        x, xx = sd[:, None], sdd[:, None]
        th_dot = pp.dtheta * x
        th_ddot = pp.ddtheta * x**2 + pp.dtheta * xx
        ref = dict(r=pp.r, r_dot=pp.dr * x, r_ddot=pp.ddr * x**2 + pp.dr * xx, R=rotation_xyz(pp.theta),
                   omega=angular_velocity(pp.theta, th_dot),
                   omega_dot=angular_acceleration(pp.theta, th_dot, th_ddot),
                   theta=pp.theta, theta_dot=th_dot, theta_ddot=th_ddot)
        b = path.motion_from_geometry(path.path_geometry(scn, s), sd, sdd)
        for f, v in ref.items():
            np.testing.assert_allclose(getattr(b, f), v, rtol=1e-12, atol=1e-12, err_msg=f)
