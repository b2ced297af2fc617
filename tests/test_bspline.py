"""B-splines (eq. 18) against scipy.interpolate.BSpline, plus structural properties."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import BSpline

from jaxgrasp.model import bspline

# jitted once per (shape, degree): much faster than op-by-op dispatch on this CPU
evaluate = jax.jit(bspline.evaluate, static_argnums=(2, 3))
basis = jax.jit(bspline.basis, static_argnums=(1, 2, 3))

CASES = [(d, n) for d in (3, 4, 5, 6) for n in (d + 1, d + 2, d + 5, 12)]


def test_clamped_knots_layout():
    t = bspline.clamped_knots(8, 4)
    np.testing.assert_allclose(t, [0, 0, 0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 1, 1, 1])
    t = bspline.clamped_knots(4, 3)  # Bezier: no interior knot
    np.testing.assert_allclose(t, [0, 0, 0, 0, 1, 1, 1, 1])
    with pytest.raises(ValueError):
        bspline.clamped_knots(4, 4)


@pytest.mark.parametrize("degree,n", CASES)
def test_matches_scipy_values_and_derivatives(degree, n):
    rng = np.random.default_rng(degree * 100 + n)
    ctrl = rng.normal(size=(n, 3))
    t = bspline.clamped_knots(n, degree)
    ref = BSpline(t, ctrl, degree)
    # grid with the knots themselves, both ends, and random points
    s = np.unique(np.concatenate([np.linspace(0, 1, 57), t, rng.uniform(0, 1, 40)]))
    got = np.asarray(evaluate(ctrl, s, degree, nderiv=3))
    for k in range(4):
        want = ref(s, nu=k)
        scale = max(1.0, np.abs(want).max())
        # at interior knots derivative d (and above) jumps: skip those points for k = d
        mask = np.ones(s.size, bool)
        if k >= degree:
            mask &= ~np.isin(s, t[degree + 1 : n])
        np.testing.assert_allclose(got[mask, k], want[mask], rtol=0, atol=1e-12 * scale,
                                   err_msg=f"derivative {k}")


@pytest.mark.parametrize("degree,n", CASES)
def test_partition_of_unity_and_end_interpolation(degree, n):
    s = jnp.linspace(0.0, 1.0, 101)
    B = basis(s, n, degree, nderiv=3)
    np.testing.assert_allclose(B[:, 0].sum(-1), 1.0, atol=1e-13)
    np.testing.assert_allclose(B[:, 1:].sum(-1), 0.0, atol=1e-9 * n**degree)
    assert float(B[:, 0].min()) >= -1e-15
    ctrl = np.random.default_rng(n).normal(size=(n, 2))
    ends = evaluate(ctrl, jnp.array([0.0, 1.0]), degree, nderiv=0)[:, 0]
    np.testing.assert_allclose(ends[0], ctrl[0], atol=1e-14)
    np.testing.assert_allclose(ends[1], ctrl[-1], atol=1e-14)


def test_higher_derivatives_vanish_above_degree():
    B = basis(jnp.linspace(0, 1, 7), 6, 3, nderiv=5)
    assert B.shape == (7, 6, 6)
    np.testing.assert_array_equal(B[:, 4:], 0.0)


def test_extrapolation_is_smooth_at_the_ends():
    # outside [0, 1] the end polynomial pieces continue: value and slope are continuous
    ctrl = np.random.default_rng(3).normal(size=(8, 1))
    for s0 in (0.0, 1.0):
        h = 1e-7
        v = evaluate(ctrl, jnp.array([s0 - h, s0, s0 + h]), 4, nderiv=1)
        np.testing.assert_allclose(v[0, 0], v[1, 0] - h * v[1, 1], atol=1e-11)
        np.testing.assert_allclose(v[2, 0], v[1, 0] + h * v[1, 1], atol=1e-11)


@pytest.mark.slow
def test_derivative_wrt_ctrl_and_s_vs_finite_differences():
    degree, n = 4, 9
    rng = np.random.default_rng(0)
    ctrl = jnp.asarray(rng.normal(size=(n, 3)))
    s = jnp.asarray(rng.uniform(0, 1, 13))
    w = jnp.asarray(rng.normal(size=(13, 4, 3)))

    def f(c, s):
        return jnp.sum(w * evaluate(c, s, degree, nderiv=3))

    gc, gs = jax.grad(f, argnums=(0, 1))(ctrl, s)
    h = 1e-6
    dc = jnp.asarray(rng.normal(size=(n, 3)))
    fd = (f(ctrl + h * dc, s) - f(ctrl - h * dc, s)) / (2 * h)
    np.testing.assert_allclose(jnp.sum(gc * dc), fd, rtol=1e-8)
    # d/ds of derivative k is derivative k+1 (checked through the gradient)
    ds = jnp.asarray(rng.normal(size=13))
    fd = (f(ctrl, s + h * ds) - f(ctrl, s - h * ds)) / (2 * h)
    np.testing.assert_allclose(jnp.sum(gs * ds), fd, rtol=1e-6)


@pytest.mark.slow
def test_jit_vmap_and_batch_shapes():
    degree, n = 5, 10
    ctrl = jnp.asarray(np.random.default_rng(1).normal(size=(n, 3)))
    s = jnp.linspace(0, 1, 24).reshape(4, 6)
    direct = bspline.evaluate(ctrl, s, degree)
    assert direct.shape == (4, 6, 4, 3)
    jitted = jax.jit(lambda s: evaluate(ctrl, s, degree))(s)
    vm = jax.vmap(jax.vmap(lambda x: evaluate(ctrl, x, degree)))(s)
    np.testing.assert_allclose(jitted, direct, atol=1e-14)
    np.testing.assert_allclose(vm, direct, atol=1e-14)
    # scalar s
    assert evaluate(ctrl, 0.5, degree).shape == (4, 3)
    assert basis(0.5, n, degree).shape == (4, n)
