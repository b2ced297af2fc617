"""The SOCP bound (jaxgrasp.bound) against independent references: the model's own no-slip
rows and joint speeds at its profile, the CasADi + IPOPT NLP (its optima must lie above the
bound), the static certificate and the sweep's NLP bisection for the minimal mu.

The NLP runs at small N (the CasADi reference takes a second there, one built NLP per path
and variant re-solved for every draw); its optimum is that of an N-interval transcription
with jerk limits, which the continuous, jerk-free bound must undercut on every case. The
scenarios are the session's resolved ones (conftest.resolved): no bound re-runs the IK
branch choice. The J bounds use a loose branch-and-bound tolerance: a valid lower bound at
any tolerance (jaxgrasp.bound.objective), and the checks are bounds, not values.
"""

from __future__ import annotations

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from conftest import resolved
from jaxgrasp import bound, reference as casadi_ref
from jaxgrasp.model import arms
from jaxgrasp.planning import planner, warm_start
from jaxgrasp.ocp import problem
from jaxgrasp.studies.sweep import run as sweep
from jaxgrasp.model.certificate import static_certificate
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import ScenarioError, bundled_path, load_scenario
from jaxgrasp.cli import bound as bound_cli

SCENARIOS = ("3D1", "3D2", "6D1", "6D2")
GRID = 200
"""Grid of the tests: coarse enough for seconds per bound, fine enough that its discretisation
error (~1e-3 relative, test_bound_converges) is far below the jerk gap (>10 %)."""
N_NLP, M_NLP = 20, 2
"""The NLP of the checks: 20 intervals, 2 constraint points each (the perturbed draws' since
the start; the jerk gap of 10-20 % dwarfs what the coarser grid relaxes)."""
J_RTOL = 0.05
"""Branch-and-bound tolerance of the J bounds (valid at any tolerance)."""


@pytest.fixture(scope="module")
def scenarios():
    return {name: resolved(name) for name in SCENARIOS}


@pytest.fixture(scope="module")
def built(scenarios):
    """One CasADi NLP per path and variant, re-solved by every test below."""
    return {(n, v): casadi_ref.build_casadi_ocp(scenarios[n], v, "reduced", N_NLP, M_NLP)
            for n in SCENARIOS for v in ("const", "vary")}


def _nlp(scn, variant, built):
    return casadi_ref.solve_casadi(scn, variant, "reduced", N_NLP, M_NLP, built=built)


@pytest.fixture(scope="module")
def grids(scenarios):
    return {name: bound.make_grid(scn, GRID) for name, scn in scenarios.items()}


@pytest.fixture(scope="module")
def bounds(scenarios, grids):
    return {(n, v): bound.bound(scenarios[n], v, grids[n], j_rtol=J_RTOL) for n in SCENARIOS for v in ("const", "vary")}


# ---------------------------------------------------------------------------------------
# The bound's own profile, checked in the model's rows
# ---------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["const", "vary"])
def test_profile_feasible_in_model_rows(scenarios, bounds, variant):
    """The SOCP's (b, a, f_p) meet the no-slip rows and the joint speeds of the independent
    CasADi model (casadi_ref, eps = 0: the exact cone), and its t_e is the exact time of
    its piecewise-linear b."""
    scn = scenarios["6D2"]
    res = bounds[("6D2", variant)]
    assert res.status == "optimal"
    fns = casadi_ref.casadi_model_functions(scn, eps=0.0)
    m = res.grid + 1
    b_pts = np.r_[0.0, 0.5 * (res.b[1:] + res.b[:-1]), 0.0]
    a_pts = np.r_[0.0, res.a, 0.0]
    rows = np.asarray(fns["no_slip"].map(m)(res.s_points, np.sqrt(b_pts), a_pts, res.f_p))
    assert rows.shape == (8, m)
    assert rows.max() < 1e-5 * float(scn.fp_max)
    assert (res.f_p >= float(scn.fp_min) - 1e-6).all() and (res.f_p <= float(scn.fp_max) + 1e-6).all()
    qd = np.asarray(fns["joint_velocities_ik"].map(res.grid)(res.s, np.sqrt(res.b)))
    ratio = np.abs(qd) / np.r_[scn.qdot_max, scn.qdot_max][:, None]
    assert ratio.max() < 1 + 1e-6
    assert ratio.max() > 0.999                      # a minimum-time profile rides a joint limit
    t_exact = np.sum(2 * np.diff(res.s) / (np.sqrt(res.b[1:]) + np.sqrt(res.b[:-1])))
    assert res.t_e == pytest.approx(t_exact, rel=2e-5)      # clarabel tolerance
    assert np.allclose(np.diff(res.b), 2 * np.diff(res.s) * res.a, atol=1e-9)


