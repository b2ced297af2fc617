"""Cross-check of the implicit derivatives of the optimum against IPOPT: central finite
differences of the CasADi reference's re-solves (one build, warm-started from the base solution,
tight tolerance) against the JAX solver's implicit derivatives, reduced form, small N."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from jaxgrasp.planning import sensitivity

from jaxgrasp.planning import sensitivity_report
from jaxgrasp.planning.planner import timed_solve
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.nlp import SolverConfig

from conftest import resolved

pytestmark = pytest.mark.slow

pytest.importorskip("casadi")
cr = pytest.importorskip("jaxgrasp.reference")

N = 20
SCENARIO = "6D1"
"""At N = 20, nodes only, both back ends reach the same local optimum of 6D1 in both variants (3D1,
3D2 and 6D2 const reach different ones there: t_e* 1-3 % apart, so their derivatives differ)."""
OPTS = OCPOptions(variant="const", N=N, constraint_points=1)
TIGHT = SolverConfig(tol_primal=1e-10, tol_dual=1e-8, tol_compl=1e-10, max_outer=200)
IPOPT_TIGHT = 1e-11
"""IPOPT tolerance of the re-solves: the differences divide their error by the step."""


@pytest.fixture(scope="module", params=["const", "vary"])
def case(request):
    scn = resolved(SCENARIO)
    opts = dataclasses.replace(OPTS, variant=request.param)
    sol, _, _ = timed_solve(scn, opts, TIGHT)
    assert sol.converged, sol.message
    vals, grads, _, _ = jax.device_get(sensitivity_report.gradients_at(sol))
    built = cr.build_casadi_ocp(scn, opts.variant, "reduced", N, 1)
    ref = cr.solve_casadi(scn, opts.variant, "reduced", N, 1, built=built, tol=IPOPT_TIGHT)
    assert ref.status == "converged", ref.message
    return scn, opts, sol, grads, built, ref


def _ipopt_central(case, field: str, fig: str, rel: float) -> float:
    scn, opts, _, _, built, ref = case
    x0 = float(getattr(scn, field))
    h = rel * abs(x0)
    out = []
    for sgn in (1.0, -1.0):
        r = cr.solve_casadi(scn.replace(**{field: x0 + sgn * h}), opts.variant, "reduced", N, 1, built=built,
                            tol=IPOPT_TIGHT, warm_start=ref)
        assert r.status == "converged", (field, sgn, r.message)
        out.append(getattr(r, fig))
    return (out[0] - out[1]) / (2 * h)


def test_same_optimum(case):
    """The two back ends solve the same discretised problem: the derivative is of one function."""
    _, _, sol, _, _, ref = case
    assert abs(float(sol.t_e) - ref.t_e) <= 1e-7 * ref.t_e, (float(sol.t_e), ref.t_e)
    assert abs(float(sol.objective) - ref.objective) <= 1e-7 * ref.objective


@pytest.mark.parametrize("field,fig", [("mu", "t_e"), ("mu", "objective"), ("mass", "objective")])
def test_implicit_against_ipopt_differences(case, field, fig):
    """Relative agreement <= 1e-3 (the issue's bound) with IPOPT's central differences; a zero
    derivative (t_e* of const where the joint speeds and jerk alone set it) must be zero on both."""
    scn, opts, _, grads, _, _ = case
    i = sensitivity_report.FIGURES.index(fig)
    ift = float(np.asarray(grads[field])[i])
    fd = _ipopt_central(case, field, fig, 1e-4)
    print(f"{opts.variant} d{fig}/d{field}: implicit {ift:.10g}, IPOPT central differences {fd:.10g}")
    assert np.isfinite(ift) and np.isfinite(fd)
    scale = abs(getattr(case[5], fig)) / abs(float(getattr(scn, field)))  # figure per unit field
    assert abs(ift - fd) <= 1e-3 * abs(fd) + 1e-6 * scale, (ift, fd)
