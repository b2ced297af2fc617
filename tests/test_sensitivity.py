"""The differentiable solve (issue 15): implicit derivatives of the optimum against central
finite differences of tight re-solves, the envelope theorem, forward against reverse mode,
vmap, the structured KKT solve against a dense one, degenerate and non-converged points, the
command line. One bundled scenario at small N so that the file runs in minutes on 2 cores."""

from __future__ import annotations

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp import problem, sensitivity
from jaxgrasp.nlp import implicit
from jaxgrasp.nlp.stages import evaluate
from jaxgrasp.planner import timed_solve
from jaxgrasp.problem import OCPOptions
from jaxgrasp.solver import SolverConfig, Status

from conftest import resolved

OPTS = OCPOptions(variant="const", N=20, constraint_points=1)
OPTS_VARY = dataclasses.replace(OPTS, variant="vary")
TIGHT = SolverConfig(tol_primal=1e-10, tol_dual=1e-8, tol_compl=1e-10, max_outer=200)
"""Tight tolerances: the finite differences divide the re-solves' error by the step."""
CP = "path.position.2.1"
"""One interior control point coordinate of 3D1 (y of control point 2)."""


def _solve(scn, cfg=TIGHT, opts=OPTS):
    sol, _, _ = timed_solve(scn, opts, cfg)
    return sol


def _base(scn, opts=OPTS):
    sol = _solve(scn, opts=opts)
    assert sol.converged, sol.message
    vals, grads, env, deg = jax.device_get(sensitivity.gradients_at(sol))
    return scn, sol, vals, grads, env, deg


@pytest.fixture(scope="module")
def base():
    return _base(resolved("3D1"))


@pytest.fixture(scope="module")
def base_vary():
    """3D1 vary: f_p(t) follows the friction need, so t_e* depends on mu (in const the joint
    speeds and jerk set t_e* alone and friction sets the one f_p: dt_e*/dmu = 0 there)."""
    return _base(resolved("3D1"), OPTS_VARY)


def _grad(base, fig: str, name: str) -> float:
    scn, _, _, grads, _, _ = base
    i = sensitivity.FIGURES.index(fig)
    return sensitivity.contract({f: np.asarray(v)[i] for f, v in grads.items()}, name, scn)


def _perturbed(scn, name: str, value: float):
    field, idx = sensitivity.field_index(name, scn)
    arr = np.array(getattr(scn, field), dtype=float)
    if idx is None:
        arr[...] = value
    else:
        arr[idx] = value
    return scn.replace(**{field: arr})


def _value(scn, name):
    field, idx = sensitivity.field_index(name, scn)
    arr = np.asarray(getattr(scn, field))
    return float(arr if idx is None else arr[idx])


@functools.lru_cache(maxsize=None)
def _warm_program(opts):
    """Re-solve from a solved point (same local optimum; the solver's PHR phase restarts there
    when PBM does not reach the tight tolerance) and return the figures: one program per variant."""
    def run(scn, warm):
        point = sensitivity.solve_point(scn, opts, TIGHT, warm)
        nlp = problem.build_nlp(opts)
        fixed = jnp.asarray(problem.fixed_mask(opts))
        data = jnp.arange(opts.N + 1)
        prm = sensitivity.solver_params(scn, opts, point.scales)
        # the base point's active set, kept: the re-solve polished to its KKT point (the solver's
        # tolerance leaves t_e* uncertain at ~1e-7 s in vary, too coarse for a 1e-4 step)
        active = implicit.active_set(nlp, warm.w, warm.p, warm.mult, data, prm)
        w, p, mult, _ = implicit.newton_polish(nlp, point.w, point.p, point.mult, fixed, data, prm, active)
        r = implicit.kkt_residual(nlp, w, p, mult, data, prm, active)
        res = jnp.max(jnp.stack([jnp.max(jnp.abs(x * m)) for x, m in zip(r, (1.0 - fixed, 1.0, 1.0, 1.0))]))
        _, _, ni, _, li = evaluate(nlp, w, p, data, prm)
        # the active set did not change in the step: inactive rows feasible, active multipliers >= 0
        same = (jnp.all(ni * (1 - active.node_in) <= 1e-9) & jnp.all(mult.node_in * active.node_in >= 0)
                & jnp.all(li * (1 - active.link_in) <= 1e-9))
        out = sensitivity._figures(nlp, w, p, prm, opts, point.status)
        return point.status, res, same, jnp.stack([getattr(out, k) for k in sensitivity.FIGURES])

    return jax.jit(run)


