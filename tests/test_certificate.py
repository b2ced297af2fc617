"""Static certificate (jaxgrasp.model.certificate) and solve limits (jaxgrasp.ocp.limits): the
certificate against the CasADi model's own rows and the closed form m g / (2 mu*), its mu
threshold exact, and the same answer as the planner's traced check."""

from __future__ import annotations

import math

import numpy as np
import pytest

import jaxgrasp  # noqa: F401  (float64)
from jaxgrasp import reference as cr
from jaxgrasp.ocp import problem
from jaxgrasp.model.certificate import static_certificate
from jaxgrasp.ocp.limits import DEFAULT_LIMITS, SolveLimits
from jaxgrasp.model.scenario import GRAVITY, bundled_path, load_scenario
from jaxgrasp.nlp import SolverConfig


@pytest.fixture(scope="module")
def s3d1():
    return load_scenario(bundled_path("3D1"))


def test_low_mu_is_certified_with_its_reason(s3d1):
    c = static_certificate(s3d1.replace(mu=0.05))
    assert c.infeasible
    assert c.s in (0.0, 1.0) and c.pad in ("left", "right") and c.row.startswith("cone")
    # upright at rest each pad carries m g / 2 tangentially: f_p >= sqrt((m g/2)^2 + eps^2) / mu*
    m, eps = float(s3d1.mass), 1e-3
    want = math.hypot(m * GRAVITY / 2, eps) / (0.9 * 0.05)
    assert c.required_fp == pytest.approx(want, rel=1e-9)
    assert c.mu_needed == pytest.approx(math.hypot(m * GRAVITY / 2, eps) / (0.9 * 50.0), rel=1e-9)
    for word in ("s = 0", "left pad", "fp_max = 50", f"mu >= {c.mu_needed:.4g}"):
        assert word in c.reason
    assert not static_certificate(s3d1).infeasible


def test_required_fp_matches_the_casadi_rows(s3d1):
    """The CasADi model's own no-slip rows (no shared code) at rest at both ends."""
    for mu in (0.05, 0.3, 0.53):
        scn = s3d1.replace(mu=mu)
        rows = cr.casadi_model_functions(scn)["no_slip"]
        ends = [float(np.max(np.asarray(rows(s, 0.0, 0.0, 0.0)))) for s in (0.0, 1.0)]
        c = static_certificate(scn)
        assert c.required_fp == pytest.approx(max(ends), rel=1e-9, abs=1e-9)
        assert c.s == float(np.argmax(ends))


@pytest.mark.parametrize("name", ["3D1", "6D2"])
def test_mu_needed_is_the_threshold(name):
    scn = load_scenario(bundled_path(name))
    need = static_certificate(scn.replace(mu=0.05)).mu_needed
    assert 0.05 < need < float(scn.mu)
    assert static_certificate(scn.replace(mu=need * (1 - 1e-7))).infeasible
    assert not static_certificate(scn.replace(mu=need * (1 + 1e-7))).infeasible


def test_agrees_with_the_planners_traced_check(s3d1):
    for mu in np.linspace(0.02, 0.6, 13):
        scn = s3d1.replace(mu=float(mu))
        assert static_certificate(scn).infeasible == bool(problem.static_infeasible(scn))
    heavy = s3d1.replace(mass=40.0)
    assert static_certificate(heavy).infeasible == bool(problem.static_infeasible(heavy)) is True


def test_a_low_fp_max_needs_more_friction(s3d1):
    c = static_certificate(s3d1.replace(fp_max=6.0, fp_min=1.0))
    assert c.infeasible and math.isfinite(c.mu_needed) and c.mu_needed > float(s3d1.mu)


def test_limits_defaults_match_the_solvers():
    cfg = SolverConfig()
    assert (DEFAULT_LIMITS.max_outer, DEFAULT_LIMITS.max_inner) == (cfg.max_outer, cfg.max_inner)
    got = SolveLimits(max_outer=7, max_inner=9).solver_config()
    assert (got.max_outer, got.max_inner) == (7, 9)
    opts = SolveLimits(max_iterations=5, time_limit_s=2.5).ipopt_options()
    assert opts == {"ipopt.max_iter": 5, "ipopt.max_cpu_time": 2.5, "ipopt.max_wall_time": 2.5}
    for bad in (dict(max_iterations=0), dict(time_limit_s=float("inf")), dict(max_inner=1.5),
                dict(time_limit_s=-1.0), dict(max_outer=True)):
        with pytest.raises(ValueError, match="SolveLimits"):
            SolveLimits(**bad)
