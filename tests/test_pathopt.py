"""Path optimisation through the differentiable solve: at small N, a few L-BFGS and Adam
steps lower t_e* with the end poses and tangents fixed and every plan converged; the penalty
sees the IK margins; a path off the branch stops the run with a message; the command line writes
the scenario, the history and the plot."""

from __future__ import annotations

import dataclasses
import json

import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.studies import pathopt
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import load_scenario
from jaxgrasp.cli import pathopt as pathopt_cli

from conftest import resolved

pytestmark = pytest.mark.slow

OPTS = OCPOptions(variant="const", N=10, constraint_points=1)


@pytest.mark.parametrize("optimiser", ["lbfgs", "adam"])
def test_steps_lower_t_e_and_keep_the_ends(optimiser):
    scn = resolved("3D1")
    # Adam at its 1 mm steps (its sign-like first step at 2 mm reaches a slower local optimum here)
    config = pathopt.PathOptConfig(steps=2, optimiser=optimiser, lr=5e-3 if optimiser == "lbfgs" else 1e-3)
    res = pathopt.optimise(scn, OPTS, config, log=lambda m: None)
    acc = [h for h in res.history if h["accepted"]]
    assert len(acc) == 3 and all(h["status"] == "converged" for h in acc), res.history
    assert res.t_e_best < res.t_e_start and acc[-1]["value"] < acc[0]["value"], res.history
    P0, P1 = np.asarray(scn.position), np.asarray(res.scenario.position)
    assert np.array_equal(P0[[0, 1, -2, -1]], P1[[0, 1, -2, -1]]) and not np.array_equal(P0, P1)
    assert np.array_equal(np.asarray(scn.euler_xyz)[[0, 1, -2, -1]], np.asarray(res.scenario.euler_xyz)[[0, 1, -2, -1]])


def test_penalty_sees_singularity_and_joint_range():
    scn = resolved("3D1")
    assert float(pathopt.reach_penalty(scn)) == 0.0
    floor = pathopt.SIGMA_FLOOR
    try:
        pathopt.SIGMA_FLOOR = 10.0  # every pose closer than this to a singularity: penalised
        assert float(pathopt.reach_penalty(scn)) > 0.0
    finally:
        pathopt.SIGMA_FLOOR = floor


def test_a_path_off_the_branch_stops_with_a_message(monkeypatch):
    scn = resolved("3D1")
    theta = pathopt.interior(scn)
    far = theta.at[0, :, 0].add(2.0)  # 2 m away in x: out of reach
    why = pathopt._branch_problem(scn, scn.unlabelled(), far)
    assert why is not None and "IK" in why
    assert pathopt._branch_problem(scn, scn.unlabelled(), theta) is None
    # the run stops on such a path with that message (every candidate refused here)
    monkeypatch.setattr(pathopt, "_branch_problem", lambda *a: "the next path would switch the IK branch (test)")
    res = pathopt.optimise(scn, OPTS, pathopt.PathOptConfig(steps=3, optimiser="adam"), log=lambda m: None)
    assert "would switch the IK branch" in res.stop and len(res.history) == 1
    assert np.array_equal(np.asarray(res.scenario.position), np.asarray(scn.position))


def test_too_few_control_points_is_an_error():
    scn = resolved("3D1")
    short = dataclasses.replace(scn, position=jnp.asarray(scn.position)[:4], euler_xyz=jnp.asarray(scn.euler_xyz)[:4])
    with pytest.raises(ValueError, match="path.position has 4 control points"):
        pathopt.interior(short)
    with pytest.raises(ValueError, match="optimiser = 'sgd'"):
        pathopt.PathOptConfig(optimiser="sgd")


def test_command_line(tmp_path, capsys):
    rc = pathopt_cli.main(["3D1", "--steps", "1", "--N", "10", "--points", "1", "--out", str(tmp_path)])
    assert rc == 0
    back = load_scenario(tmp_path / "3D1-opt.toml")
    assert back.n_ctrl == 10 and back.name == "3D1-opt"
    hist = json.loads((tmp_path / "history.json").read_text())
    assert hist["N"] == 10 and hist["history"][0]["accepted"] and hist["t_e_best"] <= hist["t_e_start"]
    assert (tmp_path / "path.png").stat().st_size > 0
    assert "t_e*" in capsys.readouterr().out
    assert pathopt_cli.main(["3D1", "--lr", "-1"]) == 2
    assert "lr = -1" in capsys.readouterr().err
