"""CasADi + IPOPT reference (jaxgrasp.reference, also importable as jaxgrasp.reference): its
own consistency, its layout against the built NLP, agreement with the JAX model functions at
random states, and solves of the OCP (converged, full = reduced, infeasible detected,
parameters reused by one built solver, the plan it hands on)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

import jaxgrasp  # noqa: F401  (float64)
from jaxgrasp.model import arms
from jaxgrasp import reference as cr
from jaxgrasp.model.scenario import BUNDLED, GRAVITY, bundled_path, load_scenario

TOL = 1e-9


def _load(name, resolve=False):
    scn = load_scenario(bundled_path(name))
    return arms.resolve_ik(scn) if resolve else scn


def _np(x):
    return np.asarray(x, dtype=float)


@pytest.fixture(scope="module")
def s3d1():
    return _load("3D1")


@pytest.fixture(scope="module")
def fns():
    """casadi_model_functions of 3D1 (translational) and 6D2 (with rotations)."""
    return {n: cr.casadi_model_functions(_load(n)) for n in ("3D1", "6D2")}


@pytest.fixture(scope="module")
def built_const(s3d1):
    return cr.build_casadi_ocp(s3d1, "const", "reduced", 100, 1)


@pytest.fixture(scope="module")
def sol_const(s3d1, built_const):
    return cr.solve_casadi(s3d1, "const", "reduced", 100, 1, built=built_const)


@pytest.fixture(scope="module")
def sol_vary(s3d1):
    return cr.solve_casadi(s3d1, "vary", "reduced", 100, 1)


def _random_states(n, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(0, 1, n), rng.uniform(-0.6, 0.6, n), rng.uniform(-3, 3, n),
            rng.uniform(0, 60, n))


# ---------------------------------------------------------------------------------------
# Own consistency
# ---------------------------------------------------------------------------------------


def test_fk_ik_round_trip_and_jacobian():
    f = cr.casadi_model_functions(_load("3D1"))
    fk, ik, jac = f["fk"], f["ik"], f["jacobian"]
    rng = np.random.default_rng(0)
    n_found = 0
    for _ in range(40):
        q = rng.uniform(-np.pi, np.pi, 6)
        T = _np(fk(q))
        Q = _np(ik(T))
        assert Q.shape == (8, 6)
        finite = [b for b in range(8) if np.all(np.isfinite(Q[b]))]
        assert len(finite) >= 1
        for b in finite:                       # every branch reproduces the pose
            np.testing.assert_allclose(_np(fk(Q[b])), T, atol=1e-10)
        d = Q[finite] - q
        d = (d + np.pi) % (2 * np.pi) - np.pi
        n_found += np.min(np.abs(d).max(1)) < 1e-8   # ... and one of them is q
        # geometric Jacobian vs central differences of FK
        J, h = _np(jac(q)), 1e-6
        for i in range(6):
            e = np.zeros(6)
            e[i] = h
            Tp, Tm = _np(fk(q + e)), _np(fk(q - e))
            np.testing.assert_allclose(J[:3, i], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=1e-8)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T[:3, :3].T
            np.testing.assert_allclose(J[3:, i], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)
    assert n_found == 40


@pytest.mark.parametrize("name", BUNDLED)
def test_bspline_vs_scipy(name):
    scn = _load(name)
    P, O, d = _np(scn.position), _np(scn.euler_xyz), scn.degree
    knots = cr.clamped_knots_np(len(P), d)
    ref = BSpline(knots, np.concatenate([P, O], 1), d)
    ss = np.concatenate([np.linspace(0, 1, 401), np.random.default_rng(1).uniform(0, 1, 50)])
    out = cr.path_function(P, O, d).map(ss.size)(ss[None, :])
    for k, der in ((0, 0), (1, 1), (2, 2)):
        want = ref.derivative(der)(ss) if der else ref(ss)
        np.testing.assert_allclose(_np(out[k]).T, want[:, :3], atol=1e-11 * 10**der)
        np.testing.assert_allclose(_np(out[3 + k]).T, want[:, 3:], atol=1e-11 * 10**der)
    # the Cox-de Boor basis itself against scipy's design matrix
    import casadi as ca
    s = ca.SX.sym("s")
    basis = ca.Function("B", [s], [ca.vertcat(*cr.bspline_basis_expr(s, len(P), d))])
    inner = ss[(ss > 0) & (ss < 1)]
    dm = BSpline.design_matrix(inner, knots, d).toarray()
    np.testing.assert_allclose(_np(basis.map(inner.size)(inner[None, :])).T, dm, atol=1e-13)


def test_rest_upright_cone_active_at_half_weight_over_mu():
    scn = _load("3D1")                        # upright at s = 0, com offset along x_l only
    f0 = cr.casadi_model_functions(scn, eps=0.0)["no_slip"]
    mu = float(scn.safety * scn.mu)
    fp_star = float(scn.mass) * GRAVITY / (2 * mu)
    g = _np(f0(0.0, 0.0, 0.0, fp_star)).ravel()
    np.testing.assert_allclose(g[2:4], 0.0, atol=1e-12)           # both cones active
    assert np.all(g <= 1e-12)
    assert np.all(_np(f0(0.0, 0.0, 0.0, 1.01 * fp_star)) < 0)
    assert _np(f0(0.0, 0.0, 0.0, 0.99 * fp_star))[2] > 0.1
    # the smoothed cone (eps = 1e-3 N) is conservative by at most eps / mu*
    g1 = _np(cr.casadi_model_functions(scn)["no_slip"](0.0, 0.0, 0.0, fp_star)).ravel()
    assert 0 < g1[2] <= 1e-3 / mu


def test_wrench_identities_and_omega_dot(fns):
    """f_l + f_r = f_b, {f_l}_l consistent with F_0, omega_dot and r_ddot vs time differences."""
    f = fns["6D2"]
    scn = _load("6D2")
    m = float(scn.mass)
    s, sd, sdd, fp = _random_states(20, 2)
    for k in range(20):
        r, r_dot, r_ddot, R, om, om_dot = (_np(v) for v in f["motion"](s[k], sd[k], sdd[k]))
        out = [_np(v).ravel() for v in f["contact_forces"](s[k], sd[k], sdd[k], fp[k])]
        fl, fr, tl, tr = out[4:]
        np.testing.assert_allclose(fl + fr, (m * (r_ddot.ravel() - [0, 0, -GRAVITY])), atol=1e-12)
        fl_loc = out[0]
        np.testing.assert_allclose(R @ cr.R_BL @ fl_loc, fl, atol=1e-12)
    # time differences along s(t) = 0.5 + 0.3 sin(t)
    t, h = 0.7, 1e-5
    st = lambda t: (0.5 + 0.3 * np.sin(t), 0.3 * np.cos(t), -0.3 * np.sin(t))  # noqa: E731
    om = lambda t: _np(f["motion"](*st(t))[4]).ravel()  # noqa: E731
    rd = lambda t: _np(f["motion"](*st(t))[1]).ravel()  # noqa: E731
    mo = f["motion"](*st(t))
    np.testing.assert_allclose(_np(mo[5]).ravel(), (om(t + h) - om(t - h)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(_np(mo[2]).ravel(), (rd(t + h) - rd(t - h)) / (2 * h), atol=1e-8)
    assert np.abs(_np(mo[4])).max() > 0.05          # the 6D2 path really rotates


@pytest.mark.parametrize("name", ("3D1", "6D2"))
def test_joint_velocities_jinv_equal_ik_derivative(fns, name):
    f = fns[name]
    rng = np.random.default_rng(3)
    for s in rng.uniform(0, 1, 15):
        sd = rng.uniform(-0.5, 0.5)
        q, _ = f["q_path"](s)
        q = _np(q).ravel()
        a = _np(f["joint_velocities"](q[:6], q[6:], s, sd)).ravel()
        b = _np(f["joint_velocities_ik"](s, sd)).ravel()
        np.testing.assert_allclose(a, b, atol=1e-9)
        # q_path really solves the IK of the flange targets
        Tl, Tr = (_np(T) for T in f["flange_base"](s))
        np.testing.assert_allclose(_np(f["fk"](q[:6])), Tl, atol=1e-10)
        np.testing.assert_allclose(_np(f["fk"](q[6:])), Tr, atol=1e-10)


# ---------------------------------------------------------------------------------------
# Cross-check against the JAX model
# ---------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", ("3D1", "6D2"))
def test_jax_contact_forces_and_no_slip(fns, name):
    from jaxgrasp.model import friction, grasp, path
    scn = _load(name)
    f = fns[name]
    s, sd, sdd, fp = _random_states(64, 4)
    cw = grasp.contact_wrenches(scn, path.object_motion(scn, s, sd, sdd), fp)
    ns_jax = _np(friction.no_slip_constraints(scn, s, sd, sdd, fp, eps=1e-3))
    cf, nsf = f["contact_forces"].map(64), f["no_slip"].map(64)
    out = [_np(v).T for v in cf(s[None], sd[None], sdd[None], fp[None])]
    for got, want in zip(out, (cw.f_l_local, cw.f_r_local, cw.t_l_local, cw.t_r_local,
                               cw.f_l, cw.f_r, cw.t_l, cw.t_r)):
        np.testing.assert_allclose(got, _np(want), atol=TOL, rtol=1e-12)
    np.testing.assert_allclose(_np(nsf(s[None], sd[None], sdd[None], fp[None])).T,
                               ns_jax[:, :8], atol=TOL, rtol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("name", ("3D1", "6D2"))
def test_jax_joint_velocities_fk_and_joint_path(fns, name):
    from jaxgrasp.model import arms, kinematics
    scn = _load(name, resolve=True)
    f = fns[name]
    rng = np.random.default_rng(5)
    n = 32
    s, sd = rng.uniform(0, 1, n), rng.uniform(-0.6, 0.6, n)
    ql = rng.uniform(-np.pi, np.pi, (n, 6))
    qr = rng.uniform(-np.pi, np.pi, (n, 6))
    got = _np(f["joint_velocities"].map(n)(ql.T, qr.T, s[None], sd[None])).T
    want = _np(arms.joint_velocities(scn, ql, qr, s, sd))
    scale = np.maximum(1.0, np.abs(want))     # random q may be near-singular
    np.testing.assert_allclose(got / scale, want / scale, atol=TOL)
    fk_j = _np(kinematics.forward_kinematics(ql))
    for k in range(n):
        np.testing.assert_allclose(_np(f["fk"](ql[k])), fk_j[k], atol=TOL)
    # same IK branch followed along the path (chosen independently from the seeds)
    qjl, qjr = (_np(a) for a in arms.joint_path(scn, s))
    qc = _np(f["q_path"].map(n)(s[None])[0]).T
    np.testing.assert_allclose(qc, np.concatenate([qjl, qjr], 1), atol=TOL)


# ---------------------------------------------------------------------------------------
# Solves
# ---------------------------------------------------------------------------------------


def _check_solution(sol, scn, f):
    N = sol.N
    x = sol.x
    assert sol.x.shape[0] == N + 1 and sol.u.shape == (N, 2)
    np.testing.assert_allclose(x[0, [0, 2, 4]], 0.0, atol=1e-9)
    np.testing.assert_allclose(x[-1, [0, 2, 4]], [1.0, 0.0, 0.0], atol=1e-9)
    g = np.stack([_np(f["no_slip"](xk[0], xk[2], xk[4], xk[1])).ravel() for xk in x])
    assert g.max() <= 1e-6
    qd = np.stack([_np(f["joint_velocities_ik"](xk[0], xk[2])).ravel() for xk in x])
    assert np.abs(qd).max() <= float(np.max(_np(scn.qdot_max))) * (1 + 1e-6)
    assert np.abs(sol.u).max(0)[0] <= float(scn.jerk_max[0]) * (1 + 1e-8)
    assert sol.max_violation < 1e-6


def test_solve_3d1_const_and_vary(s3d1, sol_const, sol_vary, fns):
    f = fns["3D1"]
    fp_static = float(s3d1.mass) * GRAVITY / (2 * float(s3d1.safety * s3d1.mu))
    for sol in (sol_const, sol_vary):
        assert sol.status == "converged", sol.message
        assert 4.0 < sol.t_e < 5.5                      # paper: 4.93 s / 4.86 s
        _check_solution(sol, s3d1, f)
        print(f"\n3D1 {sol.variant}: t_e = {sol.t_e:.4f} s, J = {sol.objective:.3f}, "
              f"f_p(0) = {sol.x[0, 1]:.3f} N, iterations = {sol.iterations}, "
              f"solve {sol.solve_time_s:.2f} s, build {sol.build_time_s:.2f} s")
    assert np.ptp(sol_const.x[:, 1]) == 0 and sol_const.x[0, 1] >= fp_static - 1e-6
    assert sol_vary.x[:, 1].min() >= float(s3d1.fp_min) - 1e-6
    np.testing.assert_allclose(sol_vary.x[[0, -1]][:, [3, 5]], 0.0, atol=1e-9)
    # vary contains const as a special case (f_p jerk 0): its optimum is no worse
    assert sol_vary.objective <= sol_const.objective + 1e-6
    # the objective is the exact integral of 1 + k1 f_p + k2 u'u
    h = sol_const.t_e / sol_const.N
    fp = sol_const.x[0, 1]
    J = sol_const.t_e * (1 + float(s3d1.k1) * fp) + float(s3d1.k2) * h * np.sum(sol_const.u**2)
    np.testing.assert_allclose(sol_const.objective, J, rtol=1e-12)


@pytest.mark.slow
def test_full_equals_reduced(s3d1, sol_const, fns):
    full = cr.solve_casadi(s3d1, "const", "full", 100, 1)
    assert full.status == "converged", full.message
    assert full.x.shape == (101, 18)
    dt = abs(full.t_e - sol_const.t_e)
    print(f"\n3D1 const: t_e full = {full.t_e:.6f} s, reduced = {sol_const.t_e:.6f} s, "
          f"difference {dt:.2e} s; full: {full.iterations} it, {full.solve_time_s:.2f} s")
    assert dt < 1e-4
    # the integrated joint states stay on the IK path (RK4 error only)
    q_ik = np.stack([_np(fns["3D1"]["q_path"](s)[0]).ravel() for s in full.x[:, 0]])
    assert np.abs(full.x[:, 6:] - q_ik).max() < 1e-4


@pytest.mark.slow
def test_full_equals_reduced_dense_6d():
    """Dense mode (sub-step states lifted in the full formulation), a rotating path."""
    scn = _load("6D2")
    red = cr.solve_casadi(scn, "vary", "reduced", 30, 2)
    full = cr.solve_casadi(scn, "vary", "full", 30, 2)
    assert red.status == full.status == "converged"
    print(f"\n6D2 vary N=30 M=2: t_e full - reduced = {full.t_e - red.t_e:.2e} s")
    assert abs(full.t_e - red.t_e) < 1e-3
    np.testing.assert_allclose(full.x[:, :6], red.x[:, :6], atol=2e-2)


def test_parameters_reuse_one_built_solver(s3d1, built_const, sol_const):
    hi = s3d1.replace(mu=0.6)
    again = cr.solve_casadi(hi, "const", "reduced", 100, 1, built=built_const)
    fresh = cr.solve_casadi(hi, "const", "reduced", 100, 1)
    assert again.status == fresh.status == "converged"
    np.testing.assert_allclose(again.t_e, fresh.t_e, rtol=1e-7)
    np.testing.assert_allclose(again.objective, fresh.objective, rtol=1e-9)
    assert again.objective < sol_const.objective          # more friction, less f_p needed
    warm = cr.solve_casadi(hi, "const", "reduced", 100, 1, built=built_const,
                           warm_start=sol_const)
    assert warm.status == "converged"
    np.testing.assert_allclose(warm.objective, fresh.objective, rtol=1e-8)
    assert again.x[0, 1] < sol_const.x[0, 1]
    with pytest.raises(ValueError):
        cr.solve_casadi(_load("3D2"), "const", "reduced", 100, 1, built=built_const)
    with pytest.raises(ValueError):
        cr.solve_casadi(s3d1, "vary", "reduced", 100, 1, built=built_const)


@pytest.mark.slow
def test_dense_substeps_tighten(s3d1):
    """Dense mode: constraints also at the interior RK4 points; the nodes' are a subset."""
    node = cr.solve_casadi(s3d1, "vary", "reduced", 40, 1)
    dense = cr.solve_casadi(s3d1, "vary", "reduced", 40, 3)
    assert node.status == dense.status == "converged"
    assert dense.objective >= node.objective - 1e-6
    # interior points of the dense solution satisfy the rows (exact triple integrator)
    f = cr.casadi_model_functions(s3d1)
    h = dense.t_e / 40
    worst = -np.inf
    for k in range(40):
        x0, u = dense.x[k], dense.u[k]
        for tau in (1 / 3, 2 / 3):
            t = tau * h
            s = x0[0] + x0[2] * t + x0[4] * t**2 / 2 + u[0] * t**3 / 6
            sd = x0[2] + x0[4] * t + u[0] * t**2 / 2
            sdd = x0[4] + u[0] * t
            fp = x0[1] + x0[3] * t + x0[5] * t**2 / 2 + u[1] * t**3 / 6
            worst = max(worst, _np(f["no_slip"](s, sd, sdd, fp)).max())
    assert worst <= 1e-6


