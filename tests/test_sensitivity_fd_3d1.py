"""Implicit derivatives of the optimum against central finite differences of tight re-solves
on 3D1, both variants, reduced form at N = 20: dt_e*/dmu, dJ*/dmass,
dJ*/dcom_offset.0 and dt_e*/d(one control point)."""

from __future__ import annotations

import pytest

from conftest import resolved
from sens_fd import CP, OPTS, OPTS_VARY, base_point, check_central

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def bases():
    return {"const": base_point(resolved("3D1"), OPTS), "vary": base_point(resolved("3D1"), OPTS_VARY)}


# 3D1 const has neighbouring local optima in com_offset.0 (a step of -1e-4 m re-solves onto one,
# t_e* 4.836 s against 4.903 s) and in mu (+1e-4: t_e* 0.01 s lower); the polished KKT check refuses
# them (active set changed), so those steps are 1e-5. dt_e*/dmu is zero in 3D1 const: the joint
# speeds and jerk set t_e* there and friction only the one f_p.
@pytest.mark.parametrize("variant,fig,name,rel", [
    ("const", "t_e", "mu", 1e-5), ("const", "objective", "mass", 1e-4), ("const", "objective", "com_offset.0", 1e-5),
    ("const", "t_e", CP, 1e-4), ("vary", "t_e", "mu", 1e-4), ("vary", "objective", "mass", 1e-4),
    ("vary", "objective", "com_offset.0", 1e-5), ("vary", "t_e", CP, 1e-4)])
def test_against_finite_differences(bases, variant, fig, name, rel):
    """Relative agreement <= 1e-3 where the active set does not change in the step."""
    check_central(bases[variant], fig, name, rel, f"3D1 {variant}")