def test_bound_converges():
    """The t_e bound converges as the s-grid refines (second order: each halving of ds
    shrinks the change by about 4)."""
    scn = resolved("3D1")
    ts = [bound.bound(scn, "const", n, objective=False).t_e for n in (101, 201, 401, 801)]
    d = np.abs(np.diff(ts))
    rates = np.log2(d[:-1] / d[1:])
    assert (rates > 1.5).all(), (ts, rates)
    assert d[-1] < 1e-3 * ts[-1]


# ---------------------------------------------------------------------------------------
# Below the NLP
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def nlp(scenarios, built):
    """IPOPT optima of the eight campaign cases at N = 20 (2 constraint points per interval)."""
    return {key: _nlp(scenarios[key[0]], key[1], b) for key, b in built.items()}


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
@pytest.mark.parametrize("variant", ["const", "vary"])
def test_bound_below_nlp(bounds, nlp, name, variant):
    res, sol = bounds[(name, variant)], nlp[(name, variant)]
    assert sol.status == "converged"
    assert res.status == "optimal"
    assert 0.5 * sol.t_e < res.t_e < sol.t_e
    assert 0.5 * sol.objective < res.objective < sol.objective
    assert res.binding                               # something limits the motion


@pytest.mark.slow
def test_bound_below_nlp_perturbed(scenarios, built):
    """20 seeded draws (mass, mu, COM offset) over the four paths: a bound below every
    converged NLP optimum (N = 20), and an NLP that never converges where the bound is
    infeasible."""
    rng = np.random.default_rng(16)
    checked = 0
    for name in SCENARIOS:
        base = scenarios[name]
        for _ in range(5):
            scn = base.replace(mass=float(base.mass) * rng.uniform(0.7, 1.4), mu=rng.uniform(0.18, 0.8),
                               com_offset=np.asarray(base.com_offset) + rng.uniform(-0.03, 0.03, 2))
            res = bound.bound(scn, "const", 120, j_rtol=0.2)    # a valid bound at any tolerance
            sol = _nlp(scn, "const", built[(name, "const")])
            if res.status == "infeasible":
                assert sol.status != "converged"
                continue
            assert res.status == "optimal"
            if sol.status == "converged":
                assert res.t_e < sol.t_e and res.objective < sol.objective
                checked += 1
    assert checked >= 10


# ---------------------------------------------------------------------------------------
# Infeasibility and the minimal mu
# ---------------------------------------------------------------------------------------


def test_infeasible_at_mu_015(grids, scenarios):
    scn = scenarios["3D1"].replace(mu=0.15)
    res = bound.bound(scn, "const", grids["3D1"])
    assert res.status == "infeasible" and math.isinf(res.t_e)
    cert = res.certificate
    assert cert is not None and cert.valid
    assert cert.row.startswith(("cone", "torsion")) and cert.s in (0.0, 1.0)   # the box at rest at an end
    assert casadi_ref.solve_casadi(scn, "const", "reduced", 40, 4).status != "converged"


class _CasadiBackend:
    """The NLP feasibility test of the sweep's bisection (sweep.min_feasible_mu), IPOPT at N = 20."""

    def __init__(self, built):
        self.built = built

    def solve_many(self, scns, variant):
        return [(_nlp(s, variant, self.built).status,) for s in scns]


@pytest.mark.slow
def test_min_mu_matches_sweep(grids, scenarios, built):
    """3D1 const: the SOCP's minimal mu against the sweep's NLP bisection (to 2e-3), and
    never below the static certificate's mu for the ends at rest (exact cone)."""
    scn = scenarios["3D1"]
    mu_socp, _ = bound.min_mu(scn, grids["3D1"])
    assert mu_socp >= static_certificate(scn, eps=0.0).mu_needed - 1e-4
    mu_nlp = sweep.min_feasible_mu(_CasadiBackend(built[("3D1", "const")]), scn, "const", mu_socp - 2e-3,
                                   mu_socp + 2e-3, tol=5e-4)
    assert mu_nlp is not None and mu_nlp != mu_socp - 2e-3          # bracketed
    assert abs(mu_nlp - mu_socp) <= 2e-3


