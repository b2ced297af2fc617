"""No-slip constraints (eqs. 12, 15, 24-25): analytic cases, f_p structure, gradients, tracing."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.model import friction, grasp
from jaxgrasp.model.path import object_motion
from jaxgrasp.model.scenario import GRAVITY, bundled_path, load_scenario

EPS = 1e-3
IDX = {n: i for i, n in enumerate(friction.NO_SLIP_NAMES)}

no_slip = jax.jit(friction.no_slip_constraints, static_argnames=("eps",))
required_fp = jax.jit(friction.required_fp, static_argnames=("eps",))
contact_report = jax.jit(friction.contact_report)
contact_wrenches = jax.jit(grasp.contact_wrenches)


@pytest.fixture(scope="module")
def scn():
    return load_scenario(bundled_path("6D2"))


def _upright(scn, **kw):
    return scn.replace(euler_xyz=jnp.zeros_like(scn.euler_xyz), **kw)


@pytest.mark.slow
def test_names_and_shapes(scn):
    assert friction.NO_SLIP_NAMES == (
        "normal_left", "normal_right", "cone_left", "cone_right", "torsion_left_pos",
        "torsion_left_neg", "torsion_right_pos", "torsion_right_neg", "fp_min", "fp_max")
    s = jnp.linspace(0, 1, 6).reshape(2, 3)
    assert no_slip(scn, s, 0.5, 0.1, 20.0).shape == (2, 3, 10)
    assert no_slip(scn, 0.5, 0.5, 0.1, 20.0).shape == (10,)
    assert required_fp(scn, s, 0.5, 0.1).shape == (2, 3)


@pytest.mark.slow
def test_rest_upright_cone_active_at_half_weight_over_mu(scn):
    up = _upright(scn, com_offset=jnp.array([0.03, 0.0]))
    mu = float(up.mu_star)
    fp_star = float(up.mass) * GRAVITY / (2 * mu)
    req = float(required_fp(up, 0.4, 0.0, 0.0, eps=EPS))
    assert fp_star <= req <= fp_star + EPS / mu
    g = no_slip(up, 0.4, 0.0, 0.0, req, eps=EPS)
    np.testing.assert_allclose(g[IDX["cone_left"]], 0.0, atol=1e-12)
    np.testing.assert_allclose(g[IDX["cone_right"]], 0.0, atol=1e-12)
    assert np.all(np.asarray(g[:8]) <= 1e-12)
    # the exact cone (eps = 0) is active exactly at m g / (2 mu*)
    g0 = no_slip(up, 0.4, 0.0, 0.0, fp_star, eps=0.0)
    np.testing.assert_allclose(g0[IDX["cone_left"]], 0.0, atol=1e-12)
    assert float(no_slip(up, 0.4, 0.0, 0.0, 0.99 * fp_star, eps=0.0)[IDX["cone_left"]]) > 0.1
    # the bundled 6D scenarios start upright at rest
    np.testing.assert_allclose(required_fp(scn, 0.0, 0.0, 0.0, eps=0.0), fp_star, rtol=1e-12)


def test_rest_upright_torsion_from_lateral_com_offset(scn):
    # e_y != 0: the weight's lever arm about z_l gives |t_N| = |e_y| m g / 2 on each pad
    ey = 0.04
    up = _upright(scn, com_offset=jnp.array([0.01, ey]))
    mg2 = float(up.mass) * GRAVITY / 2
    c = float(up.torsion_coeff)
    rep = contact_report(up, 0.5, 0.0, 0.0, 30.0)
    np.testing.assert_allclose(rep["t_N_over_c_left"] * c, ey * mg2, rtol=1e-12)
    np.testing.assert_allclose(rep["t_N_over_c_right"] * c, ey * mg2, rtol=1e-12)
    want = max(mg2 / float(up.mu_star), ey * mg2 / c)
    assert ey * mg2 / c > mg2 / float(up.mu_star)  # torsion binds here
    np.testing.assert_allclose(required_fp(up, 0.5, 0.0, 0.0, eps=0.0), want, rtol=1e-12)


@pytest.mark.slow
def test_rows_affine_in_fp_and_required_fp(scn):
    rng = np.random.default_rng(0)
    s, sd, sdd = (jnp.asarray(rng.uniform(lo, hi, 20)) for lo, hi in ((0, 1), (-1, 1.5), (-4, 4)))
    g0 = no_slip(scn, s, sd, sdd, 0.0, eps=EPS)
    for fp in (3.0, 17.5, 60.0):
        g = no_slip(scn, s, sd, sdd, fp, eps=EPS)
        np.testing.assert_allclose(g[:, :8], g0[:, :8] - fp, atol=1e-11)
        np.testing.assert_allclose(g[:, 8], scn.fp_min - fp, atol=1e-12)
        np.testing.assert_allclose(g[:, 9], fp - scn.fp_max, atol=1e-12)
    # f_T and t_N do not depend on f_p (autodiff)
    def tang(fp):
        cw = grasp.contact_wrenches(scn, object_motion(scn, s, sd, sdd), fp)
        return jnp.concatenate([cw.f_l_local[..., :2], cw.f_r_local[..., :2],
                                cw.t_l_local[..., 2:], cw.t_r_local[..., 2:]], -1)
    np.testing.assert_allclose(jax.jit(jax.jacfwd(tang))(jnp.full(20, 10.0)), 0.0, atol=1e-14)
    # required f_p makes the worst row exactly active
    req = required_fp(scn, s, sd, sdd, eps=EPS)
    g = no_slip(scn, s, sd, sdd, req, eps=EPS)
    np.testing.assert_allclose(g[:, :8].max(-1), 0.0, atol=1e-11)
    assert np.all(np.asarray(no_slip(scn, s, sd, sdd, req - 1e-6, eps=EPS)[:, :8].max(-1)) > 0)


@pytest.mark.slow
def test_report_matches_rows(scn):
    rng = np.random.default_rng(1)
    s, sd, sdd = (jnp.asarray(rng.uniform(lo, hi, 10)) for lo, hi in ((0, 1), (0, 1), (-2, 2)))
    fp = 25.0
    rep = contact_report(scn, s, sd, sdd, fp)
    g = no_slip(scn, s, sd, sdd, fp, eps=0.0)
    np.testing.assert_allclose(g[:, IDX["cone_left"]], rep["f_T_over_mu_left"] - rep["f_N_left"], atol=1e-12)
    np.testing.assert_allclose(g[:, IDX["cone_right"]], rep["f_T_over_mu_right"] - rep["f_N_right"], atol=1e-12)
    tl = np.maximum(g[:, IDX["torsion_left_pos"]], g[:, IDX["torsion_left_neg"]])
    np.testing.assert_allclose(tl, rep["t_N_over_c_left"] - rep["f_N_left"], atol=1e-12)


@pytest.mark.slow
def test_gradients_finite_at_zero_tangential_force(scn):
    # x_b = z_0 (theta_y = -pi/2) at rest: f_b is along z_l and f_T = 0 on both pads
    lying = scn.replace(euler_xyz=jnp.tile(jnp.array([0.0, -jnp.pi / 2, 0.0]), (scn.n_ctrl, 1)),
                        com_offset=jnp.array([0.0, 0.0]))
    cw = jax.jit(lambda c: grasp.contact_wrenches(c, object_motion(c, 0.3, 0.0, 0.0), 5.0))(lying)
    assert float(jnp.abs(cw.f_l_local[:2]).max()) < 1e-12
    fn = lambda e: (lambda x: friction.no_slip_constraints(lying, x[0], x[1], x[2], x[3], eps=e)[2:4].sum())  # noqa: E731
    x0 = jnp.array([0.3, 0.0, 0.0, 5.0])
    for e in (EPS, 0.0):
        gr = jax.jit(jax.grad(fn(e)))(x0)
        assert np.all(np.isfinite(gr)), (e, gr)
    # exactly zero tangential force through the wrench entry point
    z = jnp.zeros(3)
    f = jnp.array([0.0, 0.0, 4.0])
    def cone(ft):
        cwz = grasp.ContactWrenches(z, z, z, z, f.at[:2].set(ft), z, -f.at[:2].set(ft), z)
        return friction.no_slip_from_wrenches(scn, cwz, 4.0, eps=0.0)[2]
    assert np.all(np.isfinite(jax.jit(jax.grad(cone))(jnp.zeros(2))))
    # the naive norm would give NaN there (the check above is not vacuous)
    assert np.isnan(jax.grad(lambda v: jnp.sqrt(jnp.sum(v**2)))(jnp.zeros(2))).any()


@pytest.mark.slow
def test_grad_wrt_motion_law_and_fp_vs_finite_differences(scn):
    rng = np.random.default_rng(2)
    w = jnp.asarray(rng.normal(size=10))
    f = jax.jit(lambda x: jnp.dot(w, friction.no_slip_constraints(scn, x[0], x[1], x[2], x[3])))
    for x in (jnp.array([0.37, 0.8, -1.3, 22.0]), jnp.array([0.71, 0.4, 2.1, 11.0])):
        g = jax.jit(jax.grad(f))(x)
        h = 1e-6
        fd = jnp.array([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in jnp.eye(4)])
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6)


@pytest.mark.slow
def test_grad_wrt_scenario_fields_vs_finite_differences(scn):
    w = jnp.asarray(np.random.default_rng(3).normal(size=10))

    @jax.jit
    def f(mu, mass, com):
        c = scn.replace(mu=mu, mass=mass, com_offset=com)
        return jnp.dot(w, friction.no_slip_constraints(c, 0.43, 0.9, 1.7, 21.0))

    p = (scn.mu, scn.mass, scn.com_offset + jnp.array([0.0, 0.01]))
    g = jax.jit(jax.grad(f, argnums=(0, 1, 2)))(*p)
    h = 1e-6
    np.testing.assert_allclose(g[0], (f(p[0] + h, *p[1:]) - f(p[0] - h, *p[1:])) / (2 * h), rtol=1e-6)
    np.testing.assert_allclose(g[1], (f(p[0], p[1] + h, p[2]) - f(p[0], p[1] - h, p[2])) / (2 * h), rtol=1e-6)
    for k in range(2):
        e = jnp.zeros(2).at[k].set(h)
        fd = (f(p[0], p[1], p[2] + e) - f(p[0], p[1], p[2] - e)) / (2 * h)
        np.testing.assert_allclose(g[2][k], fd, rtol=1e-6, atol=1e-8)
    assert abs(float(g[0])) > 1e-3 and abs(float(g[1])) > 1e-3  # the fields matter


@pytest.mark.slow
def test_vmap_over_scenario_batch_and_no_retrace(scn):
    mus = jnp.array([0.3, 0.5, 0.8])
    batch = jax.vmap(lambda m: scn.replace(mu=m))(mus)
    s = jnp.linspace(0, 1, 7)
    got = jax.jit(jax.vmap(lambda c: friction.no_slip_constraints(c, s, 0.6, 0.3, 20.0)))(batch)
    assert got.shape == (3, 7, 10)
    for k, m in enumerate(mus):
        np.testing.assert_allclose(got[k], no_slip(scn.replace(mu=m), s, 0.6, 0.3, 20.0), atol=1e-12)
    req = jax.jit(jax.vmap(lambda c: friction.required_fp(c, 0.0, 0.0, 0.0, eps=0.0)))(batch)
    np.testing.assert_allclose(req * mus, req[0] * mus[0], rtol=1e-12)  # ~ 1/mu at rest

    # in_axes over the Scenario pytree: only mu batched, every other field shared
    spec = dataclasses.replace(jax.tree_util.tree_map(lambda _: None, scn), mu=0)
    got2 = jax.jit(jax.vmap(lambda c: friction.no_slip_constraints(c, s, 0.6, 0.3, 20.0),
                            in_axes=(spec,)))(scn.replace(mu=mus))
    np.testing.assert_allclose(got2, got, atol=1e-12)

    traces = []

    @jax.jit
    def counted(c, s):
        traces.append(1)  # Python side effect: runs once per trace
        return friction.no_slip_constraints(c, s, 0.6, 0.3, 20.0)

    a = counted(scn, s)
    b = counted(scn.replace(mu=0.7), s)
    c = counted(scn.replace(mass=3.3, mu=0.2), s + 0.01)
    assert len(traces) == 1
    assert not np.allclose(a, b) and not np.allclose(b, c)
