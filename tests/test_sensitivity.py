"""The differentiable solve: the envelope theorem, forward against reverse mode,
vmap, the structured KKT solve against a dense one, degenerate and non-converged points, the
command line. One bundled scenario at small N so that the file runs in minutes on 2 cores;
the finite-difference checks are test_sensitivity_fd_3d1.py and test_sensitivity_fd_6d2.py."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.ocp import problem
from jaxgrasp.planning import sensitivity
from jaxgrasp.planning import sensitivity_report
from jaxgrasp.nlp import implicit
from jaxgrasp.nlp import SolverConfig, Status

from conftest import resolved

from sens_fd import CP, OPTS, OPTS_VARY, TIGHT, base_point
from sens_fd import implicit_grad as _grad
from sens_fd import solve as _solve


@pytest.fixture(scope="module")
def base():
    return base_point(resolved("3D1"))


@pytest.fixture(scope="module")
def base_vary():
    """3D1 vary: f_p(t) follows the friction need, so t_e* depends on mu (in const the joint
    speeds and jerk set t_e* alone and friction sets the one f_p: dt_e*/dmu = 0 there)."""
    return base_point(resolved("3D1"), OPTS_VARY)


@pytest.mark.slow
@pytest.mark.parametrize("which", ["base", "base_vary"])
def test_envelope_theorem(request, which):
    """dJ*/dθ = ∂L/∂θ at (x*, λ*) (one reverse pass of the Lagrangian) against the implicit route."""
    base = request.getfixturevalue(which)
    scn, _, _, _, env, _ = base
    for name in ("mu", "mass", "com_offset.0", "k1", "fp_max", "qdot_max", "jerk_max.0", CP, "path.euler_xyz.3.0"):
        ift = _grad(base, "objective", name)
        e = sensitivity_report.contract(env, name, scn)
        print(f"{which} dJ/d{name}: implicit {ift:.10g}, envelope {e:.10g}")
        assert abs(ift - e) <= 1e-5 * max(abs(e), 1e-3), (name, ift, e)


NON_GEOMETRIC = ("mu", "safety", "pad_radius", "qdot_max", "fp_min", "fp_max", "jerk_max", "k1", "k2")
"""Fields the feature table does not read: tangents along them need no derivative of the IK."""


@pytest.mark.slow
def test_forward_and_reverse_agree(base):
    """jvp along a random direction of the non-geometric fields = the reverse gradient dotted
    with it, to 1e-8 (the table's own forward and reverse passes are plain JAX autodiff)."""
    scn, sol, vals, grads, _, _ = base
    point = sensitivity.plan_point(sol)
    scn_u = scn.unlabelled()
    prm = sensitivity.solver_params(scn_u, OPTS, point.scales)
    rng = np.random.default_rng(0)
    tan = {f: rng.normal(size=np.shape(getattr(scn, f))) * 1e-2 for f in NON_GEOMETRIC}
    dprm = sensitivity_report.params_tangent(prm, tan)

    def figs(prm_):
        nlp = problem.build_nlp(OPTS)
        fixed = jnp.asarray(problem.fixed_mask(OPTS))
        data = jnp.arange(OPTS.N + 1)
        active = implicit.active_set(nlp, point.w, point.p, point.mult, data, jax.lax.stop_gradient(prm_))
        w, p = implicit.implicit_point(nlp, point.w, point.p, point.mult, point.status, fixed, data, prm_, active)
        out = sensitivity._figures(nlp, w, p, prm_, OPTS, point.status)
        return jnp.stack([getattr(out, k) for k in sensitivity_report.FIGURES])

    _, jv = jax.jit(lambda a, b: jax.jvp(figs, (a,), (b,)))(prm, dprm)
    for i in range(len(sensitivity_report.FIGURES)):
        rev = sum(float(np.sum(np.asarray(grads[f])[i] * tan[f])) for f in NON_GEOMETRIC)
        assert abs(float(jv[i]) - rev) <= 1e-8 * max(abs(rev), 1.0), (sensitivity_report.FIGURES[i], float(jv[i]), rev)


@pytest.mark.slow
def test_vmap_over_two_mu(base):
    """One vmapped program: dJ*/dmu of the whole differentiable solve (set-up, solver, implicit
    derivative) at two mu values, each equal to that of the single plan solved by the planner."""
    scn = base[0]
    scn_u = scn.unlabelled()
    mus = jnp.array([float(scn.mu), float(scn.mu) * 1.05])
    cfg = SolverConfig()

    def objective(mu):
        return sensitivity.plan_outputs(scn_u.replace(mu=mu), OPTS, cfg).objective

    vals, grads = jax.device_get(jax.jit(jax.vmap(jax.value_and_grad(objective)))(mus))
    for k in range(2):
        sol = _solve(scn.replace(mu=mus[k]), cfg)
        ref = float(np.asarray(jax.device_get(sensitivity_report.gradients_at(sol))[1]["mu"])[
            sensitivity_report.FIGURES.index("objective")])
        assert abs(float(vals[k]) - float(sol.objective)) <= 1e-8 * float(sol.objective)
        assert abs(float(grads[k]) - ref) <= 1e-6 * abs(ref), (k, float(grads[k]), ref)


@pytest.mark.slow
def test_structured_solve_against_dense(base):
    """The refinement on the banded penalty-regularised system solves the same KKT system as a
    dense solve of it (free variables and active rows), to tight tolerance."""
    scn, sol, _, _, _, deg = base
    assert float(deg["kkt_residual"]) <= 1e-10
    point = sensitivity.plan_point(sol)
    scn_u = scn.unlabelled()

    @jax.jit
    def run(point):
        nlp = problem.build_nlp(OPTS)
        fixed = jnp.asarray(problem.fixed_mask(OPTS))
        data = jnp.arange(OPTS.N + 1)
        prm = sensitivity.solver_params(scn_u, OPTS, point.scales)
        active = implicit.active_set(nlp, point.w, point.p, point.mult, data, prm)
        mult = implicit.active_multipliers(point.mult, active)
        sysk = implicit.kkt_system(nlp, point.w, point.p, mult, fixed, data, prm, active)
        dprm = sensitivity_report.params_tangent(prm, {"mu": 1.0, "k1": 0.3})
        rhs = implicit.parametric_rhs(nlp, point.w, point.p, mult, data, prm, active, dprm)
        return sysk, active, rhs, implicit.solve_kkt(sysk, *rhs, 5), implicit.dense_kkt(sysk)

    nlp = problem.build_nlp(OPTS)
    sysk, active, (a_w, a_p, b_n, b_l), (dw, dp, ln, ll, res), K = jax.device_get(run(point))
    assert float(res) <= 1e-10
    rhs = -np.concatenate([np.asarray(a).reshape(-1) * m for a, m in
                           ((a_w, np.asarray(sysk.free_w).reshape(-1)), (a_p, 1.0), (b_n, 1.0), (b_l, 1.0))])
    # keep the free variables and the rows that are active (nonzero Jacobian rows)
    keep_x = np.concatenate([np.asarray(sysk.free_w).reshape(-1) > 0, np.ones(sysk.free_p.size, bool)])
    rows_n = np.concatenate([np.ones((OPTS.N + 1, nlp.m_eq)), np.asarray(active.node_in)], 1).reshape(-1) > 0
    rows_l = np.concatenate([np.ones((OPTS.N, nlp.l_eq)), np.asarray(active.link_in)], 1).reshape(-1) > 0
    keep = np.concatenate([keep_x, rows_n, rows_l])
    Kr = K[np.ix_(keep, keep)]
    z = np.linalg.lstsq(Kr, rhs[keep], rcond=None)[0]
    dx_dense = z[:keep_x.sum()]
    dx = np.concatenate([np.asarray(dw).reshape(-1), np.asarray(dp)])[keep_x]
    assert np.max(np.abs(dx - dx_dense)) <= 1e-8 * np.max(np.abs(dx_dense))


@pytest.mark.slow
def test_degeneracy_report(base):
    scn, sol, _, _, _, _ = base
    rep = sensitivity_report.degeneracy(sol)
    assert rep["count"] >= 0 and rep["active_rows"] > 0
    assert isinstance(rep["closest"]["row"], str) and rep["closest"]["margin"] >= 0.0
    names = {sensitivity_report.row_name(OPTS, 0, 3, i)["row"] for i in range(OPTS.constraint_points * 34 + 5)}
    assert {"cone_left", "joint_right_6_neg", "jerk_s_pos", "t_min"} <= names


def test_not_converged_gives_nan_and_status(base):
    scn = base[0]
    sol = _solve(scn, dataclasses.replace(TIGHT, max_outer=1))
    assert sol.status_enum != Status.CONVERGED
    vals, grads, _, _ = jax.device_get(sensitivity_report.gradients_at(sol))
    assert np.all(np.isnan(np.asarray(grads["mu"])))
    rec = sensitivity_report.sensitivity_record(scn, OPTS, ["mu"], sol=sol)
    assert rec["status"] == sol.status_enum.label and np.isnan(rec["t_e"]["mu"])


def test_field_names(base):
    """Every numeric key the sweep accepts is accepted; static and unknown ones are one-line errors."""
    from jaxgrasp.studies.sweep import run as sweep

    scn = base[0]
    for key in sweep.valid_keys():
        if key in sweep.OPTION_KEYS:
            continue
        sensitivity_report.field_index(key.replace(".I.J", ".1.2"), scn)
    for bad, word in (("N", "static"), ("degree", "static"), ("viscosity", "unknown"), ("mu.3", "mu"),
                      ("path.position.99.0", "out of range")):
        with pytest.raises(ValueError, match=word) as exc:
            sensitivity_report.field_index(bad, scn)
        assert bad.split(".")[0] in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.slow
def test_command_line(base, tmp_path, capsys):
    from jaxgrasp.cli import solve

    out = tmp_path / "plan.json"
    rc = solve.main(["3D1", "--N", "20", "--node-only", "--sensitivity", "mu,mass,com_offset.0", "--json", str(out)])
    assert rc in (0, 1)
    rec = json.loads(out.read_text())["sensitivity"]
    assert set(rec["t_e"]) == {"mu", "mass", "com_offset.0"}
    assert {"t_e", "objective", "degenerate", "objective_envelope", "kkt_residual"} <= set(rec)
    rc = solve.main(["3D1", "--N", "20", "--sensitivity", "mu,N"])
    assert rc == 2
    assert "N: a static field" in capsys.readouterr().err
