"""The solver's chain-rule derivatives of the composite point rows (point_map -> point_fn,
with the q'(s) feature through its Taylor polynomial) against plain derivatives of the same
rows folded into the node function."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.model import arms
from jaxgrasp.ocp import problem
from jaxgrasp.nlp import Multipliers, stages
from jaxgrasp.model.scenario import bundled_path, load_scenario


@pytest.mark.slow
@pytest.mark.parametrize("M", [2])
def test_point_derivatives_match_generic(M):
    N = 2
    scn = arms.resolve_ik(load_scenario(bundled_path("3D1")))
    opts = problem.OCPOptions(N=N, constraint_points=M)
    nlp = problem.build_nlp(opts)
    assert nlp.point_feature is not None
    generic = dataclasses.replace(
        nlp, node_fn=lambda w, p, d, prm: stages.node_full(nlp, w, p, d, prm),
        point_map=None, point_fn=None, point_feature=None, n_points=0, m_pt=0)
    w0, p0, prm = problem.initial_guess(scn, opts)
    rng = np.random.default_rng(3)
    w = w0 + 0.05 * jnp.asarray(rng.normal(size=w0.shape))
    p = p0 + 0.1
    data = jnp.arange(N + 1)
    mult = Multipliers.zeros(nlp)
    # positive inequality multipliers on every row, so every curvature weight is active
    mult = dataclasses.replace(mult, node_in=jnp.asarray(rng.uniform(0.5, 2.0, size=mult.node_in.shape)))
    rho = 3.0

    def run(which):
        return jax.jit(lambda w_, p_: stages.derivatives(which, w_, p_, data, prm, mult, rho))(w, p)

    a, b = run(nlp)[0].node, run(generic)[0].node
    ga, Ha, Ja, ca = a.grad, a.hess, a.jac_in, a.ineq
    gb, Hb, Jb, cb = b.grad, b.hess, b.jac_in, b.ineq
    np.testing.assert_allclose(ca, cb, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Ja, Jb, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(Jb))))
    np.testing.assert_allclose(ga, gb, rtol=1e-9, atol=1e-12)
    scale = float(jnp.max(jnp.abs(Hb)))
    assert scale > 0
    np.testing.assert_allclose(Ha, Hb, rtol=1e-7, atol=1e-9 * scale)
