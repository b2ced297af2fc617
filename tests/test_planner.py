"""The planner on the real OCP (3D1, reduced form) against stored CasADi + IPOPT optima.

One compilation (N = 20, constraint points at the nodes only, as IPOPT's substeps = 1) is
shared by the tests; compile takes 2.5-3 min and the solve ~20 s on
this loaded 2-core CPU (8 min when it shares the CPU with another compile).
"""

import dataclasses

import jax
import numpy as np
import pytest

from jaxgrasp.model import arms
from jaxgrasp.planning import batch, planner
from jaxgrasp.planning import compiled
from jaxgrasp.ocp import problem
from jaxgrasp.runtime import programs
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import bundled_path, load_scenario
from jaxgrasp.nlp import Status

# Produced by jaxgrasp.reference.solve_casadi(load_scenario(bundled_path("3D1")), "const",
# "reduced", N=20, substeps=1) (IPOPT 3.14 / MUMPS through CasADi 3.8.2, tol 1e-8):
# status converged after 24 iterations.
IPOPT_3D1_CONST_N20 = dict(t_e=4.835720, objective=1187.945791)
# Same with "vary": converged after 16 iterations.
IPOPT_3D1_VARY_N20 = dict(t_e=4.870924, objective=1175.507319)

OPTS = OCPOptions(variant="const", formulation="reduced", N=20, constraint_points=1)


@pytest.fixture(scope="module")
def scn():
    return arms.resolve_ik(load_scenario(bundled_path("3D1")))


@pytest.fixture(scope="module")
def sol(scn):
    return jax.block_until_ready(planner.solve_ocp(scn, OPTS))


def test_3d1_const_converges_to_ipopt_optimum(sol):
    assert sol.status_enum == Status.CONVERGED, sol.message
    # On this coarse node-only grid the const problem has (at least) two KKT points: IPOPT's
    # (t_e 4.8357 s, f_p 24.455 N, J 1187.946) and a slower, lighter squeeze (t_e 4.9025 s,
    # f_p 24.058 N, J 1184.844) that the AL solver reaches from the same initial guess; both
    # are feasible at the nodes (fine-grid cone overshoot 5.0 N and 4.3 N). The JAX plan
    # must be at least as good as IPOPT's (to the solvers' tolerances) and within 0.5 % of it.
    J, J_ref = float(sol.objective), IPOPT_3D1_CONST_N20["objective"]
    assert J <= J_ref * (1 + 1e-5)          # solver tolerances
    assert J == pytest.approx(J_ref, rel=5e-3)
    assert float(sol.t_e) == pytest.approx(IPOPT_3D1_CONST_N20["t_e"], rel=2e-2)
    # KKT residuals of the scaled problem at the solver's tolerances
    assert float(sol.residuals.primal) <= 1e-8
    assert float(sol.residuals.dual) <= 1e-6


def test_3d1_const_plan_is_consistent(sol, scn):
    x = np.asarray(sol.x)
    # boundary conditions held exactly, s monotone, f_p constant (to the dynamics' primal
    # tolerance, 1e-8 in units of the force scale) within its bounds
    np.testing.assert_allclose(x[[0, -1]][:, [0, 2, 4]], [[0, 0, 0], [1, 0, 0]], atol=1e-12)
    assert np.all(np.diff(x[:, 0]) >= -1e-9)
    assert np.ptp(x[:, 1]) <= 1e-6
    assert float(scn.fp_min) - 1e-9 <= x[0, 1] <= float(scn.fp_max) + 1e-9
    # jerk bound (time derivative) held at every interval
    assert np.max(np.abs(np.asarray(sol.u)[:, 0])) <= float(scn.jerk_max[0]) * (1 + 1e-6)