def test_infeasible_low_friction(s3d1):
    sol = cr.solve_casadi(s3d1.replace(mu=0.05), "vary", "reduced", 100, 1)
    print(f"\nmu = 0.05: {sol.status} ({sol.message}), {sol.iterations} it, "
          f"{sol.solve_time_s:.2f} s")
    assert sol.status != "converged"
    assert sol.status == "infeasible"


# ---------------------------------------------------------------------------------------
# Certificate before IPOPT, bounded solves
# ---------------------------------------------------------------------------------------


def test_certified_infeasible_returns_before_any_nlp(s3d1, monkeypatch):
    """mu = 0.05 on 3D1 (const, the CLI default, ran > 14 min in IPOPT): the certificate
    answers, and no NLP is built."""
    def no_build(*a, **k):
        raise AssertionError("the NLP was built for a certified-infeasible problem")

    from jaxgrasp.reference import build

    monkeypatch.setattr(build, "build_casadi_ocp", no_build)
    sol = cr.solve_casadi(s3d1.replace(mu=0.05), "const", "reduced", 100, 1)
    assert sol.status == "infeasible" and sol.certificate is not None
    assert sol.certificate.infeasible and sol.iterations == 0
    assert sol.message == sol.certificate.reason
    assert "static certificate" in sol.message and "left pad" in sol.message


