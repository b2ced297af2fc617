"""Optional dependencies: the core imports without MuJoCo and CasADi, and a
command that needs a missing extra exits 2 with one line naming it. Each case runs in a
fresh interpreter in which the module is blocked (``sys.modules[name] = None``), as if it
were not installed."""

from __future__ import annotations

import pytest

from conftest import run_without


@pytest.mark.slow
def test_the_core_imports_without_mujoco_and_casadi():
    code = ("import jaxgrasp.planning.planner, jaxgrasp.cli.solve, jaxgrasp.studies.sweep.run, jaxgrasp.studies.campaign.run, "
            "jaxgrasp.rollout, jaxgrasp.cli.rollout, jaxgrasp.ocp.verify, jaxgrasp.ocp.plan\nprint('OK')\n")
    p = run_without(("mujoco", "casadi"), code)
    assert p.returncode == 0 and p.stdout.strip() == "OK", p.stderr


@pytest.mark.slow
def test_solve_with_casadi_missing_names_the_extra():
    code = "from jaxgrasp.cli.solve import main\nraise SystemExit(main(['3D1', '--solver', 'casadi']))\n"
    p = run_without(("casadi",), code)
    err = [ln for ln in p.stderr.splitlines() if ln.startswith("error")]
    assert p.returncode == 2, p.stderr
    assert len(err) == 1 and "pip install 'jaxgrasp[reference]'" in err[0], p.stderr


@pytest.mark.slow
def test_campaign_with_mujoco_missing_names_the_extra(tmp_path):
    code = ("from jaxgrasp.cli.campaign import main\n"
            f"raise SystemExit(main(['--scenarios', '3D1', '--no-crosscheck', '--out', {str(tmp_path / 'c')!r}]))\n")
    p = run_without(("mujoco",), code)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert err and "pip install 'jaxgrasp[sim]'" in err[-1] and "--no-rollout" in err[-1], p.stderr


@pytest.mark.slow
def test_casadi_sweep_with_casadi_missing_names_the_extra(tmp_path):
    code = ("from jaxgrasp.cli.sweep import main\n"
            f"raise SystemExit(main(['scenario=3D1', 'mu=0.5', 'N=10', 'solver=casadi', '--out', {str(tmp_path / 's')!r}]))\n")
    p = run_without(("casadi",), code)
    err = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert p.returncode == 2, p.stderr
    assert len(err) == 1 and "pip install 'jaxgrasp[reference]'" in err[0], p.stderr
