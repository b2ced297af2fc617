"""The quintic Hermite tables (jaxgrasp.model.hermite) and the planner's tabulated point features."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.model import arms, friction, hermite
from jaxgrasp.ocp import problem
from jaxgrasp.model.scenario import bundled_path, load_scenario


def _f(s):
    return jnp.stack([1 + 2 * s - 3 * s**2 + s**5, jnp.sin(3 * s), jnp.exp(s)])


def test_jet2_against_analytic_derivatives():
    s = 0.37
    j = np.asarray(hermite.jet2(_f, s))
    ref = np.array([[1 + 2 * s - 3 * s**2 + s**5, np.sin(3 * s), np.exp(s)],
                    [2 - 6 * s + 5 * s**4, 3 * np.cos(3 * s), np.exp(s)],
                    [-6 + 20 * s**3, -9 * np.sin(3 * s), np.exp(s)]])
    np.testing.assert_allclose(j, ref, rtol=1e-13, atol=1e-13)


@pytest.mark.slow
def test_interpolant_exact_for_quintic_and_converges_at_sixth_order():
    s = jnp.linspace(0.0, 1.0, 997)
    errs = []
    for K in (8, 16):
        T = hermite.tabulate(_f, K)
        assert T.shape == (K, 6, 3)
        v = jax.vmap(lambda x: hermite.evaluate(T, x))(s)
        e = np.abs(np.asarray(v - jax.vmap(_f)(s))).max(0)
        errs.append(e)
        assert e[0] <= 1e-13                          # degree 5: reproduced exactly
        # it matches f, f', f'' at its sample points
        pts = (jnp.arange(K) + 0.9) / K
        jk = jax.vmap(lambda x: hermite.jet2(lambda y: hermite.evaluate(T, y), x))(pts)
        np.testing.assert_allclose(jk, jax.vmap(lambda x: hermite.jet2(_f, x))(pts), rtol=1e-9, atol=1e-11)
    # halving h divides the error of the smooth rows by ~2^6 = 64
    assert errs[0][1] / errs[1][1] > 40 and errs[0][2] / errs[1][2] > 40
    # and the bound 5.7e-6 max|f^(6)| h^6 holds (f = sin 3s: |f^(6)| <= 729)
    assert errs[0][1] <= 5.7e-6 * 729 * (1 / 8) ** 6


@pytest.mark.slow
def test_interpolant_of_a_spline_refining_its_spans():
    """A function smooth on each span but with a jump in its 4th derivative at the span
    ends (like a degree-4 B-spline) is reproduced to the same order when pieces refine the
    spans: the samples lie inside the pieces."""
    def g(s):
        return jnp.stack([jnp.where(s < 0.5, s**4, 0.0), jnp.sin(3 * s)])
    T = hermite.tabulate(g, 16)
    s = jnp.linspace(0.0, 1.0, 999)
    v = jax.vmap(lambda x: hermite.evaluate(T, x))(s)
    assert np.abs(np.asarray(v - jax.vmap(g)(s))).max() <= 5.7e-6 * 729 * (1 / 16) ** 6
    a = hermite.evaluate(T, 0.25 - 1e-13)
    b = hermite.evaluate(T, 0.25 + 1e-13)
    np.testing.assert_allclose(a, b, atol=1e-9)


@pytest.mark.slow
def test_table_from_span_values_equals_the_jet_table():
    """tabulate_spans (values at Chebyshev points of each span) against tabulate (exact jets)
    for a function analytic on each of its two spans and only C^2 across them."""
    def g(s):
        return jnp.stack([jnp.sin(3.0 * s) + jnp.abs(s - 0.5) ** 3, jnp.exp(s) * jnp.maximum(s - 0.5, 0.0) ** 3])

    ref = hermite.tabulate(g, 16)
    tab = hermite.tabulate_spans(g, spans=2, per_span=8, order=32, rows=20)
    assert tab.shape == (20, 6, 2) and not np.any(np.asarray(tab[16:]))
    np.testing.assert_allclose(tab[:16], ref, atol=1e-12)
    s = jnp.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(jax.vmap(lambda x: hermite.evaluate(tab, x, 16))(s), jax.vmap(g)(s), atol=1e-7)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["3D1", "3D2"])  # the largest errors of the bundled paths (see OCPOptions)
def test_tabulated_point_features_match_the_exact_ik(name):
    """The planner's default table against the closed-form IK and path geometry, values and
    the two derivatives the solver's Taylor polynomial uses, at random s in [0, 1]."""
    scn = arms.resolve_ik(load_scenario(bundled_path(name)))
    opts = problem.OCPOptions()
    T, pieces = problem.feature_table(scn, opts)
    spans = scn.position.shape[0] - scn.degree
    K = int(pieces)
    assert K % spans == 0 and opts.feature_pieces - spans < K <= opts.feature_pieces
    assert T.shape[0] == opts.feature_pieces and not np.any(np.asarray(T[K:]))   # zero padding
    s = jnp.asarray(np.random.default_rng(0).uniform(0.0, 1.0, 200))
    exact = jax.vmap(lambda x: hermite.jet2(lambda y: problem.point_features(scn, y), x))(s)
    tab = jax.vmap(lambda x: hermite.jet2(lambda y: hermite.evaluate(T, y, pieces), x))(s)
    scale = np.abs(np.asarray(exact)).max(axis=(0, 2))            # per derivative order
    err = np.abs(np.asarray(tab - exact)).max(axis=(0, 2))
    assert err[0] <= 1e-9 * scale[0], (err, scale)
    assert err[1] <= 3e-7 * scale[1], (err, scale)
    assert err[2] <= 3e-5 * scale[2], (err, scale)