def _central(base, name: str, rel: float, fig: str):
    scn, sol = base[0], base[1]
    warm = sensitivity.plan_point(sol)
    x0 = _value(scn, name)
    h = rel * max(abs(x0), 1.0)
    out = []
    for sgn in (1.0, -1.0):
        status, res, same, figs = jax.device_get(_warm_program(sol.options)(
            _perturbed(scn, name, x0 + sgn * h).unlabelled(), warm))
        # a re-solve that stops at its iteration limit near the point (3D1 const at com_offset.0 - 1e-5 m
        # does, at these tight tolerances) is accepted only if the Newton polish reaches the KKT point
        assert int(status) in (Status.CONVERGED, Status.MAX_ITERATIONS), (name, sgn, Status(int(status)).message)
        assert float(res) <= 1e-11 and bool(same), (name, sgn, Status(int(status)).label, float(res), bool(same))
        out.append(float(figs[sensitivity.FIGURES.index(fig)]))
    return (out[0] - out[1]) / (2 * h)


# 3D1 const has a neighbouring local optimum in com_offset.0 (a step of -1e-4 m re-solves onto it,
# t_e* 4.836 s against 4.903 s; the polished KKT check refuses it): its step is 1e-5 m
@pytest.mark.parametrize("which,fig,name,rel", [
    ("base_vary", "t_e", "mu", 1e-4), ("base", "objective", "mass", 1e-4), ("base", "objective", "com_offset.0", 1e-5),
    ("base", "t_e", CP, 1e-4), ("base_vary", "objective", "mass", 1e-4), ("base_vary", "t_e", CP, 1e-4)])
def test_against_finite_differences(request, which, fig, name, rel):
    """Issue 15: relative agreement <= 1e-3 with central differences of re-solves."""
    base = request.getfixturevalue(which)
    fd = _central(base, name, rel, fig)
    ift = _grad(base, fig, name)
    print(f"{which} d{fig}/d{name}: implicit {ift:.10g}, central differences {fd:.10g}, "
          f"relative difference {abs(ift - fd) / abs(fd):.2e}")
    assert np.isfinite(ift)
    assert abs(ift - fd) <= 1e-3 * abs(fd) + 1e-9, (fig, name, ift, fd)


@pytest.mark.parametrize("which", ["base", "base_vary"])
def test_envelope_theorem(request, which):
    """dJ*/dθ = ∂L/∂θ at (x*, λ*) (one reverse pass of the Lagrangian) against the implicit route."""
    base = request.getfixturevalue(which)
    scn, _, _, _, env, _ = base
    for name in ("mu", "mass", "com_offset.0", "k1", "fp_max", "qdot_max", "jerk_max.0", CP, "path.euler_xyz.3.0"):
        ift = _grad(base, "objective", name)
        e = sensitivity.contract(env, name, scn)
        print(f"{which} dJ/d{name}: implicit {ift:.10g}, envelope {e:.10g}")
        assert abs(ift - e) <= 1e-5 * max(abs(e), 1e-3), (name, ift, e)


NON_GEOMETRIC = ("mu", "safety", "pad_radius", "qdot_max", "fp_min", "fp_max", "jerk_max", "k1", "k2")
"""Fields the feature table does not read: tangents along them need no derivative of the IK."""