def test_small_mu_is_infeasible(scn, sol):
    # m g / (2 mu*) at rest far above fp_max: the static certificate flags it, and the
    # planner reports INFEASIBLE whatever the iterations do
    bad = dataclasses.replace(scn, mu=np.float64(0.05) + 0.0 * scn.mu)
    assert bool(problem.static_infeasible(bad))
    assert not bool(problem.static_infeasible(scn))
    # same compiled solver as the fixture's (a new mu is a new value, not a new trace):
    # the certificate skips the iterations
    cfg = planner.SolverConfig()
    stored = dict(programs.STATS)
    s = planner.solve_ocp(bad, OPTS)
    assert s.status_enum == Status.INFEASIBLE and int(s.outer_iterations) == 0
    # the program of the fixture's solve, traced once (through the store of exported
    # programs when the compile cache is on, else a plain jit)
    assert programs.STATS == stored
    args = compiled.core_args(bad.unlabelled(), OPTS, cfg, False)
    # compiled once: ahead of the first call (compiled.compile_ahead, the executable reused
    # by every later call) or else by the program's own jit at its first call
    ahead = [k for k in compiled.AHEAD if k[0] == OPTS]
    assert len(ahead) + compiled.solver_program(OPTS, cfg, False, args)._cache_size() == 1
    assert compiled.setup_program(OPTS, False, bad.unlabelled())._cache_size() == 1


@pytest.mark.slow
def test_cyclic_reduction_solver_takes_the_same_steps(scn, sol):
    """SolverConfig(linear_solver="cyclic") (the GPU batch's Newton solve) reaches the
    sequential sweep's plan in the same number of Newton steps."""
    cyc = planner.solve_ocp(scn, OPTS, planner.SolverConfig(linear_solver="cyclic"))
    assert cyc.status_enum == Status.CONVERGED
    assert int(cyc.inner_iterations) == int(sol.inner_iterations)
    assert float(cyc.objective) == pytest.approx(float(sol.objective), rel=1e-9)


