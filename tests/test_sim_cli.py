"""python -m jaxgrasp.rollout (jaxgrasp.cli.rollout): the JSON it writes, the plans it refuses
before any simulation, and the one-line error without the [sim] extra.
"""

from __future__ import annotations

import pytest
import json

import numpy as np

from jaxgrasp import rollout as ro
from jaxgrasp.model.scenario import bundled_path

from conftest import plan_json, run_without

@pytest.mark.slow
def test_cli_writes_the_json_keys(tmp_path):
    """python -m jaxgrasp.rollout SCENARIO --plan PLAN.json --json OUT.json (short static
    plan: the 3-s squeeze-up, 0.3 s of hold)."""
    N = 4
    x = np.zeros((N + 1, 6))
    x[:, 1] = 24.69
    rec = plan_json(x, 0.3)
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(rec))
    out = tmp_path / "out.json"
    assert ro.main([str(bundled_path("3D1")), "--plan", str(plan), "--json", str(out)]) == 0
    got = json.loads(out.read_text())
    for k in ("slip_max_mm", "rot_slip_max_deg", "track_err_max_mm", "eps_l_max", "eps_l_med",
              "eps_r_max", "eps_r_med", "slip_started_s"):
        assert k in got
    assert got["slip_started_s"] is None and got["slip_max_mm"] < 0.5
    assert ro.main([str(bundled_path("3D1")), "--plan", str(tmp_path / "missing.json")]) == 2


# ---------------------------------------------------------------------------------------
# Plan checks of the command line: each refused before any simulation
# ---------------------------------------------------------------------------------------


def _static_plan_file(tmp_path, **changes):
    N = 4
    x = np.zeros((N + 1, 6))
    x[:, 1] = 24.69
    rec = {**plan_json(x, 0.3), **changes}
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(rec))
    return p, rec


def _main_err(capsys, argv):
    rc = ro.main(argv)
    err = capsys.readouterr().err.strip()
    return rc, err


def test_cli_refuses_a_plan_that_is_not_converged(tmp_path, capsys):
    p, _ = _static_plan_file(tmp_path, status="infeasible")
    rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p)])
    assert rc == 2 and len(err.splitlines()) == 1
    assert str(p) in err and "'infeasible'" in err and "--force" in err


def test_cli_refuses_a_plan_of_another_scenario(tmp_path, capsys):
    p, _ = _static_plan_file(tmp_path)          # recorded for 3D1
    rc, err = _main_err(capsys, [str(bundled_path("6D1")), "--plan", str(p)])
    assert rc == 2 and len(err.splitlines()) == 1
    assert "'3D1'" in err and "'6D1'" in err


def test_cli_refuses_a_certified_infeasible_record(tmp_path, capsys):
    """The status-and-reason JSON that solve writes for a certified-infeasible problem."""
    p = tmp_path / "inf.json"
    p.write_text(json.dumps({"scenario": "3D1", "status": "infeasible", "message": "..."}))
    rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p)])
    assert rc == 2 and "'infeasible'" in err
    # --force cannot make a plan out of it: no trajectories, one-line error
    rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p), "--force"])
    assert rc == 2 and "missing keys" in err and str(p) in err


def test_cli_truncated_plan_names_the_file(tmp_path, capsys):
    p, rec = _static_plan_file(tmp_path)
    text = json.dumps(rec, indent=1)
    p.write_text(text[: len(text) // 2])
    rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p)])
    assert rc == 2 and len(err.splitlines()) == 1
    assert str(p) in err and "not valid JSON" in err
    for bad in ("[1, 2]", '"plan"', ""):
        p.write_text(bad)
        rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p)])
        assert rc == 2 and str(p) in err and len(err.splitlines()) == 1


def test_cli_malformed_series_name_the_file_and_key(tmp_path, capsys):
    for changes, word in ((dict(u="zero"), "u"), (dict(s=[0.0, "0.5"]), "s"),
                          (dict(f_p=[1.0]), "differ in length"), (dict(t=[]), "t is empty")):
        p, _ = _static_plan_file(tmp_path, **changes)
        rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p)])
        assert rc == 2 and str(p) in err and word in err and len(err.splitlines()) == 1


def test_cli_force_runs_another_scenarios_plan_with_a_warning(tmp_path, capsys):
    p, _ = _static_plan_file(tmp_path, scenario="3D2")
    rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p), "--force"])
    assert rc == 0
    assert "warning" in err and "'3D2'" in err


@pytest.mark.slow
def test_cli_without_mujoco_names_the_extra(tmp_path):
    """python -m jaxgrasp.rollout without the [sim] extra: exit 2, one line naming it."""
    code = ("import runpy, sys\n"
            f"sys.argv = ['jaxgrasp.rollout', '3D1', '--plan', {str(tmp_path / 'p.json')!r}]\n"
            "runpy.run_module('jaxgrasp.rollout', run_name='__main__', alter_sys=True)\n")
    p = run_without(("mujoco",), code)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(err) == 1 and "pip install 'jaxgrasp[sim]'" in err[0], p.stderr


@pytest.mark.slow
def test_library_without_mujoco_names_the_extra():
    """Without MuJoCo, importing jaxgrasp.sim raises MissingExtra naming the extra (the
    command line's entry module still imports)."""
    code = ("import jaxgrasp.rollout\n"
            "from jaxgrasp.runtime.extras import MissingExtra\n"
            "try:\n    import jaxgrasp.sim\nexcept MissingExtra as e:\n    print('MISSING', e)\n")
    p = run_without(("mujoco",), code)
    assert p.returncode == 0, p.stderr
    assert "MISSING" in p.stdout and "pip install 'jaxgrasp[sim]'" in p.stdout
