"""The transcription (:mod:`jaxgrasp.ocp.problem`) against independent references.

The exact triple integrator against the matrix exponential; the time scaling against the
derivatives of s(t/T); the NLP's defects on hand-built exact cubics (zero) and perturbed ones
(the perturbation, to the last bit); its point rows against the model functions at instants
sampled by hand, the joint-speed rows against finite differences of the IK path; the feature
table against the features themselves; the fixed entries by name; the multipliers' units
against the Lagrangian written in SI units. Small N throughout: no solver is compiled here.
"""

import dataclasses

import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest
import scipy.linalg

from conftest import cubic_sample, ik_speeds_fd, joint_path, rest_to_rest
from jaxgrasp.model import arms, friction, hermite
from jaxgrasp.ocp import integrator, problem
from jaxgrasp.nlp import Multipliers, stages
from jaxgrasp.ocp.problem import N_JOINT, N_NOSLIP, T_MIN, OCPOptions
from jaxgrasp.model.scenario import GRAVITY

STATE_NAMES = ["s", "f_p", "s'", "f_p'", "s''", "f_p''"]


def _expm_propagate(x6, u, tau):
    """The (s, f_p) chains advanced by expm(A tau) of [p, p', p'', jerk] with A the shift."""
    E = scipy.linalg.expm(np.diag(np.ones(3), 1) * tau)
    out = np.empty(6)
    for c in range(2):
        y = E @ np.array([x6[c], x6[2 + c], x6[4 + c], u[c]])
        out[[c, 2 + c, 4 + c]] = y[:3]
    return out


def _stage_vectors(x, u, t_e, scales):
    """Scaled stage vectors (N+1, n) and global variable (1,) of a physical plan."""
    x_tau, v = problem.to_tau(jnp.asarray(x), jnp.asarray(u), jnp.asarray(t_e))
    w = jnp.concatenate([x_tau, jnp.concatenate([v, jnp.zeros((1, 2))])], -1)
    return w / scales.w, jnp.log(jnp.asarray(t_e) / scales.T0)[None]


def _ocp(scn, T0=5.0, **kw):
    opts = OCPOptions(**kw)
    prm = problem.Params(scn=scn, scales=problem.make_scales(scn, opts, jnp.asarray(T0)))
    return opts, problem.build_nlp(opts), prm


# ---------------------------------------------------------------------------------------
# Options, integrator, time scaling
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("field, value", [("N", 1), ("constraint_points", 0), ("feature_pieces", -1)])
def test_options_reject_out_of_range_values(field, value):
    with pytest.raises(ValueError, match=field):
        OCPOptions(**{field: value})


@pytest.mark.parametrize("field, value", [("variant", "fixed"), ("formulation", "dense"), ("N", 4.0)])
def test_options_reject_wrong_kinds(field, value):
    # ValueError from the options' own check; TypeError from the type checker of the strict test run
    with pytest.raises((ValueError, TypeError), match=field):
        OCPOptions(**{field: value})


def test_options_widths():
    assert (OCPOptions().n_x, OCPOptions().n) == (6, 8)
    assert (OCPOptions(formulation="full").n_x, OCPOptions(formulation="full").n) == (18, 20)


def test_shapes_are_checked_in_the_test_run():
    """The strict conftest: a wrong or inconsistent shape fails at the call (jaxtyping + beartype)."""
    with pytest.raises(jaxtyping.TypeCheckError):
        problem.propagate(jnp.zeros(5), jnp.zeros(2), 0.1)
    with pytest.raises(jaxtyping.TypeCheckError):
        problem.propagate(jnp.zeros((3, 6)), jnp.zeros((4, 2)), 0.1)