@pytest.mark.slow
def test_point_rows_from_features_equal_the_model_functions():
    """point_fn fed with the exact features gives friction.no_slip_constraints and
    arms.joint_speeds_path (the functions the verifier and CasADi cross-check use)."""
    scn = arms.resolve_ik(load_scenario(bundled_path("6D2")))
    opts = problem.OCPOptions(N=4, constraint_points=2, feature_pieces=0)
    nlp = problem.build_nlp(opts)
    prm = problem.Params(scn=scn, scales=problem.make_scales(scn, opts, jnp.asarray(5.0)))
    rng = np.random.default_rng(5)
    z = jnp.asarray(np.stack([rng.uniform(0, 1, 5), rng.uniform(20, 60, 5), rng.uniform(0, 0.6, 5),
                              rng.uniform(-1, 1, 5)], -1))

    @jax.jit
    def both(z):
        rows = jax.vmap(lambda zj: nlp.point_fn(zj, problem.point_features(scn, zj[0]), 0, prm))(z)
        def ref(zj):
            s, fp, sd, sdd = zj[0], zj[1], zj[2], zj[3]
            ns = friction.no_slip_constraints(scn, s, sd, sdd, fp, eps=opts.eps) / prm.scales.F
            js = problem._joint_speed_ineq(scn, arms.joint_speeds_path(scn, s, sd))
            return jnp.concatenate([ns, js])

        return rows, jax.vmap(ref)(z)

    rows, ref = both(z)
    np.testing.assert_allclose(rows, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_feature_table_setup_memory_per_problem_stays_small():
    """Building the table for a vmapped batch must not hold every IK jet at once (it did:
    ~13 MB per problem, 54 GB at 4,096 problems, an out-of-memory at that batch on a CPU)."""
    scn = arms.resolve_ik(load_scenario(bundled_path("3D1")))
    opts = problem.OCPOptions(N=4, constraint_points=1)
    B = 4
    scns = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + jnp.shape(x)), scn)
    c = jax.jit(jax.vmap(lambda sc: problem.feature_table(sc, opts))).lower(scns).compile()
    per_problem = c.memory_analysis().temp_size_in_bytes / B
    assert per_problem < 3e6, per_problem
