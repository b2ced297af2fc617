"""The one plan type (jaxgrasp.ocp.plan.Plan): its status vocabulary, its JSON
(the keys of the files written before it, which still load), the round trip, the record of a
problem without motion, what the rollout takes from it, and the JAX pytree it is."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgrasp  # noqa: F401  (float64)
from jaxgrasp.ocp.limits import IPOPT_STATUS
from jaxgrasp.nlp import Status
from jaxgrasp.ocp.plan import METRIC_KEYS, STATUSES, Plan, PlanStatus
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.sim.plan import as_plan

from conftest import plan_json

# The keys of a plan JSON as python -m jaxgrasp.solve --json wrote it before the Plan type
# (jaxgrasp.ocp.plan.plan_record of commit 6862a6a), for the JAX solver.
LEGACY_KEYS = ["scenario", "source", "solver", "jaxgrasp", "variant", "formulation", "N", "constraint_points",
               "status", "message", *METRIC_KEYS, "violations", "iterations", "solve_time_s", "compile_time_s",
               "t", "s", "s_dot", "s_ddot", "f_p", "fp_dot", "fp_ddot", "q_left", "q_right", "u",
               "solver_options", "phase", "outer_iterations", "inner_iterations", "residuals"]


def _plan(formulation="reduced", N=4, seed=0) -> Plan:
    """A plan of known numbers (not a solution: the JSON does not care)."""
    rng = np.random.default_rng(seed)
    nx = 6 if formulation == "reduced" else 18
    x = rng.normal(size=(N + 1, nx))
    joints = x[:, 6:] if formulation == "full" else rng.normal(size=(N + 1, 12))
    opts = OCPOptions(variant="vary", formulation=formulation, N=N, constraint_points=2)
    metrics = {k: float(v) for k, v in zip(METRIC_KEYS, rng.uniform(1, 2, len(METRIC_KEYS)))}
    metrics["t_e"] = 4.5
    return Plan(t_e=4.5, x=x, u=rng.normal(size=(N, 2)), objective=metrics["objective"], scenario="3D1",
                source="3D1.toml", solver="jax", options=opts, status="converged", message="converged: KKT",
                iterations=17, solve_time_s=0.25, compile_time_s=12.0, joints=joints, metrics=metrics,
                violations={"torsion": 0.0, "joint_speed": 1e-4},
                solver_options={"ocp": {"variant": "vary", "formulation": formulation, "N": N,
                                        "constraint_points": 2, "eps": 1e-3, "feature_pieces": 256},
                                "solver": {"tol_primal": 1e-8}},
                provenance={"jaxgrasp_version": "0", "git_commit": "abc"},
                details={"phase": "pbm", "outer_iterations": 3, "inner_iterations": 17,
                         "residuals": {"primal": 1e-9, "dual": 1e-8, "compl": 1e-9}})


def test_one_status_vocabulary():
    """The solver's Status names and IPOPT's mapped statuses are all plan statuses."""
    for st in Status:
        assert PlanStatus.of(st).value == st.label
    assert set(IPOPT_STATUS.values()) | {"failed"} <= STATUSES
    assert "converged_unverified" in STATUSES
    with pytest.raises(ValueError, match="status 'solved'"):
        Plan(t_e=1.0, x=None, u=None, status="solved")


def test_json_has_the_legacy_keys_and_round_trips():
    plan = _plan()
    rec = plan.to_json()
    assert list(rec) == LEGACY_KEYS
    text = json.dumps(rec)
    again = Plan.from_json(json.loads(text))
    assert json.dumps(again.to_json()) == text
    for k in ("t_e", "objective", "scenario", "status", "iterations", "options", "metrics", "violations",
              "details", "provenance"):
        assert getattr(again, k) == getattr(plan, k), k
    np.testing.assert_array_equal(again.x, plan.x)
    np.testing.assert_array_equal(again.joints, plan.joints)
    np.testing.assert_allclose(rec["t"], 4.5 * np.arange(5) / 4, rtol=0, atol=0)


def test_full_formulation_states_come_back_with_the_joints():
    plan = _plan("full")
    again = Plan.from_json(json.loads(json.dumps(plan.to_json())))
    assert again.x.shape == (5, 18)
    np.testing.assert_array_equal(again.x, plan.x)


def test_a_minimal_record_and_one_without_motion():
    """The node keys alone load (options from their length); a certified-infeasible record
    loads without motion and the rollout refuses it by name."""
    x = np.zeros((4, 6))
    x[:, 0] = np.linspace(0, 1, 4)
    plan = Plan.from_json(plan_json(x, 2.0))
    assert plan.t_e == 2.0 and plan.options.N == 3 and plan.status == "converged" and plan.joints is None
    rec = {"scenario": "3D1", "status": "infeasible", "message": "infeasible by the static certificate",
           "certificate": {"pad": "left"}}
    none = Plan.from_json(rec)
    assert none.x is None and none.details == {"certificate": {"pad": "left"}}
    assert "t" not in none.to_json() and none.to_json()["certificate"] == {"pad": "left"}
    with pytest.raises(ValueError, match="missing keys"):
        as_plan(rec)
    with pytest.raises(ValueError, match="differ in length"):
        Plan.from_json(dict(plan_json(x, 2.0), s=[0.0, 1.0]))


def test_the_rollout_takes_the_motion_and_it_is_a_pytree():
    plan = _plan()
    motion = as_plan(plan)
    assert isinstance(motion, Plan) and motion.x.shape == (5, 6) and motion.status is None
    np.testing.assert_array_equal(np.asarray(motion.x), plan.x[:, :6])
    assert jax.tree_util.tree_leaves(motion)[0] is motion.t_e and len(jax.tree_util.tree_leaves(motion)) == 3
    # one compiled function for every motion of one N, and a vmap over stacked motions
    f = jax.jit(lambda p: p.t_e * jnp.sum(p.x) + jnp.sum(p.u))
    np.testing.assert_allclose(float(f(motion)), 4.5 * plan.x[:, :6].sum() + plan.u.sum())
    two = Plan(*(jnp.stack([getattr(m, k) for m in (motion, as_plan(_plan(seed=1)))]) for k in ("t_e", "x", "u")))
    assert jax.vmap(f)(two).shape == (2,)


def test_from_solution_maps_the_fields():
    """Solution.to_plan's mapping, on a stand-in with the fields it reads."""
    from types import SimpleNamespace

    from jaxgrasp.model.scenario import bundled_path, load_scenario

    scn = load_scenario(bundled_path("3D1"))
    opts = OCPOptions(N=3)
    sol = SimpleNamespace(params=SimpleNamespace(scn=scn), options=opts, t_e=np.float64(4.0),
                          x=np.ones((4, 6)), u=np.zeros((3, 2)), objective=np.float64(9.0),
                          residuals=SimpleNamespace(primal=1e-9, dual=2e-9, compl=3e-9), pbm=np.bool_(True),
                          outer_iterations=np.int32(2), inner_iterations=np.int32(11),
                          status_enum=Status.MAX_ITERATIONS, message=Status.MAX_ITERATIONS.message)
    plan = Plan.from_solution(sol, solve_time_s=0.5)
    assert (plan.status, plan.iterations, plan.t_e, plan.objective) == ("max_iterations", 11, 4.0, 9.0)
    assert plan.scenario == scn.name and plan.solver == "jax" and plan.details["phase"] == "pbm"
    assert plan.to_json()["residuals"] == {"primal": 1e-9, "dual": 2e-9, "compl": 3e-9}


