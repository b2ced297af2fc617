"""The augmented-Lagrangian solver on problems with known optima, inside the same code path."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.nlp.blocktri import bordered_solve
from jaxgrasp.nlp import SolverConfig, Status, StagewiseNLP, solve_nlp


@pytest.mark.slow
def test_bordered_solve_matches_dense():
    rng = np.random.default_rng(0)
    K, n, p = 6, 4, 2
    M = K * n + p
    A = rng.normal(size=(M, M))
    full = A @ A.T + M * np.eye(M)
    H = np.zeros_like(full)
    for k in range(K):
        for j in range(K):
            if abs(k - j) <= 1:
                H[k * n:(k + 1) * n, j * n:(j + 1) * n] = full[k * n:(k + 1) * n, j * n:(j + 1) * n]
    H[-p:, :] = full[-p:, :]
    H[:, -p:] = full[:, -p:]
    H += M * np.eye(M)  # keep it SPD after the banding
    g = rng.normal(size=M)
    D = np.stack([H[k * n:(k + 1) * n, k * n:(k + 1) * n] for k in range(K)])
    E = np.stack([H[k * n:(k + 1) * n, (k + 1) * n:(k + 2) * n] for k in range(K - 1)])
    B = np.stack([H[k * n:(k + 1) * n, -p:] for k in range(K)])
    dw, dp, ok = bordered_solve(*map(jnp.asarray, (D, E, B, H[-p:, -p:], g[:-p].reshape(K, n), g[-p:])))
    assert bool(ok)
    np.testing.assert_allclose(np.concatenate([np.ravel(dw), dp]), -np.linalg.solve(H, g), atol=1e-12)
    # an indefinite matrix is reported, not silently solved
    D_bad = D.copy()
    D_bad[2] = -D_bad[2]
    *_, ok_bad = bordered_solve(*map(jnp.asarray, (D_bad, E, B, H[-p:, -p:], g[:-p].reshape(K, n), g[-p:])))
    assert not bool(ok_bad)


def _two_var(link, l_eq, l_in):
    nlp = StagewiseNLP(N=1, n=1, n_p=1, m_eq=0, m_in=0, l_eq=l_eq, l_in=l_in,
                       node_fn=lambda w, p, d, prm: (0.0, jnp.zeros(0), jnp.zeros(0)), link_fn=link)
    f = jax.jit(functools.partial(solve_nlp, nlp))
    return f(jnp.zeros((2, 1)), jnp.zeros(1), jnp.zeros((2, 1), bool), jnp.zeros(2), 0.0)


@pytest.mark.slow
def test_small_nlp_inequality_kkt():
    # min (x-2)^2 + (y-1)^2 + p^2  s.t. x + y <= 1  ->  (1, 0), multiplier 2
    r = _two_var(lambda w, w1, p, d, prm: ((w[0] - 2) ** 2 + (w1[0] - 1) ** 2 + p[0] ** 2,
                                           jnp.zeros(0), jnp.array([w[0] + w1[0] - 1])), 0, 1)
    assert int(r.status) == Status.CONVERGED
    np.testing.assert_allclose(np.ravel(r.w), [1.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(np.ravel(r.mult.link_in), [2.0], atol=1e-6)


@pytest.mark.slow
def test_small_nlp_equality_kkt():
    # min x^2 + y^2 s.t. x + y = 1  ->  (1/2, 1/2), multiplier -1
    r = _two_var(lambda w, w1, p, d, prm: (w[0] ** 2 + w1[0] ** 2 + p[0] ** 2,
                                           jnp.array([w[0] + w1[0] - 1]), jnp.zeros(0)), 1, 0)
    assert int(r.status) == Status.CONVERGED
    np.testing.assert_allclose(np.ravel(r.w), [0.5, 0.5], atol=1e-8)
    np.testing.assert_allclose(np.ravel(r.mult.link_eq), [-1.0], atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("second_order", [True, False])
@pytest.mark.parametrize("kind", ["ineq", "eq"])
def test_curved_constraint_kkt_with_and_without_constraint_curvature(kind, second_order):
    # min x + y + p^2 s.t. x^2 + y^2 <= 1 (or = 1)  ->  x = y = -1/sqrt(2), multiplier 1/sqrt(2).
    # The constraint's curvature is all the curvature there is in x, y: Gauss-Newton
    # (second_order=False) must still reach the KKT point, only by more iterations.
    def link(w, w1, p, d, prm):
        c = jnp.array([w[0] ** 2 + w1[0] ** 2 - 1.0])
        return w[0] + w1[0] + p[0] ** 2, (c if kind == "eq" else jnp.zeros(0)), (c if kind == "ineq" else jnp.zeros(0))

    l_eq, l_in = (1, 0) if kind == "eq" else (0, 1)
    nlp = StagewiseNLP(N=1, n=1, n_p=1, m_eq=0, m_in=0, l_eq=l_eq, l_in=l_in,
                       node_fn=lambda w, p, d, prm: (0.0, jnp.zeros(0), jnp.zeros(0)), link_fn=link)
    cfg = SolverConfig(second_order=second_order)
    r = jax.jit(functools.partial(solve_nlp, nlp, cfg=cfg))(
        jnp.array([[0.3], [-0.2]]), jnp.zeros(1), jnp.zeros((2, 1), bool), jnp.zeros(2), 0.0)
    assert int(r.status) == Status.CONVERGED
    # stationarity within tol_dual = 1e-6 leaves the point free along the circle to about
    # tol_dual / (2 lam) = 7e-7 (the Lagrangian's curvature there is 2 lam)
    np.testing.assert_allclose(np.ravel(r.w), [-0.5 ** 0.5] * 2, atol=1e-6)
    lam = r.mult.link_eq if kind == "eq" else r.mult.link_in
    np.testing.assert_allclose(np.ravel(lam), [0.5 ** 0.5], atol=1e-6)


@pytest.mark.slow
def test_infeasible_nlp_is_reported():
    # x + y <= 1 and x + y >= 2 cannot both hold
    r = _two_var(lambda w, w1, p, d, prm: (w[0] ** 2 + w1[0] ** 2 + p[0] ** 2, jnp.zeros(0),
                                           jnp.array([w[0] + w1[0] - 1, 2 - w[0] - w1[0]])), 0, 2)
    assert int(r.status) == Status.INFEASIBLE
    assert float(r.residuals.primal) == pytest.approx(0.5, abs=1e-6)


def _min_time_chain(order: int, L: float, bound: float, N: int):
    """Minimum-time rest-to-rest motion of an integrator chain of the given order (2 or 3)
    with a bounded highest derivative, exact discretisation with piecewise-constant input."""
    n = order + 1  # states + input

    def link_fn(w, w1, p, d, prm):
        h = p[0] / N
        x, u = w[:order], w[order]
        if order == 2:
            nxt = jnp.array([x[0] + h * x[1] + h * h / 2 * u, x[1] + h * u])
        else:
            nxt = jnp.array([x[0] + h * x[1] + h ** 2 / 2 * x[2] + h ** 3 / 6 * u,
                             x[1] + h * x[2] + h ** 2 / 2 * u, x[2] + h * u])
        return h, w1[:order] - nxt, jnp.zeros(0)

    def node_fn(w, p, d, prm):
        u = w[order]
        return 0.0, jnp.zeros(0), jnp.array([u / prm - 1.0, -u / prm - 1.0, 0.1 - p[0]])

    nlp = StagewiseNLP(N=N, n=n, n_p=1, m_eq=0, m_in=3, l_eq=order, l_in=0,
                       node_fn=node_fn, link_fn=link_fn)
    T0 = 6.0
    t = np.linspace(0, 1, N + 1)
    s = 35 * t**4 - 84 * t**5 + 70 * t**6 - 20 * t**7
    ds = (140 * t**3 - 420 * t**4 + 420 * t**5 - 140 * t**6) / T0
    dds = (420 * t**2 - 1680 * t**3 + 2100 * t**4 - 840 * t**5) / T0**2
    cols = [L * s, L * ds] + ([L * dds] if order == 3 else []) + [np.zeros(N + 1)]
    w0 = np.stack(cols, -1)
    fixed = np.zeros((N + 1, n), bool)
    fixed[0, :order] = True
    fixed[-1, :] = True
    return nlp, jnp.asarray(w0), jnp.array([T0]), jnp.asarray(fixed)


@pytest.mark.slow
def test_min_time_double_integrator_analytic():
    L, a_max, N = 2.0, 1.5, 40
    nlp, w0, p0, fixed = _min_time_chain(2, L, a_max, N)
    r = jax.jit(functools.partial(solve_nlp, nlp))(w0, p0, fixed, jnp.zeros(N + 1), jnp.array(a_max))
    assert int(r.status) == Status.CONVERGED
    assert float(r.p[0]) == pytest.approx(2 * np.sqrt(L / a_max), rel=1e-7)


@pytest.mark.slow
def test_min_time_triple_integrator_analytic_and_vmapped():
    # bang-bang jerk +J, -J, -J, +J of tau each: L = 2 J tau^3, T = 4 tau
    L, N = 1.0, 40
    nlp, w0, p0, fixed = _min_time_chain(3, L, 5.0, N)
    cfg = SolverConfig(max_outer=200)
    f = jax.jit(jax.vmap(lambda *a: solve_nlp(nlp, *a, cfg=cfg), in_axes=(None, None, None, None, 0)))
    J = jnp.array([2.0, 5.0, 9.0])
    r = f(w0, p0, fixed, jnp.zeros(N + 1), J)
    assert np.all(np.asarray(r.status) == Status.CONVERGED)
    exact = 4 * (L / (2 * np.asarray(J))) ** (1 / 3)
    np.testing.assert_allclose(np.asarray(r.p[:, 0]), exact, rtol=1e-6)


@pytest.mark.slow
def test_acceptable_termination():
    # tol_dual = 1e-13 is out of reach of the double integrator's iterates (their stationarity
    # wanders at 1e-13..1e-9): without the acceptable test the solve runs to max_outer; with
    # acceptable_iter = 1 it ends at the first point that is feasible and complementary to
    # tolerance and stationary within ACCEPT_DUAL_FACTOR tol_dual, at the analytic optimum.
    from jaxgrasp.nlp.config import ACCEPT_DUAL_FACTOR

    L, a_max, N = 2.0, 1.5, 40
    nlp, w0, p0, fixed = _min_time_chain(2, L, a_max, N)

    def run(acceptable_iter):
        cfg = SolverConfig(tol_dual=1e-13, acceptable_iter=acceptable_iter, max_outer=60)
        return jax.jit(functools.partial(solve_nlp, nlp, cfg=cfg))(w0, p0, fixed, jnp.zeros(N + 1), jnp.array(a_max))

    strict, loose = run(0), run(1)
    assert int(strict.status) == Status.MAX_ITERATIONS and int(strict.outer_iterations) > 60
    assert int(loose.status) == Status.CONVERGED and int(loose.outer_iterations) < int(strict.outer_iterations)
    cfg = SolverConfig()
    assert float(loose.residuals.primal) <= cfg.tol_primal and float(loose.residuals.compl) <= cfg.tol_compl
    assert 1e-13 < float(loose.residuals.dual) <= ACCEPT_DUAL_FACTOR * 1e-13
    assert float(loose.p[0]) == pytest.approx(2 * np.sqrt(L / a_max), rel=1e-7)


@pytest.mark.slow
def test_a_stopped_lane_takes_no_newton_step():
    # Under vmap the outer step of a lane that has stopped is still computed (then discarded);
    # its inner loop must take no step, or every later outer iteration of the batch would pay
    # that lane's inner solve from its final state (up to max_inner).
    from jaxgrasp.nlp import outer

    L, N = 1.0, 20
    nlp, w0, p0, fixed = _min_time_chain(3, L, 5.0, N)
    cfg = SolverConfig(max_outer=200)

    def final_and_one_more(J):
        pr, st0 = outer.init(nlp, w0, p0, fixed, jnp.zeros(N + 1), J, cfg, None, None, False)
        st = jax.lax.while_loop(lambda s: ~outer.terminate(s), lambda s: outer.step(pr, s), st0)
        return st, outer.step(pr, st)

    st, again = jax.jit(final_and_one_more)(jnp.array(5.0))
    assert int(st.status) == Status.CONVERGED and int(st.inner_total) > 0
    assert int(again.inner_total) == int(st.inner_total)
    np.testing.assert_array_equal(np.asarray(again.w), np.asarray(st.w))
    # in a vmapped batch the lane that stops first waits without changing: each lane's
    # result and step counts are those of its solve alone
    solve = functools.partial(solve_nlp, nlp, cfg=cfg)
    batch = jax.jit(jax.vmap(solve, in_axes=(None, None, None, None, 0)))(w0, p0, fixed, jnp.zeros(N + 1),
                                                                         jnp.array([5.0, 0.5]))
    for i, J in enumerate((5.0, 0.5)):
        alone = jax.jit(solve)(w0, p0, fixed, jnp.zeros(N + 1), jnp.array(J))
        assert int(batch.inner_iterations[i]) == int(alone.inner_iterations)
        assert int(batch.outer_iterations[i]) == int(alone.outer_iterations)
        np.testing.assert_allclose(np.asarray(batch.p[i]), np.asarray(alone.p), rtol=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("pbm", [False, True])
def test_model_along_a_segment_equals_pointwise_model(pbm):
    """model_line (the segment search's parabola + affine rows) against
    piecewise_model evaluated at each point of the segment."""
    from jaxgrasp.nlp.model import model_line, piecewise_model
    from jaxgrasp.nlp.stages import ModelDerivatives, StageDerivatives
    from jaxgrasp.nlp.types import Multipliers

    rng = np.random.default_rng(11)
    n, n_p, K, m = 3, 1, 5, 4
    nv_n, nv_l = n + n_p, 2 * n + n_p

    def stage(nv, k):
        A = rng.normal(size=(k, nv, nv))
        return StageDerivatives(jnp.asarray(rng.normal(size=(k, nv))), jnp.asarray(A @ np.swapaxes(A, 1, 2)),
                                jnp.asarray(rng.normal(size=(k, m, nv))), jnp.asarray(rng.normal(size=(k, m)) * 0.1))

    derivs = ModelDerivatives(stage(nv_n, K), stage(nv_l, K - 1))
    mult = Multipliers(jnp.zeros((K, 0)), jnp.asarray(rng.uniform(0.1, 1.0, size=(K, m))),
                       jnp.zeros((K - 1, 0)), jnp.asarray(rng.uniform(0.1, 1.0, size=(K - 1, m))))
    rho = 3.0
    dw0, dp0 = jnp.asarray(rng.normal(size=(K, n))), jnp.asarray(rng.normal(size=n_p))
    dw1, dp1 = jnp.asarray(rng.normal(size=(K, n))), jnp.asarray(rng.normal(size=n_p))
    alphas = 0.5 ** jnp.arange(6.0)
    line = model_line(derivs, mult, rho, dw0, dp0, dw1, dp1, pbm)(alphas)
    ref = [piecewise_model(derivs, mult, rho, dw0 + a * (dw1 - dw0), dp0 + a * (dp1 - dp0), pbm)
           for a in np.asarray(alphas)]
    np.testing.assert_allclose(line, np.array(ref), rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_failed_pbm_phase_is_retried_once_then_phr():
    # A PBM phase over its Newton budget starts again once from the initial point (penalty
    # pbm_retry_rho0), and only then hands over to PHR; each phase counts its own budget.
    # With a budget of 1 both PBM attempts fail, so the retry costs the outer iterations of
    # one more PBM attempt before the same PHR solve reaches the same KKT point.
    def link(w, w1, p, d, prm):
        c = jnp.array([w[0] ** 2 + w1[0] ** 2 - 1.0])
        return w[0] + w1[0] + p[0] ** 2, jnp.zeros(0), c

    nlp = StagewiseNLP(N=1, n=1, n_p=1, m_eq=0, m_in=0, l_eq=0, l_in=1,
                       node_fn=lambda w, p, d, prm: (0.0, jnp.zeros(0), jnp.zeros(0)), link_fn=link)
    args = (jnp.array([[0.3], [-0.2]]), jnp.zeros(1), jnp.zeros((2, 1), bool), jnp.zeros(2), 0.0)
    run = jax.jit(lambda cfg: solve_nlp(nlp, *args, cfg=cfg))
    plain = run(SolverConfig(second_order=False))
    assert int(plain.status) == Status.CONVERGED and bool(plain.pbm)
    retried = run(SolverConfig(second_order=False, pbm_budget=1))
    direct = run(SolverConfig(second_order=False, pbm_budget=1, pbm_retry_rho0=0.0))
    for r in (retried, direct):
        assert int(r.status) == Status.CONVERGED and not bool(r.pbm)
        np.testing.assert_allclose(np.ravel(r.w), [-0.5 ** 0.5] * 2, atol=1e-6)
    assert int(retried.outer_iterations) > int(direct.outer_iterations)


@pytest.mark.slow
def test_held_out_suite_problem_converges_in_the_fast_phase():
    # A new random 6D path of the held-out suite (jaxgrasp.model.generate, tuning half), node-only
    # N = 20: the planner converges in the PBM phase, its constraints met at the nodes.
    from jaxgrasp.model import generate
    from jaxgrasp.planning import planner
    from jaxgrasp.ocp.problem import OCPOptions

    scn = generate.random_scenario(generate.DEFAULT_SEED, 2)
    assert "new6d" in scn.name and generate.split_half(2) == "tuning"
    opts = OCPOptions(variant="const", formulation="reduced", N=20, constraint_points=1)
    sol = jax.block_until_ready(planner.solve_ocp(generate.canonical(scn), opts))
    assert sol.status_enum == Status.CONVERGED, sol.message
    assert bool(sol.pbm)
    assert int(sol.inner_iterations) < 200
    assert float(sol.residuals.primal) <= SolverConfig().tol_primal
    assert 1.0 < float(sol.t_e) < 10.0


@pytest.mark.slow
def test_penalty_drops_at_the_rounding_floor():
    # A report-half path of the held-out generator at mu = 0.314, reduced, N = 100, 4 points
    # (one of the 23 problems of the held-out 4,096 batch that stopped at MAX_ITERATIONS without
    # the drop, benchmarks/results/solver_throughput_cpu_heldout4096_each_2026-12-24.json): its
    # PBM phase reaches IPOPT's optimum at rho = 1e7, where the rounding of rho * c holds the
    # gradient at ~1e-4; without floor_drop both phases then run to max_outer (5,743 Newton
    # steps at the default 80; here 20 outer iterations a phase, which still takes over a
    # thousand steps without converging). Lowering the penalty there (the default) ends it
    # in PBM, at IPOPT's optimum, in under 200 steps.
    casadi_ref = pytest.importorskip("jaxgrasp.reference")
    from jaxgrasp.model import generate
    from jaxgrasp.planning import planner
    from jaxgrasp.ocp.problem import OCPOptions

    scn = generate.random_scenario(0, 21).replace(mu=0.3141462259916775)
    assert generate.split_half(21) == "report"
    opts = OCPOptions(variant="const", formulation="reduced", N=100, constraint_points=4)
    stalled = jax.block_until_ready(planner.solve_ocp(scn, opts, SolverConfig(floor_drop=False, max_outer=20)))
    assert stalled.status_enum == Status.MAX_ITERATIONS and int(stalled.inner_iterations) > 1000
    sol = jax.block_until_ready(planner.solve_ocp(scn, opts))
    assert sol.status_enum == Status.CONVERGED, sol.message
    assert bool(sol.pbm) and int(sol.inner_iterations) < 200
    assert float(sol.rho) < 1e7
    cfg = SolverConfig()
    assert cfg.floor_drop is True
    assert float(sol.residuals.primal) <= cfg.tol_primal and float(sol.residuals.compl) <= cfg.tol_compl
    ref = casadi_ref.solve_casadi(scn, "const", "reduced", 100, 4)
    assert ref.status == "converged"
    assert float(sol.objective) == pytest.approx(float(ref.objective), rel=1e-7)


@pytest.mark.slow
def test_queue_with_more_ended_slots_than_updates_per_round():
    # Four slots make at most one outer update a round (compact.UPDATE_SHARE = 4); problems
    # with equal parameters end their inner solves in the same round, so slots wait for their
    # turn. Each problem must still take exactly its own iterations, and a problem skipped by
    # its certificate must leave without a step.
    from jaxgrasp.nlp import compact
    from jaxgrasp.nlp.compact import solve_nlp_compacted

    assert compact.UPDATE_SHARE == 4
    L, N = 1.0, 20
    nlp, w0, p0, fixed = _min_time_chain(3, L, 5.0, N)
    cfg = SolverConfig(max_outer=200)
    J = jnp.array([5.0, 5.0, 5.0, 5.0, 2.0, 9.0, 2.0])
    skip = jnp.array([False, False, False, False, True, False, False])
    Q = J.shape[0]
    queue = jax.jit(lambda J_, skip_: solve_nlp_compacted(
        nlp, jnp.broadcast_to(w0, (Q,) + w0.shape), jnp.broadcast_to(p0, (Q, 1)), fixed, jnp.zeros(N + 1), J_,
        cfg, skip_, slots=4))
    res, rounds = queue(J, skip)
    solve = jax.jit(functools.partial(solve_nlp, nlp, cfg=cfg))
    steps = []
    for i in range(Q):
        if bool(skip[i]):
            assert int(res.outer_iterations[i]) == 0 and int(res.inner_iterations[i]) == 0
            continue
        alone = solve(w0, p0, fixed, jnp.zeros(N + 1), J[i])
        assert int(res.status[i]) == int(alone.status) == Status.CONVERGED
        assert int(res.inner_iterations[i]) == int(alone.inner_iterations)
        assert int(res.outer_iterations[i]) == int(alone.outer_iterations)
        np.testing.assert_allclose(np.asarray(res.p[i]), np.asarray(alone.p), rtol=1e-12)
        steps.append(int(alone.inner_iterations))
    # the schedule ran at least as many rounds as the longest problem has Newton steps
    assert int(rounds) > max(steps)


def test_shift_update_rules():
    """The Levenberg shift's two update rules at the ratios that select each branch: classic
    (/REG_SHRINK above 0.75, *REG_GROW below 0.25) and Nielsen's (max(1/3, 1 - (2r - 1)^3)
    after an accepted step with r > 0.5, *REG_GROW_WORSE after a step that raised L_A)."""
    from jaxgrasp.nlp.config import REG_GROW, REG_GROW_WORSE, REG_SHRINK
    from jaxgrasp.nlp.newton import shift_update

    reg = 1e-3
    ratios = jnp.array([-jnp.inf, -0.5, 0.1, 0.4, 0.6, 0.75, 0.9, 1.0, 2.0])
    acc = jnp.array([False, False, True, True, True, True, True, True, True])
    classic = np.array([REG_GROW, REG_GROW, REG_GROW, 1, 1, 1, 1 / REG_SHRINK, 1 / REG_SHRINK, 1 / REG_SHRINK]) * reg
    np.testing.assert_allclose(shift_update("classic", reg, ratios, acc), classic, rtol=1e-15)
    np.testing.assert_allclose(shift_update(None, reg, ratios, acc), classic, rtol=1e-15)
    nielsen = np.array([REG_GROW_WORSE, REG_GROW_WORSE, REG_GROW, 1, 1 - 0.2 ** 3, 1 - 0.5 ** 3, 1 - 0.8 ** 3,
                        1 / 3, 1 / 3]) * reg
    np.testing.assert_allclose(shift_update("nielsen", reg, ratios, acc), nielsen, rtol=1e-14)
    # a rejected step never shrinks the shift
    assert float(shift_update("nielsen", reg, jnp.array(0.9), jnp.array(False))) == reg
    with pytest.raises(ValueError, match="reg_update"):
        SolverConfig(reg_update="nielson")


@pytest.mark.slow
def test_model_passes_is_traced_and_each_lane_solves_as_alone():
    # SolverConfig.model_passes is a while-loop bound, not a static field: one compiled batch
    # solves lanes with 1 and 3 passes, each lane exactly as its own single solve, and every
    # setting reaches the analytic minimum time 2 sqrt(L / a_max).
    L, a_max, N = 2.0, 1.5, 20
    nlp, w0, p0, fixed = _min_time_chain(2, L, a_max, N)
    run = jax.jit(lambda cfg: solve_nlp(nlp, w0, p0, fixed, jnp.zeros(N + 1), jnp.array(a_max), cfg))
    singles = {k: run(SolverConfig(model_passes=k)) for k in (1, 3)}
    batch = jax.jit(jax.vmap(lambda k: solve_nlp(nlp, w0, p0, fixed, jnp.zeros(N + 1), jnp.array(a_max),
                                                 SolverConfig(model_passes=k))))(jnp.array([1, 3]))
    for i, k in enumerate((1, 3)):
        one = singles[k]
        assert int(one.status) == int(batch.status[i]) == Status.CONVERGED
        assert float(one.p[0]) == pytest.approx(2 * np.sqrt(L / a_max), rel=1e-7)
        assert int(batch.inner_iterations[i]) == int(one.inner_iterations)
        np.testing.assert_allclose(np.asarray(batch.w[i]), np.asarray(one.w), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="model_passes"):
        SolverConfig(model_passes=0)


def test_solver_config_from_overrides():
    cfg = SolverConfig.from_overrides("model_passes=1, reg_update=nielsen,pbm_rho0=100,pbm_first=false",
                                      SolverConfig(linear_solver="cyclic"))
    assert (cfg.model_passes, cfg.reg_update, cfg.pbm_rho0, cfg.pbm_first, cfg.linear_solver) == \
        (1, "nielsen", 100.0, False, "cyclic")
    assert isinstance(cfg.model_passes, int) and isinstance(cfg.pbm_rho0, float)
    assert SolverConfig.from_overrides("") == SolverConfig()
    with pytest.raises(ValueError, match="'pbm_rh0=1'"):
        SolverConfig.from_overrides("pbm_rh0=1")
    with pytest.raises(ValueError, match="pbm_rho0='x'"):
        SolverConfig.from_overrides("pbm_rho0=x")
    with pytest.raises(ValueError, match="reg_update"):
        SolverConfig.from_overrides("reg_update=fast")


@pytest.mark.slow
def test_factor_attempts_bound_a_newton_steps_retries():
    # A system with one eigenvalue -5e-3 factorises from a shift of 1e-2 on. Unbounded, the
    # first solve tries 1e-10, 1e-9, ... and returns the step at 1e-2; bounded to two tries at
    # growth 1000 it stops after 1e-10 and 1e-7 with a zero step and 1e-4 as the next shift, the
    # trust-region update keeps the iterate and carries that shift, and the next step's tries
    # 1e-4, 1e-1 succeed at 1e-1 with the exact shifted Newton step.
    from jaxgrasp.nlp.model import NewtonSystem
    from jaxgrasp.nlp.newton import Step, Subproblem, first_solve
    from jaxgrasp.nlp.types import Multipliers

    K, n, n_p = 3, 2, 1
    D = np.tile(np.eye(n), (K, 1, 1))
    D[1, 1, 1] = -5e-3
    g_w, g_p = np.arange(1.0, K * n + 1).reshape(K, n), np.array([0.5])
    sys_ = NewtonSystem(g_w=jnp.asarray(g_w), g_p=jnp.asarray(g_p), D=jnp.asarray(D), E=jnp.zeros((K - 1, n, n)),
                        B=jnp.zeros((K, n, n_p)), P=jnp.eye(n_p))
    zero = Step(jnp.zeros((K, n)), jnp.zeros(n_p))
    nlp = StagewiseNLP(N=K - 1, n=n, n_p=n_p, m_eq=0, m_in=0, l_eq=0, l_in=0,
                       node_fn=lambda w, p, d, prm: (0.0, jnp.zeros(0), jnp.zeros(0)),
                       link_fn=lambda w, w1, p, d, prm: (0.0, jnp.zeros(0), jnp.zeros(0)))

    def run(cfg, reg):
        sp = Subproblem(nlp, None, None, cfg, Multipliers.zeros(nlp), jnp.asarray(1.0), jnp.asarray(True),
                        jnp.zeros((K, n)), jnp.zeros(n_p), jnp.asarray(0.0), jnp.ones((K, n)), jnp.ones(n_p),
                        jnp.asarray(1e-8))
        return first_solve(sp, sys_, jnp.asarray(reg), zero)

    def exact(reg):
        return -g_w / (np.diagonal(D, axis1=1, axis2=2) + reg), -g_p / (1.0 + reg)

    reg, ok, d = run(SolverConfig(), 1e-10)
    assert bool(ok) and float(reg) == pytest.approx(1e-2, rel=1e-9)
    np.testing.assert_allclose(np.asarray(d.dw), exact(1e-2)[0], rtol=1e-12)
    bounded = SolverConfig(factor_attempts=2, factor_growth=1000.0)
    reg, ok, d = run(bounded, 1e-10)
    assert not bool(ok) and float(reg) == pytest.approx(1e-4, rel=1e-9)
    assert float(jnp.abs(d.dw).max()) == 0.0 and float(jnp.abs(d.dp).max()) == 0.0
    reg, ok, d = run(bounded, reg)
    assert bool(ok) and float(reg) == pytest.approx(1e-1, rel=1e-9)
    np.testing.assert_allclose(np.asarray(d.dw), exact(1e-1)[0], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(d.dp), exact(1e-1)[1], rtol=1e-12)
    for bad in (dict(factor_attempts=-1), dict(factor_growth=1.0)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            SolverConfig(**bad)