def test_forward_and_reverse_agree(base):
    """jvp along a random direction of the non-geometric fields = the reverse gradient dotted
    with it, to 1e-8 (the table's own forward and reverse passes are plain JAX autodiff)."""
    scn, sol, vals, grads, _, _ = base
    point = sensitivity.plan_point(sol)
    scn_u = scn.unlabelled()
    prm = sensitivity.solver_params(scn_u, OPTS, point.scales)
    rng = np.random.default_rng(0)
    tan = {f: rng.normal(size=np.shape(getattr(scn, f))) * 1e-2 for f in NON_GEOMETRIC}
    dprm = sensitivity.params_tangent(prm, tan)

    def figs(prm_):
        nlp = problem.build_nlp(OPTS)
        fixed = jnp.asarray(problem.fixed_mask(OPTS))
        data = jnp.arange(OPTS.N + 1)
        active = implicit.active_set(nlp, point.w, point.p, point.mult, data, jax.lax.stop_gradient(prm_))
        w, p = implicit.implicit_point(nlp, point.w, point.p, point.mult, point.status, fixed, data, prm_, active)
        out = sensitivity._figures(nlp, w, p, prm_, OPTS, point.status)
        return jnp.stack([getattr(out, k) for k in sensitivity.FIGURES])

    _, jv = jax.jit(lambda a, b: jax.jvp(figs, (a,), (b,)))(prm, dprm)
    for i in range(len(sensitivity.FIGURES)):
        rev = sum(float(np.sum(np.asarray(grads[f])[i] * tan[f])) for f in NON_GEOMETRIC)
        assert abs(float(jv[i]) - rev) <= 1e-8 * max(abs(rev), 1.0), (sensitivity.FIGURES[i], float(jv[i]), rev)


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
        ref = float(np.asarray(jax.device_get(sensitivity.gradients_at(sol))[1]["mu"])[
            sensitivity.FIGURES.index("objective")])
        assert abs(float(vals[k]) - float(sol.objective)) <= 1e-8 * float(sol.objective)
        assert abs(float(grads[k]) - ref) <= 1e-6 * abs(ref), (k, float(grads[k]), ref)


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
        dprm = sensitivity.params_tangent(prm, {"mu": 1.0, "k1": 0.3})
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


def test_degeneracy_report(base):
    scn, sol, _, _, _, _ = base
    rep = sensitivity.degeneracy(sol)
    assert rep["count"] >= 0 and rep["active_rows"] > 0
    assert isinstance(rep["closest"]["row"], str) and rep["closest"]["margin"] >= 0.0
    names = {sensitivity.row_name(OPTS, 0, 3, i)["row"] for i in range(OPTS.constraint_points * 34 + 5)}
    assert {"cone_left", "joint_right_6_neg", "jerk_s_pos", "t_min"} <= names


def test_not_converged_gives_nan_and_status(base):
    scn = base[0]
    sol = _solve(scn, dataclasses.replace(TIGHT, max_outer=1))
    assert sol.status_enum != Status.CONVERGED
    vals, grads, _, _ = jax.device_get(sensitivity.gradients_at(sol))
    assert np.all(np.isnan(np.asarray(grads["mu"])))
    rec = sensitivity.sensitivity_record(scn, OPTS, ["mu"], sol=sol)
    assert rec["status"] == sol.status_enum.label and np.isnan(rec["t_e"]["mu"])


def test_field_names(base):
    """Every numeric key the sweep accepts is accepted; static and unknown ones are one-line errors."""
    from jaxgrasp import sweep

    scn = base[0]
    for key in sweep.valid_keys():
        if key in sweep.OPTION_KEYS:
            continue
        sensitivity.field_index(key.replace(".I.J", ".1.2"), scn)
    for bad, word in (("N", "static"), ("degree", "static"), ("viscosity", "unknown"), ("mu.3", "mu"),
                      ("path.position.99.0", "out of range")):
        with pytest.raises(ValueError, match=word) as exc:
            sensitivity.field_index(bad, scn)
        assert bad.split(".")[0] in str(exc.value) and "\n" not in str(exc.value)


def test_command_line(base, tmp_path, capsys):
    from jaxgrasp import solve

    out = tmp_path / "plan.json"
    rc = solve.main(["3D1", "--N", "20", "--node-only", "--sensitivity", "mu,mass,com_offset.0", "--json", str(out)])
    assert rc in (0, 1)
    rec = json.loads(out.read_text())["sensitivity"]
    assert set(rec["t_e"]) == {"mu", "mass", "com_offset.0"}
    assert {"t_e", "objective", "degenerate", "objective_envelope", "kkt_residual"} <= set(rec)
    rc = solve.main(["3D1", "--N", "20", "--sensitivity", "mu,N"])
    assert rc == 2
    assert "N: a static field" in capsys.readouterr().err