def test_propagate_is_the_exact_solution_of_the_triple_integrator():
    rng = np.random.default_rng(0)
    x, u, tau = rng.normal(size=(3, 4, 6)), rng.normal(size=(3, 4, 2)), rng.uniform(0, 2, size=(3, 4))
    got = np.asarray(problem.propagate(jnp.asarray(x), jnp.asarray(u), jnp.asarray(tau)))
    ref = np.array([[_expm_propagate(x[i, j], u[i, j], tau[i, j]) for j in range(4)] for i in range(3)])
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    # a scalar duration broadcasts over the batch; two steps under one jerk are one step
    xj, uj = jnp.asarray(x), jnp.asarray(u)
    two = problem.propagate(problem.propagate(xj, uj, 0.3), uj, 0.55)
    np.testing.assert_allclose(two, problem.propagate(xj, uj, 0.85), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(problem.propagate(xj, uj, 0.0), x)


@pytest.mark.slow
def test_time_scaling_is_the_chain_rule_of_s_of_t_over_T():
    """x(t) = X(t / T): d/dt = (1/T) d/dtau, so s' -> s'/T, s'' -> s''/T^2, v -> v/T^3."""
    rng = np.random.default_rng(1)
    T = 2.7
    x_tau, v = rng.normal(size=6), rng.normal(size=2)

    def X(tau):  # the cubic of the tau-states, written out
        return x_tau[0:2] + x_tau[2:4] * tau + x_tau[4:6] * tau**2 / 2 + v * tau**3 / 6

    t0 = 0.4 * T  # the derivatives of s(t) = X(t / T) at t0 are the physical state there
    d = [lambda t: X(t / T)]
    for _ in range(3):
        d.append(jax.jacfwd(d[-1]))
    ref = [np.asarray(f(t0)) for f in d]
    xt = np.asarray(problem.propagate(jnp.asarray(x_tau), jnp.asarray(v), t0 / T))
    x_phys, u_phys = problem.to_physical(jnp.asarray(xt)[None], jnp.asarray(v)[None], T)
    np.testing.assert_allclose(x_phys[0], np.concatenate(ref[:3]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(u_phys[0], ref[3], rtol=1e-12)
    # propagating in tau then converting = converting then propagating for T times as long
    x0_phys = problem.to_physical(jnp.asarray(x_tau)[None], jnp.asarray(v)[None], T)[0][0]
    later = problem.to_physical(problem.propagate(jnp.asarray(x_tau), jnp.asarray(v), 0.3)[None], jnp.asarray(v)[None], T)
    np.testing.assert_allclose(later[0][0], problem.propagate(x0_phys, u_phys[0], 0.3 * T), rtol=1e-12, atol=1e-12)


def test_to_tau_inverts_to_physical_over_a_batch_and_keeps_the_joint_angles():
    rng = np.random.default_rng(2)
    B, N = 3, 5
    x, u, T = rng.normal(size=(B, N + 1, 18)), rng.normal(size=(B, N, 2)), rng.uniform(0.5, 4, B)
    xp, up = problem.to_physical(jnp.asarray(x), jnp.asarray(u), jnp.asarray(T))
    np.testing.assert_array_equal(xp[..., [0, 1]], x[..., [0, 1]])
    np.testing.assert_array_equal(xp[..., 6:], x[..., 6:])
    xb, ub = problem.to_tau(xp, up, jnp.asarray(T))
    np.testing.assert_allclose(xb, x, rtol=1e-14)
    np.testing.assert_allclose(ub, u, rtol=1e-14)
    for i in range(B):  # the batch is the plans one by one
        xi, ui = problem.to_physical(jnp.asarray(x[i]), jnp.asarray(u[i]), T[i])
        np.testing.assert_allclose(xp[i], xi, rtol=1e-15)
        np.testing.assert_allclose(up[i], ui, rtol=1e-15)


# ---------------------------------------------------------------------------------------
# The NLP on hand-built plans
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["const", "vary"])
def test_defects_vanish_on_exact_cubics_and_equal_a_perturbation(scn_3d1, variant):
    N, t_e = 8, 6.0
    opts, nlp, prm = _ocp(scn_3d1, variant=variant, N=N, constraint_points=1, feature_pieces=0)
    x, u = rest_to_rest(N, t_e, fp=25.0, dfp=3.0 if variant == "vary" else 0.0)
    wt, pt = _stage_vectors(x, u, t_e, prm.scales)
    links = jax.jit(jax.vmap(nlp.link_fn, in_axes=(0, 0, None, 0, None)))
    cost, eq, ineq = links(wt[:-1], wt[1:], pt, jnp.arange(N), prm)
    assert eq.shape == (N, 6) and ineq.shape == (N, 0) and nlp.l_eq == 6
    np.testing.assert_array_equal(cost, 0.0)
    assert float(jnp.max(jnp.abs(eq))) <= 1e-12
    w = np.asarray(prm.scales.w)
    for j in range(6):
        delta = 1e-3 * w[j]                              # a tau-state change of node 3
        wt2 = wt.at[3, j].add(delta / w[j])
        _, eq2, _ = links(wt2[:-1], wt2[1:], pt, jnp.arange(N), prm)
        expect = np.zeros((N, 6))
        expect[2, j] = delta / w[j]                      # link 2 ends there: x_3 - Phi x_2
        expect[3] = -_expm_propagate(np.eye(6)[j], np.zeros(2), 1.0 / N) * delta / w[:6]  # link 3 starts there
        np.testing.assert_allclose(eq2 - eq, expect, rtol=1e-9, atol=1e-13)


@pytest.mark.slow
def test_full_form_q_defect_is_the_rk4_error_along_the_ik_path(scn_3d1):
    """With q at the nodes on the IK path, the q defect is the RK4 error of q_dot = J^-1 xi over
    an interval: small, and about 16 times smaller with twice the steps (fourth order)."""
    N, t_e = 8, 6.0
    x6, u = rest_to_rest(N, t_e, fp=25.0)
    ql, qr = joint_path(scn_3d1, jnp.asarray(x6[:, 0]))
    x = np.concatenate([x6, np.asarray(ql), np.asarray(qr)], -1)
    worst = []
    for M in (1, 2):
        opts, nlp, prm = _ocp(scn_3d1, formulation="full", N=N, constraint_points=M)
        assert nlp.l_eq == 18
        wt, pt = _stage_vectors(x, u, t_e, prm.scales)
        _, eq, _ = jax.jit(jax.vmap(nlp.link_fn, in_axes=(0, 0, None, 0, None)))(wt[:-1], wt[1:], pt, jnp.arange(N), prm)
        assert float(jnp.max(jnp.abs(eq[:, :6]))) <= 1e-12
        worst.append(float(jnp.max(jnp.abs(eq[:, 6:]))))
    assert 0 < worst[1] < worst[0] < 0.1, worst            # rad: 0.03 and 0.0016 on these long intervals
    assert 10 < worst[0] / worst[1] < 32, worst


_no_slip = jax.jit(lambda scn, s, sd, sdd, fp: friction.no_slip_constraints(scn, s, sd, sdd, fp, eps=1e-3))


def _sample_times(N, M, t_e):
    """(N+1, M) instants of the point rows: t_k + j h / M, and t_e for every point of the last node."""
    h = t_e / N
    return np.array([[k * h + j * h / M if k < N else t_e for j in range(M)] for k in range(N + 1)])


@pytest.mark.slow
@pytest.mark.parametrize("name, feature_pieces, tol", [("6D1", 0, 1e-7), ("3D1", 64, 1e-5)])
def test_node_rows_are_the_model_at_the_sampled_instants(name, feature_pieces, tol):
    """Point rows at t_k + j h / M: no-slip rows from friction.no_slip_constraints (units of F),
    joint-speed rows from finite differences of the IK path q(s(t)); then the jerk rows and
    the t_e floor; the node costs add up to the cost integral (Simpson: exact on cubics)."""
    from conftest import resolved

    scn = resolved(name)
    N, M, t_e = 4, 3, 6.0
    _, nlp, prm = _ocp(scn, variant="vary", N=N, constraint_points=M, feature_pieces=feature_pieces)
    if feature_pieces:
        table, pieces = problem.feature_table(scn, OCPOptions(feature_pieces=feature_pieces))
        prm = problem.Params(scn=scn, scales=prm.scales, features=table, pieces=pieces)
    x, u = rest_to_rest(N, t_e, fp=25.0, dfp=4.0)
    wt, pt = _stage_vectors(x, u, t_e, prm.scales)
    nodes = jax.jit(jax.vmap(lambda w, k, p: stages.node_full(nlp, w, p, k, prm), in_axes=(0, 0, None)))
    cost, eq, ineq = nodes(wt, jnp.arange(N + 1), pt)
    m_pt = N_NOSLIP + N_JOINT
    assert eq.shape == (N + 1, 0) and ineq.shape == (N + 1, M * m_pt + 5) == (N + 1, nlp.m_in)

    t = _sample_times(N, M, t_e).ravel()
    z = cubic_sample(x, u, t_e, t)
    F = float(prm.scales.F)
    ns = np.asarray(_no_slip(scn, *(jnp.asarray(z[:, i]) for i in (0, 2, 4, 1)))) / F
    r = ik_speeds_fd(scn, x, u, t_e, t) / np.tile(np.asarray(scn.qdot_max), 2)
    ref = np.concatenate([ns, r - 1.0, -r - 1.0], -1).reshape(N + 1, M * m_pt)
    got = np.asarray(ineq[:, :M * m_pt])
    np.testing.assert_allclose(got, ref, rtol=0, atol=tol)

    T0, jmax = float(prm.scales.T0), np.asarray(scn.jerk_max)
    u_all = np.concatenate([u, np.zeros((1, 2))])                # the last stage's dummy control
    jerk = np.concatenate([u_all - jmax, -u_all - jmax], -1) * t_e**3 / (np.tile(jmax, 2) * T0**3)
    np.testing.assert_allclose(ineq[:, M * m_pt:M * m_pt + 4], jerk, rtol=1e-12, atol=1e-14)
    tmin = np.full(N + 1, -1.0)
    tmin[-1] = (T_MIN - t_e) / T0
    np.testing.assert_allclose(ineq[:, -1], tmin, rtol=1e-12)

    h = t_e / N
    fp = lambda tt: cubic_sample(x, u, t_e, np.asarray(tt))[:, 1]  # noqa: E731
    tk = np.arange(N) * h
    int_fp = h / 6 * (fp(tk) + 4 * fp(tk + h / 2) + fp(tk + h))
    J = np.sum(h + float(scn.k1) * int_fp + float(scn.k2) * h * np.sum(u * u, -1))
    assert float(cost[-1]) == 0.0
    np.testing.assert_allclose(float(jnp.sum(cost)) * float(prm.scales.J0), J, rtol=1e-12)


@pytest.mark.slow
def test_point_rows_fall_with_f_p_at_slope_one(scn_3d1):
    """The eight contact rows are affine in f_p with slope -1 (and the bounds +-1), in units of F."""
    N, M, t_e = 4, 2, 6.0
    _, nlp, prm = _ocp(scn_3d1, variant="vary", N=N, constraint_points=M, feature_pieces=0)
    x, u = rest_to_rest(N, t_e, fp=25.0)
    wt, pt = _stage_vectors(x, u, t_e, prm.scales)
    node = jax.jit(lambda w: stages.node_full(nlp, w, pt, 2, prm)[2])
    dfp = 0.75
    diff = np.asarray(node(wt[2].at[1].add(dfp / prm.scales.w[1])) - node(wt[2]))
    slope = np.r_[-np.ones(9), 1.0] * dfp / float(prm.scales.F)
    np.testing.assert_allclose(diff[:N_NOSLIP], slope, rtol=1e-9)     # point 0 is the node itself
    np.testing.assert_array_equal(diff[N_NOSLIP:N_NOSLIP + N_JOINT], 0.0)


# ---------------------------------------------------------------------------------------
# Feature table and the solver's parameters
# ---------------------------------------------------------------------------------------


def test_feature_piece_counts():
    opts = OCPOptions(feature_pieces=256)
    assert problem.feature_pieces(10, 4, opts) == (252, 256)      # 6 spans of 42 pieces, 4 rows padding
    assert problem.feature_pieces(5, 4, opts) == (256, 256)       # one span
    assert problem.feature_pieces(304, 4, opts) == (300, 300)     # more spans than rows: one piece each


@pytest.mark.slow
def test_feature_table_matches_the_features(scn_3d1):
    opts = OCPOptions(feature_pieces=128)
    table, pieces = jax.jit(lambda sc: problem.feature_table(sc, opts))(scn_3d1)
    P, R = problem.feature_pieces(scn_3d1.n_ctrl, scn_3d1.degree, opts)
    assert table.shape == (R, 6, 44) and int(pieces) == P and P % (scn_3d1.n_ctrl - scn_3d1.degree) == 0
    assert not np.any(np.asarray(table[P:]))                       # zero padding
    s = np.concatenate([np.random.default_rng(4).uniform(0, 1, 64), np.arange(P + 1) / P])
    got = jax.jit(jax.vmap(lambda a: hermite.evaluate(table, a, pieces)))(jnp.asarray(s))
    ref = np.asarray(jax.jit(jax.vmap(lambda a: problem.point_features(scn_3d1, a)))(jnp.asarray(s)))
    scale = np.maximum(np.ptp(ref, axis=0), 1e-6 * np.ptp(ref))      # each feature's range (constant ones: 0)
    err = np.max(np.abs(np.asarray(got) - ref) / scale)
    assert err <= 1e-6, err                                          # ~ (256 / 128)^6 x the default table's
    # the first twelve features are q'(s): the central differences of the IK path
    dq = (np.concatenate(joint_path(scn_3d1, jnp.asarray(s[:8] + 1e-6)), -1)
          - np.concatenate(joint_path(scn_3d1, jnp.asarray(s[:8] - 1e-6)), -1)) / 2e-6
    np.testing.assert_allclose(ref[:8, :12], dq, rtol=1e-6, atol=1e-6)
    assert problem.feature_table(scn_3d1, OCPOptions(feature_pieces=0)) is None


@pytest.mark.slow
def test_full_form_feature_table_holds_the_flange_twists_per_unit_s_dot(scn_6d1):
    """The full form's table: the first twelve columns are d(flange pose)/ds in each base
    frame (central differences of the flange targets: v = dp/ds, [omega]x = dR/ds R'), the
    rest the reduced form's pad wrench coefficients."""
    opts = OCPOptions(formulation="full", feature_pieces=128)
    table, pieces = jax.jit(lambda sc: problem.feature_table(sc, opts))(scn_6d1)
    s = np.random.default_rng(5).uniform(0.02, 0.98, 16)
    got = np.asarray(jax.jit(jax.vmap(lambda a: hermite.evaluate(table, a, pieces)))(jnp.asarray(s)))
    red = np.asarray(jax.jit(jax.vmap(lambda a: problem.point_features(scn_6d1, a)))(jnp.asarray(s)))
    np.testing.assert_allclose(got[:, 12:], red[:, 12:], rtol=0, atol=1e-6 * np.ptp(red[:, 12:]))
    h = 1e-6
    T_hi, T_lo, T_0 = (np.asarray(jnp.stack(arms.flange_targets(scn_6d1, jnp.asarray(s + d)))) for d in (h, -h, 0.0))
    dT = (T_hi - T_lo) / (2 * h)                                       # (2, 16, 4, 4)
    v = dT[..., :3, 3]
    W = np.einsum("kij,klj->kil", dT[..., :3, :3].reshape(-1, 3, 3), T_0[..., :3, :3].reshape(-1, 3, 3))
    omega = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], -1).reshape(2, -1, 3)
    fd = np.concatenate([np.concatenate([v[j], omega[j]], -1) for j in range(2)], -1)   # (16, 12)
    assert np.ptp(fd) > 0.1                                            # the path moves and turns
    np.testing.assert_allclose(got[:, :12], fd, rtol=0, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["reduced", "full"])