def test_zero_joint_speed_is_infeasible(grids, scenarios):
    scn = scenarios["3D1"]
    res = bound.bound(scn.replace(qdot_max=jnp.zeros(6)), "const", grids["3D1"])
    assert res.status == "infeasible" and "qdot_max is 0" in res.message and math.isinf(res.t_e)
    # one joint at zero speed that the path moves: the same
    res = bound.bound(scn.replace(qdot_max=jnp.asarray(scn.qdot_max).at[0].set(0.0)), "const", grids["3D1"])
    assert res.status == "infeasible" and "joint_" in res.message


def test_unreachable_path_is_a_clear_error(scenarios):
    scn = scenarios["3D1"]
    far = scn.replace(position=jnp.asarray(scn.position) + jnp.array([0.0, 0.0, 5.0]))
    with pytest.raises(ValueError, match="unreachable"):
        bound.make_grid(far, 50)


def test_grid_of_another_scenario_is_refused(grids, scenarios):
    """The pad-wrench coefficients depend on mass and COM offset (not on mu): a grid made for
    one mass must not serve another."""
    scn = scenarios["3D1"]
    bound.bound(scn.replace(mu=0.4), "const", grids["3D1"], objective=False)
    with pytest.raises(ValueError, match="mass"):
        bound.bound(scn.replace(mass=3.0), "const", grids["3D1"])


def test_bad_input(scenarios):
    with pytest.raises(ValueError, match="variant"):
        bound.bound(scenarios["3D1"], "both", 50)
    with pytest.raises(ValueError, match="grid"):
        bound.make_grid(scenarios["3D1"], 2)


def test_front_slope_matches_finite_difference(grids, scenarios, bounds):
    """The bound's time-squeeze front: decreasing in the cap, its dual slope equal to the
    central difference of its neighbours, its end at fp_max the t_e bound."""
    scn = scenarios["3D1"]
    caps = [23.0, 23.5, 24.0, 35.0, 35.5, 36.0, float(scn.fp_max)]
    pts = bound.front(scn, caps, grids["3D1"])
    assert all(p.status == "optimal" for p in pts)
    t = [p.t_e for p in pts]
    assert all(np.diff(t) < 0)
    for i in (1, 4):
        fd = (t[i + 1] - t[i - 1]) / (caps[i + 1] - caps[i - 1])
        assert pts[i].slope == pytest.approx(fd, rel=0.05)
    assert t[-1] == pytest.approx(bounds[("3D1", "vary")].t_e, rel=1e-6)
    assert bound.front(scn, [10.0], grids["3D1"])[0].status == "infeasible"   # below m g / (2 mu*)


# ---------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------