def test_iteration_limit_returns_max_iterations_with_its_best_point(s3d1):
    from jaxgrasp.ocp.limits import SolveLimits

    built = cr.build_casadi_ocp(s3d1, "const", "reduced", 20, 1)
    full = cr.solve_casadi(s3d1, "const", "reduced", 20, 1, built=built)
    sol = cr.solve_casadi(s3d1, "const", "reduced", 20, 1, built=built,
                          limits=SolveLimits(max_iterations=3))
    assert full.status == "converged" and full.iterations > 3
    assert sol.status == "max_iterations" and sol.iterations == 3
    assert "3 iterations" in sol.message and "violation" in sol.message
    # the returned point is a real iterate: finite, its violation recomputed from it
    assert np.all(np.isfinite(sol.x)) and np.isfinite(sol.t_e) and np.isfinite(sol.objective)
    assert np.isfinite(sol.max_violation) and sol.max_violation > full.max_violation
    import casadi as ca

    lbw, ubw, lbg, ubg = cr.bounds(built.layout, s3d1, None)
    g = ca.Function("g", [built.nlp["x"], built.nlp["p"]], [built.nlp["g"]])
    gv = np.asarray(g(sol.w, cr.scenario_params(s3d1))).ravel()
    viol = cr.violation(sol.w, gv, lbw, ubw, lbg, ubg)
    assert viol == pytest.approx(sol.max_violation, rel=1e-12, abs=1e-15)
    # a time limit gives time_limit, never a hang
    tl = cr.solve_casadi(s3d1, "const", "reduced", 20, 1, built=built,
                         limits=SolveLimits(time_limit_s=1e-3))
    assert tl.status == "time_limit" and np.all(np.isfinite(tl.x))