def test_a_plan_file_written_before_the_plan_type_loads_and_rewrites_the_same():
    """tests/data/plan_3D1_vary_N20_6862a6a.json: ``python -m jaxgrasp.solve 3D1 --variant vary
    --N 20 --json`` run on commit 6862a6a (the JSON of the old plan_record)."""
    from pathlib import Path

    from jaxgrasp.model.scenario import bundled_path, load_scenario
    from jaxgrasp.sim.plan import plan_mismatches, read_plan_json

    rec = read_plan_json(Path(__file__).parent / "data" / "plan_3D1_vary_N20_6862a6a.json")
    plan = Plan.from_json(rec)
    assert json.loads(json.dumps(plan.to_json())) == rec
    assert plan.status == "converged_unverified" and plan.solver == "jax" and plan.options.variant == "vary"
    assert plan.x.shape == (21, 6) and plan.joints.shape == (21, 12) and plan.metrics["t_e"] == plan.t_e
    assert plan.details["phase"] in ("pbm", "phr") and plan.details["residuals"]["primal"] >= 0
    assert plan_mismatches(plan, load_scenario(bundled_path("3D1"))) == [
        "the plan's status is 'converged_unverified', not 'converged'"]
    motion = as_plan(rec)
    np.testing.assert_array_equal(np.asarray(motion.x), np.stack([rec[k] for k in
                                                                  ("s", "f_p", "s_dot", "fp_dot", "s_ddot", "fp_ddot")], -1))