def test_bounded_factorisation_retries_reach_the_same_plan(scn, sol):
    """SolverConfig(factor_attempts=1, factor_growth=100) (traced: the same program): a Newton
    step's failed factorisations move into later steps, and the plan is the default's."""
    cfg = planner.SolverConfig(factor_attempts=1, factor_growth=100.0)
    got = planner.solve_ocp(scn, OPTS, cfg)
    assert got.status_enum == Status.CONVERGED, got.message
    assert int(got.inner_iterations) != int(sol.inner_iterations)
    assert float(got.objective) == pytest.approx(float(sol.objective), rel=1e-7)
    np.testing.assert_allclose(np.asarray(got.x), np.asarray(sol.x), rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_verbose_solve_prints_each_outer_iteration(scn, sol, capfd):
    """SolverConfig(verbose=1) through the planner (its program holds host callbacks, which
    the store of exported programs cannot hold): the same plan, one line per outer iteration."""
    loud = jax.block_until_ready(planner.solve_ocp(scn, OPTS, planner.SolverConfig(verbose=1)))
    lines = [ln for ln in capfd.readouterr().out.splitlines() if ln.startswith("outer")]
    assert len(lines) == int(sol.outer_iterations)
    assert int(loud.inner_iterations) == int(sol.inner_iterations)
    assert float(loud.objective) == pytest.approx(float(sol.objective), rel=1e-12)


@pytest.mark.slow
def test_paths_of_different_shapes_solve_as_one_batch(scn, sol):
    """solve_ocp_many: 3D1 (10 control points) and 6D2 (8) in one batch of the solver
    program give the single solves' statuses, iterations and optima."""
    other = arms.resolve_ik(load_scenario(bundled_path("6D2")))
    softer = dataclasses.replace(scn, mu=np.float64(0.5) + 0.0 * scn.mu)
    many = batch.solve_ocp_many([scn, other, softer], OPTS)
    singles = [sol, planner.solve_ocp(other, OPTS), planner.solve_ocp(softer, OPTS)]
    for got, want, src in zip(many, singles, [scn, other, softer]):
        assert got.scenario is src and got.status_enum == want.status_enum == Status.CONVERGED
        assert int(got.inner_iterations) == int(want.inner_iterations)
        assert float(got.objective) == pytest.approx(float(want.objective), rel=1e-9)
        np.testing.assert_allclose(np.asarray(got.x), np.asarray(want.x), rtol=1e-7, atol=1e-9)
    assert float(many[1].t_e) != pytest.approx(float(many[0].t_e), rel=1e-3)


@pytest.mark.slow
def test_queue_batch_takes_each_problems_own_steps(scn, sol):
    """solve_ocp_batch(..., slots=2): five problems through two slots (one answered by the
    certificate, the others of different iteration counts) give the single solves'
    statuses, Newton steps and optima, in queue order."""
    mus = [0.3, 0.45, 0.05, 0.6, float(scn.mu)]
    masses = [2.0, 1.7, 2.0, 2.3, float(scn.mass)]
    scns = [dataclasses.replace(scn, mu=np.float64(m) + 0.0 * scn.mu, mass=np.float64(k) + 0.0 * scn.mass)
            for m, k in zip(mus, masses)]
    queued = jax.device_get(batch.solve_ocp_batch(batch.stack_scenarios(scns), OPTS, slots=2))
    singles = [planner.solve_ocp(s, OPTS) for s in scns]
    assert len({int(s.inner_iterations) for s in singles if s.converged}) >= 3
    for j, want in enumerate(singles):
        assert int(queued.status[j]) == int(want.status)
        assert int(queued.inner_iterations[j]) == int(want.inner_iterations)
        assert int(queued.outer_iterations[j]) == int(want.outer_iterations)
        if want.converged:
            assert float(queued.objective[j]) == pytest.approx(float(want.objective), rel=1e-9)
            np.testing.assert_allclose(queued.x[j], np.asarray(want.x), rtol=1e-7, atol=1e-9)
    assert Status(int(queued.status[2])) == Status.INFEASIBLE and int(queued.outer_iterations[2]) == 0


def test_3d1_vary_converges_at_least_to_ipopt_optimum(scn):
    """vary: f_p(t) free. The node-only N = 20 problem has several local optima: the AL
    solver (default config) reaches a KKT point 0.18 % below IPOPT's (t_e 4.7658 s, f_p(0)
    23.48 N, J 1173.40 against IPOPT's 4.8709 s, J 1175.507); with PBM_Z_RATIO = 0 it
    reaches IPOPT's own (J 1175.5073). Either way never a worse one, and t_e within 3 %."""
    opts = dataclasses.replace(OPTS, variant="vary")
    sol = jax.block_until_ready(planner.solve_ocp(scn, opts))
    assert sol.status_enum == Status.CONVERGED, sol.message
    J, J_ref = float(sol.objective), IPOPT_3D1_VARY_N20["objective"]
    assert J <= J_ref * (1 + 1e-5)
    assert J == pytest.approx(J_ref, rel=5e-3)
    assert float(sol.t_e) == pytest.approx(IPOPT_3D1_VARY_N20["t_e"], rel=3e-2)
    x = np.asarray(sol.x)
    # f_p really varies, starts and ends at rest (fp_dot = fp_ddot = 0)
    assert np.ptp(x[:, 1]) > 0.1
    np.testing.assert_allclose(x[[0, -1]][:, [3, 5]], 0.0, atol=1e-9)


@pytest.mark.slow
def test_stack_scenarios_on_the_host_and_under_jit():
    """The host stack gives the fields jnp.stack gives (values, dtypes, shapes), and traced
    scenarios still stack inside a transformation."""
    import jax.numpy as jnp

    from jaxgrasp.planning import batch

    scn = arms.resolve_ik(load_scenario(bundled_path("3D1"))).unlabelled()
    scns = [scn.replace(mu=0.3 + 0.01 * i, mass=2.0 + 0.1 * i) for i in range(5)]
    got, ref = batch.stack_scenarios(scns), jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *scns)
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(ref), strict=True):
        assert isinstance(a, jax.Array) and a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    mu = jax.jit(lambda x, y: batch.stack_scenarios([x, y]).mu)(scns[0], scns[4])
    np.testing.assert_allclose(np.asarray(mu), [0.3, 0.34])