def test_two_solves_are_bit_identical(s3d1):
    """Determinism: the same problem solved twice (fresh builds) gives the same bits."""
    a = cr.solve_casadi(s3d1, "vary", "reduced", 20, 1)
    b = cr.solve_casadi(s3d1, "vary", "reduced", 20, 1)
    assert a.status == b.status == "converged"
    assert a.t_e == b.t_e and a.objective == b.objective and a.iterations == b.iterations
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)


# ---------------------------------------------------------------------------------------
# The package and its layout
# ---------------------------------------------------------------------------------------


def test_casadi_ref_is_the_reference_package():
    from jaxgrasp import reference

    for name in reference.__all__:
        assert getattr(cr, name) is getattr(reference, name), name


@pytest.mark.parametrize("variant,formulation,M", [("const", "reduced", 1), ("vary", "reduced", 3),
                                                   ("const", "full", 1), ("vary", "full", 2)])
def test_layout_matches_the_built_nlp(s3d1, variant, formulation, M):
    """The layout, computed from (variant, formulation, N, M) alone, against the sizes of the
    built NLP and the rows of its bounds; the families tile the chain of blocks."""
    N = 4
    built = cr.build_casadi_ocp(s3d1, variant, formulation, N, M)
    L = built.layout
    assert L == cr.make_layout(variant, formulation, N, M)
    assert built.nlp["x"].size1() == L.n_w and built.nlp["g"].size1() == L.n_g
    blocks = np.sort(np.concatenate([f.blocks() for f in L.families]))
    np.testing.assert_array_equal(blocks, np.arange(L.nb))
    assert L.families[0].blocks().size == N and all(f.row0 + f.ne * f.n_blocks <= L.row_final for f in L.families)
    lbw, ubw, lbg, ubg = cr.bounds(L, s3d1, np.zeros(12) if L.full else None)
    assert lbw.size == L.n_w and lbg.size == L.n_g
    # the guess puts t_e first and the first state's s at 0, the last at 1
    w0 = cr.initial_guess(built, s3d1)
    te, x, u = cr.unpack_solution(L, w0)
    assert te == w0[0] > 0 and x.shape == (N + 1, 18 if L.full else 6) and u.shape == (N, 2)
    assert x[0, 0] == 0.0 and x[-1, 0] == pytest.approx(1.0)


@pytest.mark.slow
def test_the_plan_of_a_solve(s3d1, sol_const):
    """CasadiSolution.to_plan: the same motion and numbers, checked on the fine grid."""
    from jaxgrasp.ocp.plan import Plan

    plan = sol_const.to_plan(_load("3D1", resolve=True))      # the fine-grid check follows the IK branch
    assert isinstance(plan, Plan) and plan.solver == "casadi" and plan.status == sol_const.status
    assert plan.t_e == sol_const.t_e and plan.objective == sol_const.objective
    assert np.array_equal(plan.x, sol_const.x) and np.array_equal(plan.u, sol_const.u)
    assert plan.iterations == sol_const.iterations and plan.options.N == sol_const.N
    assert plan.metrics["t_e"] == sol_const.t_e and max(plan.violations.values()) < 0.05
    assert plan.joints.shape == (sol_const.N + 1, 12)
    again = Plan.from_json(plan.to_json())
    assert np.array_equal(again.x, plan.x) and again.t_e == plan.t_e and again.status == plan.status
