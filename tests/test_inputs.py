"""Bad input found by trying the command lines as a new user would, each kept
by a test: string control points, a missing sweep scenario, a sweep over another sweep's
results, a coarse grid that converges at its nodes only, and a certified-infeasible
problem on both back ends of ``python -m jaxgrasp.solve``."""

from __future__ import annotations

import json
import tomllib

import pytest

import jaxgrasp  # noqa: F401  (float64)
from jaxgrasp import reference as cr
from jaxgrasp.cli import solve
from jaxgrasp.cli import sweep as sweep_cli
from jaxgrasp.model.scenario import ScenarioError, bundled_path, scenario_from_dict
from jaxgrasp.ocp import outcome
from jaxgrasp.planning import planner
from jaxgrasp.studies.sweep import run as sweep


def _data(name="3D1"):
    return tomllib.loads(bundled_path(name).read_text())


def _mu_file(tmp_path, mu=0.05):
    text = bundled_path("3D1").read_text()
    lines = [f"mu = {mu}" if ln.startswith("mu = ") else ln for ln in text.splitlines()]
    p = tmp_path / "low_mu.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_string_control_point_is_rejected_like_a_string_scalar():
    d = _data()
    d["path"]["position"][0] = ["0.2", -0.5, 0.45]
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(d, source="f.toml")
    msg = str(exc.value)
    assert msg.startswith("f.toml: path.position = ") and "path.position[0][0] = '0.2'" in msg
    d = _data()
    d["contact"]["mu"] = "0.5"
    with pytest.raises(ScenarioError, match="contact.mu = '0.5': expected a number"):
        scenario_from_dict(d, source="f.toml")
    for key, val in (("size", [0.2, "0.1", 0.2]), ("com_offset", [True, 0.0])):
        d = _data()
        d["object"][key] = val
        with pytest.raises(ScenarioError, match=f"object.{key}"):
            scenario_from_dict(d, source="f.toml")