def test_cli(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert bound_cli.main(["3D1", "--grid", str(GRID), "--variant", "vary", "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert rec["status"] == "optimal" and rec["t_e"] > 0 and rec["objective"] > rec["t_e"]
    assert set(rec) >= {"status", "t_e", "objective", "solve_time_s", "binding"}
    assert bound_cli.main(["3D1", "--grid", str(GRID), "--mu", "0.15"]) == 1
    assert "infeasible" in capsys.readouterr().err
    for bad in (["3D1", "--mu", "-1"], ["3D1", "--grid", "two"], ["nope"]):
        assert bound_cli.main(bad) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:")


def test_cli_unreachable_file(tmp_path, capsys):
    text = bundled_path("3D1").read_text().replace("xyz = [-0.75, 0.0, 0.0]", "xyz = [-5.0, 0.0, 0.0]")
    f = tmp_path / "far.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError):
        arms.resolve_ik(load_scenario(f))
    assert bound_cli.main([str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "far.toml" in err[0]


# ---------------------------------------------------------------------------------------
# Warm start from the bound's profile (jaxgrasp.planning.warm_start)
# ---------------------------------------------------------------------------------------

WARM_OPTS = {v: OCPOptions(variant=v, N=20, constraint_points=4) for v in ("const", "vary")}
"""Small problems with the campaign's 4 constraint points per interval: with the nodes alone
(1 point) 3D1 has two local optima at N = 20, and the two guesses end in different ones
(benchmarks/results/warm_start.md)."""


@pytest.fixture(scope="module")
def guesses(scenarios, grids):
    return {v: warm_start.bound_guess(scenarios["3D1"], o, grids["3D1"]) for v, o in WARM_OPTS.items()}


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["const", "vary"])
def test_warm_start_guess_is_consistent(scenarios, bounds, guesses, variant):
    """The bound guess in the solver's own terms: the exact triple integrator
    (problem.propagate) carries each node to the next with its jerk (no defects), the
    boundary conditions hold, the jerks are within jerk_max, and at every node f_p lies in
    its bounds and meets the no-slip rows and the joint speeds of the independent CasADi
    model (casadi_ref, the solver's eps); its time lies above the bound's."""
    scn, g, opts = scenarios["3D1"], guesses[variant], WARM_OPTS[variant]
    N = opts.N
    x_tau, v = (np.asarray(a) for a in problem.to_tau(jnp.asarray(g.x), jnp.asarray(g.u), g.t_e))
    nxt = np.asarray(problem.propagate(jnp.asarray(x_tau[:-1]), jnp.asarray(v), 1.0 / N))
    assert np.abs(nxt - x_tau[1:]).max() < 1e-9
    assert np.allclose(g.x[0, [0, 2, 4]], 0.0) and np.allclose(g.x[-1, [0, 2, 4]], [1.0, 0.0, 0.0])
    if variant == "vary":
        assert np.allclose(g.x[[0, -1]][:, [3, 5]], 0.0, atol=1e-12)
    else:
        assert np.all(g.x[:, [3, 5]] == 0.0) and np.all(g.u[:, 1] == 0.0)
    assert (np.abs(g.u) <= np.asarray(scn.jerk_max) * (1 + 1e-6)).all()
    assert (np.diff(g.x[:, 0]) >= -1e-9).all()                               # forward along the path
    assert (g.x[:, 1] >= float(scn.fp_min) - 1e-9).all() and (g.x[:, 1] <= float(scn.fp_max) + 1e-9).all()
    fns = casadi_ref.casadi_model_functions(scn, eps=opts.eps)
    rows = np.asarray(fns["no_slip"].map(N + 1)(g.x[:, 0], g.x[:, 2], g.x[:, 4], g.x[:, 1]))
    assert rows.max() <= 0.0
    qd = np.asarray(fns["joint_velocities_ik"].map(N + 1)(g.x[:, 0], g.x[:, 2]))
    assert np.abs(qd).max() <= 1.05 * float(np.max(scn.qdot_max))           # the fit's own slack
    assert bounds[("3D1", variant)].t_e * (1 - 2e-3) <= g.t_bound < g.t_e < 2 * g.t_bound


@pytest.mark.slow
def test_warm_start_same_optimum(scenarios, grids, guesses):
    """From the bound guess the JAX solver reaches the septic guess's optimum (3D1, N = 20,
    both variants; the same scaled NLP, only the starting point differs), which is also the
    independent IPOPT optimum of that transcription."""
    scn = scenarios["3D1"]
    for v, opts in WARM_OPTS.items():
        ref = planner.solve_ocp(scn, opts)
        sol = planner.solve_ocp(scn, opts, guess=guesses[v])
        assert ref.converged and sol.converged, (v, ref.status_enum, sol.status_enum)
        assert float(sol.objective) == pytest.approx(float(ref.objective), rel=1e-6), v
        assert float(sol.t_e) == pytest.approx(float(ref.t_e), rel=1e-5), v
        cs = casadi_ref.solve_casadi(scn, v, "reduced", opts.N, opts.constraint_points)
        assert cs.status == "converged" and float(sol.objective) == pytest.approx(cs.objective, rel=1e-6), v
    assert planner.solve_ocp(scn, WARM_OPTS["const"], guess="bound").converged    # built inside
    # no motion holds the box at mu = 0.15 (test_infeasible_at_mu_015): no guess, the septic one
    assert warm_start.bound_guess(scn.replace(mu=0.15), WARM_OPTS["const"], grids["3D1"]) is None
    with pytest.raises(ValueError, match="guess"):
        planner.solve_ocp(scn, WARM_OPTS["const"], guess="quintic")


@pytest.mark.slow
def test_package_entry_points():
    """The package keeps the module's names and its ``python -m jaxgrasp.bound`` (bad input:
    one error line, exit 2, before any model evaluation)."""
    import os
    import subprocess
    import sys

    from conftest import ROOT

    assert {"BoundResult", "Certificate", "FrontPoint", "Grid", "DEFAULT_GRID", "bound", "feasible", "format_gap",
            "front", "gap_record", "make_grid", "min_mu", "min_time", "sweep_min_mu"} <= set(bound.__all__)
    assert all(hasattr(bound, n) for n in bound.__all__)
    run = subprocess.run([sys.executable, "-m", "jaxgrasp.bound", "nope"], capture_output=True, text=True,
                         cwd=ROOT, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 2 and run.stderr.strip().startswith("error:"), run.stderr
