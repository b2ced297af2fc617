"""Implicit derivatives of the optimum on 6D2 (a 6D path, orientation varying), both
variants, reduced form at N = 20: against central finite differences of tight re-solves
(dt_e*/dmu, dJ*/dmass, dJ*/dcom_offset.0, dt_e*/d(one position and one Euler-angle control
point)) and against the envelope theorem."""

from __future__ import annotations

import pytest

from jaxgrasp.planning import sensitivity

from jaxgrasp.planning import sensitivity_report

from conftest import resolved
from sens_fd import OPTS, OPTS_VARY, base_point, check_central, implicit_grad

pytestmark = pytest.mark.slow

CP = "path.position.3.1"
"""y of an interior control point of 6D2 (eight control points)."""
CP_EULER = "path.euler_xyz.4.2"
"""The z Euler angle of another interior control point."""


@pytest.fixture(scope="module")
def bases():
    return {"const": base_point(resolved("6D2"), OPTS), "vary": base_point(resolved("6D2"), OPTS_VARY)}


@pytest.mark.parametrize("variant,fig,name,rel", [
    (v, fig, name, 1e-4) for v in ("const", "vary")
    for fig, name in (("t_e", "mu"), ("objective", "mass"), ("objective", "com_offset.0"), ("t_e", CP),
                      ("t_e", CP_EULER))])
def test_against_finite_differences(bases, variant, fig, name, rel):
    """Relative agreement <= 1e-3 where the active set does not change in the step."""
    check_central(bases[variant], fig, name, rel, f"6D2 {variant}")


@pytest.mark.parametrize("variant", ["const", "vary"])
def test_base_point_is_ipopts_optimum(bases, variant):
    """The tight solve the derivatives are taken at is IPOPT's optimum (6D2 const has another local
    one, 1.7e-4 worse, that the solver reached through PHR without the floor drop:
    benchmarks/results/floor_drop_default.md)."""
    casadi_ref = pytest.importorskip("jaxgrasp.reference")
    sol = bases[variant][1]
    ref = casadi_ref.solve_casadi(bases[variant][0], variant, "reduced", 20, 1)
    assert ref.status == "converged"
    assert float(sol.objective) == pytest.approx(float(ref.objective), rel=1e-7)
    assert float(sol.t_e) == pytest.approx(float(ref.t_e), rel=1e-6)
    assert bool(sol.pbm)


@pytest.mark.parametrize("variant", ["const", "vary"])
def test_envelope_theorem(bases, variant):
    """dJ*/dθ = ∂L/∂θ at (x*, λ*) against the implicit route, on a path whose orientation moves."""
    base = bases[variant]
    scn, _, _, _, env, _ = base
    for name in ("mu", "mass", "com_offset.1", "size.0", "pad_radius",
                 "fp_max", CP, CP_EULER):
        ift = implicit_grad(base, "objective", name)
        e = sensitivity_report.contract(env, name, scn)
        assert abs(ift - e) <= 1e-5 * max(abs(e), 1e-3), (variant, name, ift, e)