def test_sweep_of_a_missing_scenario_exits_2_before_any_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = sweep_cli.main(["scenario=missing.toml", "mu=0.4:0.6:2"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "missing.toml" in err and "cannot read" in err
    assert list(tmp_path.iterdir()) == []          # no empty runs/ folder


def test_sweep_refuses_another_sweeps_results(tmp_path, capsys):
    out = tmp_path / "runs"
    out.mkdir()
    (out / "results.json").write_text("{}")
    rc = sweep_cli.main(["scenario=3D1", "mu=0.5", f"--out={out}"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "holds another sweep's results" in err and "--overwrite" in err
    assert (out / "results.json").read_text() == "{}"
    cfg = sweep.parse_args(["mu=0.5", "--out", str(out), "--overwrite"])
    assert cfg.overwrite
    sweep.check_output_folder(cfg)                 # allowed
    with pytest.raises(sweep.SweepError, match="not a folder"):
        sweep.check_output_folder(sweep.parse_args(["mu=0.5", "--out", str(out / "results.json")]))


@pytest.mark.slow
def test_sweep_records_certified_points_and_goes_on(tmp_path):
    """A CasADi sweep whose every point is certified infeasible: rows with the reason."""
    low = _mu_file(tmp_path)
    res = sweep.sweep(sweep.parse_args([f"scenario={low}", "mu=0.05,0.1", "N=20",
                                        "--out", str(tmp_path / "sw")]), progress=False)
    assert [r["status"] for r in res["rows"]] == ["infeasible", "infeasible"]
    assert all("static certificate" in r["message"] for r in res["rows"])
    assert (tmp_path / "sw" / "results.json").exists()


@pytest.mark.slow
def test_coarse_grid_that_fails_its_fine_grid_check_is_unverified(tmp_path, capsys):
    """3D1 at N = 3 (CasADi, node-only): IPOPT converges, the fine grid shows newtons of
    friction-cone violation: status converged_unverified, exit 1, a warning about N."""
    out = tmp_path / "plan.json"
    rc = solve.main(["3D1", "--solver", "casadi", "--N", "3", "--node-only", "--json", str(out)])
    cap = capsys.readouterr()
    rec = json.loads(out.read_text())
    assert rc == 1 and rec["status"] == outcome.UNVERIFIED
    assert rec["violations"]["friction_cone"] > 0.05 and "friction_cone" in rec["message"]
    assert "N = 3" in cap.err and "coarse" in cap.err
    assert "converged_unverified" in cap.err.strip().splitlines()[-1]


def test_verified_status_keeps_a_plan_that_passes():
    import numpy as np

    from jaxgrasp.ocp.certify import TOLERANCE, Certificate
    from jaxgrasp.ocp.verify import Verification

    def cert(cone):
        bound = {f: -1.0 for f in TOLERANCE} | {"friction_cone": cone}
        return Certificate(bound=bound, sampled=dict(bound), interval=dict.fromkeys(bound, 7),
                           rows=np.zeros((10, 34)), spans=10, rounds=0, seconds=0.0)

    class V(Verification):       # a stand-in whose check passes or fails as told
        n_samples = 4001

        def __init__(self, ok, certificate=None):
            self.ok = ok
            object.__setattr__(self, "certificate", certificate)

        def within(self):
            return self.ok

        def worst(self):
            return "torsion", 0.2

    assert outcome.verified_status("converged", "m", V(True, cert(-1e-3))) == ("converged", "m")
    assert outcome.verified_status("max_iterations", "m", V(False)) == ("max_iterations", "m")
    st, msg = outcome.verified_status("converged", "m", V(False, cert(-1e-3)))
    assert st == "converged_unverified" and "torsion violated by 0.2 N" in msg
    # within the fine grid's tolerances, but the bound between the instants is above the limit
    st, msg = outcome.verified_status("converged", "m", V(True, cert(2e-4)))
    assert st == outcome.SAMPLED == "converged_sampled"
    assert "friction_cone bounded by 0.0002 N" in msg and "interval 7" in msg
    # no certificate made: not certified either
    assert outcome.verified_status("converged", "m", V(True))[0] == outcome.SAMPLED
    assert outcome.status_line("p", "infeasible", "infeasible: x") == "p: infeasible: x"
    assert outcome.status_line("p", "failed", "IPOPT: y") == "p: failed: IPOPT: y"


@pytest.mark.parametrize("backend", ["jax", "casadi"])
def test_solve_certified_infeasible_never_builds_the_nlp(backend, tmp_path, capsys, monkeypatch):
    """mu = 0.05 on 3D1: both back ends answer infeasible from the certificate, without
    compiling (JAX) or building (CasADi) the NLP, and write a status-and-reason JSON."""
    def forbidden(*a, **k):
        raise AssertionError("the NLP was compiled or built")

    monkeypatch.setattr(planner, "timed_solve", forbidden)
    monkeypatch.setattr(cr, "build_casadi_ocp", forbidden)
    out = tmp_path / "plan.json"
    rc = solve.main([str(_mu_file(tmp_path)), "--solver", backend, "--json", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and len(err.splitlines()) == 1
    assert err.startswith("error: infeasible by the static certificate")
    assert "infeasible: infeasible" not in err
    rec = json.loads(out.read_text())
    assert rec["status"] == "infeasible" and rec["certificate"]["pad"] == "left"
    assert not {"t", "s", "f_p", "u", "q_left"} & set(rec)          # no plan


def test_a_path_that_does_not_move_is_rejected():
    d = _data()
    d["path"]["position"] = [list(d["path"]["position"][0]) for _ in d["path"]["position"]]
    with pytest.raises(ScenarioError, match="path.position = .*the box does not move"):
        scenario_from_dict(d, source="f.toml")
    d = _data("6D2")            # a pure rotation is a motion
    d["path"]["position"] = [list(d["path"]["position"][0]) for _ in d["path"]["position"]]
    scenario_from_dict(d, source="f.toml")


def test_json_safe_writes_no_nan():
    rec = {"t_e": float("nan"), "x": [[1.0, float("inf")]], "n": 3, "s": "ok", "m": {"v": -float("inf")}}
    got = outcome.json_safe(rec)
    assert got == {"t_e": None, "x": [[1.0, None]], "n": 3, "s": "ok", "m": {"v": None}}
    json.dumps(got, allow_nan=False)