def test_solver_params_drop_the_path_and_keep_every_row(scn_3d1, formulation):
    # the full form with node-only points (its programs are slow to compile; the RK4 sub-step
    # route of its point rows is checked against the exact path in the test at the file's end)
    opts = OCPOptions(formulation=formulation, N=4, constraint_points=2 if formulation == "reduced" else 1,
                      feature_pieces=32)
    w0, p0, prm = jax.jit(lambda sc: problem.initial_guess(sc, opts))(scn_3d1)
    core = problem.solver_params(prm, opts)
    assert core.scn.position.shape == (0, 3) and core.scn.euler_xyz.shape == (0, 3)
    nlp = problem.build_nlp(opts)
    ev = jax.jit(lambda pr: stages.evaluate(nlp, w0, p0, jnp.arange(opts.N + 1), pr))
    for a, b in zip(ev(prm), ev(core)):
        np.testing.assert_array_equal(a, b)
    exact = OCPOptions(formulation=formulation, N=4, feature_pieces=0)
    prm_exact = problem.Params(scn=scn_3d1, scales=problem.make_scales(scn_3d1, exact, jnp.asarray(4.0)))
    assert problem.feature_table(scn_3d1, exact) is None and problem.solver_params(prm_exact, exact) is prm_exact


# ---------------------------------------------------------------------------------------
# Boundary conditions, initial guess, scales
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["const", "vary"])
@pytest.mark.parametrize("formulation", ["reduced", "full"])
def test_fixed_mask_pins_exactly_the_boundary_conditions(variant, formulation):
    N = 5
    opts = OCPOptions(variant=variant, formulation=formulation, N=N)
    names = STATE_NAMES + [f"q{i}" for i in range(opts.n_x - 6)] + ["v_s", "v_fp"]
    want = {(k, v) for k in (0, N) for v in ("s", "s'", "s''")} | {(N, "v_s"), (N, "v_fp")}
    if variant == "vary":
        want |= {(k, v) for k in (0, N) for v in ("f_p'", "f_p''")}
    else:
        want |= {(k, v) for k in range(N + 1) for v in ("f_p'", "f_p''", "v_fp")}
    if formulation == "full":
        want |= {(0, f"q{i}") for i in range(12)}
    mask = problem.fixed_mask(opts)
    assert mask.shape == (N + 1, opts.n) and mask.dtype == bool
    assert {(int(k), names[i]) for k, i in zip(*np.nonzero(mask))} == want


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["reduced", "full"])
def test_initial_guess_holds_the_boundary_conditions(scn_3d1, formulation):
    opts = OCPOptions(variant="const", formulation=formulation, N=8)
    guess = jax.jit(lambda sc: problem.initial_guess(sc, opts))
    wt, p0, prm = guess(scn_3d1)
    w = np.asarray(wt * prm.scales.w)
    assert wt.shape == (9, opts.n) and np.asarray(p0).tolist() == [0.0]
    np.testing.assert_array_equal(w[[0, -1]][:, [0, 2, 4]], [[0, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(w[-1, opts.n_x:], 0.0)
    np.testing.assert_array_equal(w[:, [3, 5, opts.n_x + 1]], 0.0)     # const: f_p constant
    assert float(scn_3d1.fp_min) <= w[0, 1] <= float(scn_3d1.fp_max)
    assert np.all(np.abs(w[:, opts.n_x]) <= float(scn_3d1.jerk_max[0] * prm.scales.T0**3) * (1 + 1e-12))
    if formulation == "full":
        ql, qr = joint_path(scn_3d1, jnp.asarray(w[:, 0]))
        np.testing.assert_allclose(w[:, 6:18], np.concatenate([ql, qr], -1), atol=1e-12)
    again = guess(scn_3d1)[0]
    np.testing.assert_array_equal(again, wt)


def test_scales_follow_the_static_force(scn_3d1):
    opts = OCPOptions()
    T0 = 4.0
    sc = problem.make_scales(scn_3d1, opts, jnp.asarray(T0))
    m, mu, fmax, k1 = (float(a) for a in (scn_3d1.mass, scn_3d1.mu * scn_3d1.safety, scn_3d1.fp_max, scn_3d1.k1))
    F = m * GRAVITY / (2 * mu)
    assert 0.1 * fmax < F < fmax
    jm = np.asarray(scn_3d1.jerk_max)
    np.testing.assert_allclose([float(sc.T0), float(sc.F), float(sc.J0)], [T0, F, T0 * (1 + k1 * F)], rtol=1e-14)
    np.testing.assert_allclose(sc.w, [1, F, 1, F, 4, F, jm[0] * T0**3, jm[1] * T0**3], rtol=1e-14)
    assert float(problem.make_scales(scn_3d1.replace(mass=1e3), opts, jnp.asarray(T0)).F) == fmax
    assert float(problem.make_scales(scn_3d1.replace(mass=1e-3), opts, jnp.asarray(T0)).F) == pytest.approx(0.1 * fmax)
    w_full = problem.make_scales(scn_3d1, OCPOptions(formulation="full"), jnp.asarray(T0)).w
    np.testing.assert_array_equal(w_full, np.concatenate([np.asarray(sc.w)[:6], np.ones(12), np.asarray(sc.w)[6:]]))


@pytest.mark.slow
def test_static_infeasible_is_the_rest_requirement_at_the_ends(scn_3d1):
    need = float(jax.jit(lambda sc: jnp.maximum(friction.required_fp(sc, 0.0, 0.0, 0.0),
                                                friction.required_fp(sc, 1.0, 0.0, 0.0)))(scn_3d1))
    certify = jax.jit(problem.static_infeasible)
    assert not bool(certify(scn_3d1.replace(fp_max=1.001 * need)))
    assert bool(certify(scn_3d1.replace(fp_max=0.999 * need)))


# ---------------------------------------------------------------------------------------
# Multipliers in SI units
# ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_si_multipliers_make_the_si_lagrangian(scn_3d1):
    """With lambda = unscale_multipliers(z), the Lagrangian of the problem written in SI units
    (cost integral, no-slip rows in N, joint-speed ratios, tau-jerks, seconds, tau-state
    defects; each computed here from the model functions) is J0 times the scaled one at a
    point off the dynamics with every row nonzero and random multipliers (a wrong unit on
    any row would show), so a stationary point and its multipliers carry over (the envelope
    derivative of the SI optimum by a row's SI bound is minus its SI multiplier)."""
    N, M, t_e = 4, 2, 6.0
    opts, nlp, prm = _ocp(scn_3d1, variant="vary", N=N, constraint_points=M, feature_pieces=0, T0=5.3)
    sc = prm.scales
    x, u = rest_to_rest(N, t_e, fp=25.0, dfp=2.0)
    wt0, pt = _stage_vectors(x, u, t_e, sc)
    rng = np.random.default_rng(7)
    wt = wt0 + 0.01 * jnp.asarray(rng.normal(size=wt0.shape))        # off the dynamics: defects nonzero
    mult = Multipliers(node_eq=jnp.zeros((N + 1, 0)), node_in=jnp.asarray(rng.uniform(0.5, 2, (N + 1, nlp.m_in))),
                       link_eq=jnp.asarray(rng.normal(size=(N, 6))), link_in=jnp.zeros((N, 0)))
    si = problem.unscale_multipliers(mult, prm, opts)
    assert jax.tree_util.tree_structure(si) == jax.tree_util.tree_structure(mult)
    data = jnp.arange(N + 1)

    def lag_scaled(wt_):
        f, ne, ni, le, li = stages.evaluate(nlp, wt_, pt, data, prm)
        return f + jnp.sum(mult.node_in * ni) + jnp.sum(mult.link_eq * le)

    scn, k1, k2 = scn_3d1, scn_3d1.k1, scn_3d1.k2
    T = jnp.asarray(t_e)
    qmax = jnp.tile(scn.qdot_max, 2)

    def lag_si(wt_):
        w = wt_ * sc.w
        xt, v = w[:, :6], w[:, 6:]
        # instants j/(M N) of each interval (the node itself at the last node), tau-states there
        d = jnp.where(jnp.arange(N + 1)[:, None] == N, 0.0, jnp.arange(M)[None, :] / (M * N))
        zt = problem.propagate(jnp.broadcast_to(xt[:, None, :], (N + 1, M, 6)),
                               jnp.broadcast_to(v[:, None, :], (N + 1, M, 2)), d)             # (N+1, M, 6)
        s, fp, sd, sdd = zt[..., 0], zt[..., 1], zt[..., 2] / T, zt[..., 4] / T**2
        ns = friction.no_slip_constraints(scn, s, sd, sdd, fp, eps=opts.eps)                     # N
        r = arms.joint_speeds_path(scn, s, sd) / qmax
        pts = jnp.concatenate([ns, r - 1, -r - 1], -1).reshape(N + 1, -1)
        jb = scn.jerk_max * T**3
        jerk = jnp.concatenate([v - jb, -v - jb], -1)                                             # tau-jerk
        tmin = jnp.where(jnp.arange(N + 1) == N, T_MIN - T, -sc.T0)[:, None]                      # s
        g_node = jnp.concatenate([pts, jerk, tmin], -1)
        g_link = xt[1:] - problem.propagate(xt[:-1], v[:-1], 1.0 / N)                              # tau-states
        h = T / N
        fpk, fpd, fpdd, ufp = xt[:-1, 1], xt[:-1, 3] / T, xt[:-1, 5] / T**2, v[:-1, 1] / T**3
        cost = jnp.sum(h + k1 * (h * fpk + h**2 / 2 * fpd + h**3 / 6 * fpdd + h**4 / 24 * ufp)
                       + k2 * h * jnp.sum((v[:-1] / T**3) ** 2, -1))
        return cost + jnp.sum(si.node_in * g_node) + jnp.sum(si.link_eq * g_link)

    J0 = float(sc.J0)
    a, b = float(jax.jit(lag_si)(wt)), J0 * float(jax.jit(lag_scaled)(wt))
    assert a == pytest.approx(b, rel=1e-11)
    # the units: a no-slip multiplier per newton is z J0 / F; a defect one per tau-state z J0 / w
    np.testing.assert_allclose(si.node_in[:, 0], mult.node_in[:, 0] * J0 / float(sc.F), rtol=1e-14)
    np.testing.assert_allclose(si.link_eq, mult.link_eq * J0 / np.asarray(sc.w[:6]), rtol=1e-14)


@pytest.mark.slow
def test_full_form_with_the_table_matches_the_exact_path_and_its_derivatives(scn_6d1):
    """Full form, M = 2: with the feature table the link defects and node rows agree with the
    exact path's; the link Jacobian (the RK4's custom JVP over its 16 inputs) matches central
    differences of the defects, and so does a derivative in the table itself. (One value
    program per parameter structure: the full form's programs are slow to compile.)"""
    N, M, t_e = 4, 2, 6.0
    opts = OCPOptions(variant="vary", formulation="full", N=N, constraint_points=M, feature_pieces=128)
    nlp, n = problem.build_nlp(opts), opts.n
    table, pieces = jax.jit(lambda sc: problem.feature_table(sc, opts))(scn_6d1)
    prm_exact = problem.Params(scn=scn_6d1, scales=problem.make_scales(scn_6d1, opts, jnp.asarray(5.0)))
    prm = dataclasses.replace(prm_exact, features=table, pieces=pieces)
    x6, u = rest_to_rest(N, t_e, fp=25.0, dfp=4.0)
    ql, qr = joint_path(scn_6d1, jnp.asarray(x6[:, 0]))
    wt, pt = _stage_vectors(np.concatenate([x6, np.asarray(ql), np.asarray(qr)], -1), u, t_e, prm.scales)
    k = jnp.arange(N + 1)
    ev = jax.jit(lambda w, pr: stages.evaluate(nlp, w, pt, k, pr)[2:4])   # node rows, link defects
    for a, b in zip(ev(wt, prm), ev(wt, prm_exact)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-7)
    rng = np.random.default_rng(3)
    dw = jnp.asarray(rng.normal(size=wt.shape) * 1e-5)
    fd = (ev(wt + dw, prm)[1] - ev(wt - dw, prm)[1]) / 2

    def link_eq(v, kk):
        return nlp.link_fn(v[:n], v[n:2 * n], v[2 * n:], kk, prm)[1]

    Vl = jnp.concatenate([wt[:-1], wt[1:], jnp.broadcast_to(pt, (N, 1))], -1)
    Je = jax.jit(jax.vmap(jax.jacfwd(link_eq)))(Vl, jnp.arange(N))     # through the RK4's custom JVP
    lin = jnp.einsum("kmi,ki->km", Je, jnp.concatenate([dw[:-1], dw[1:], jnp.zeros((N, 1))], -1))
    assert float(jnp.abs(lin[:, 6:]).max()) > 1e-7                     # the q defects move
    np.testing.assert_allclose(lin, fd, rtol=0, atol=1e-9 * max(1.0, float(jnp.abs(lin).max())))
    # a derivative in the table (the scenario's numeric fields reach the plan through it)
    dT = jnp.asarray(rng.normal(size=table.shape)) * 1e-4 * jnp.abs(table).max()
    _, jv = jax.jit(lambda t, v: jax.jvp(lambda a: ev(wt, dataclasses.replace(prm, features=a))[1], (t,), (v,)))(
        table, dT)
    fd_t = (ev(wt, dataclasses.replace(prm, features=table + 1e-3 * dT))[1]
            - ev(wt, dataclasses.replace(prm, features=table - 1e-3 * dT))[1]) / 2e-3
    assert float(jnp.abs(fd_t).max()) > 0
    np.testing.assert_allclose(jv, fd_t, rtol=0, atol=1e-7 * float(jnp.abs(fd_t).max()))


@pytest.mark.slow
def test_rk4_sensitivity_recursion_equals_forward_mode_through_the_rk4():
    """The full form's RK4 derivative (the sensitivity recursion with dJ/dq from six directions
    per arm) against jax.jacfwd through the RK4 itself, on a random table of twists and a
    random non-singular pose, for 0, 1 and 2 sub-steps."""
    rng = np.random.default_rng(7)
    table = jnp.asarray(rng.normal(size=(8, 6, 12)) * 0.3)
    pieces = jnp.asarray(8)
    z = jnp.asarray(np.concatenate([[0.4, 0.9, -0.3, 0.5], [0.3, -1.2, 1.5, -1.8, -1.4, 0.2],
                                    [-0.4, -1.9, -1.3, -1.1, 1.6, 0.1]]))
    for steps in (0, 1, 2):
        def core(z_):
            return integrator._rk4_table_core(table, pieces, z_, 2, 5, steps)

        y, J = jax.jit(lambda z_: integrator._rk4_table_sensitivity(table, pieces, z_, 2, 5, steps))(z)
        np.testing.assert_allclose(y, core(z), rtol=0, atol=1e-15)
        Jf = jax.jit(jax.jacfwd(core))(z)
        if steps:
            assert float(jnp.abs(Jf[-1, :, :4]).max()) > 1e-2      # the s-jet moves q
        np.testing.assert_allclose(J, Jf, rtol=0, atol=1e-13 * float(jnp.abs(Jf).max()))
