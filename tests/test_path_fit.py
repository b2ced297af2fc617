"""Paths from poses: the clamped B-spline fitted through waypoint poses recovers a
bundled scenario's own spline from poses sampled on it, interpolates, honours end tangents,
and bad waypoint files are errors naming the file, the key and the value."""

from __future__ import annotations

import numpy as np
import pytest

from jaxgrasp.model import bspline, path_fit
from jaxgrasp.model.scenario import ScenarioError, bundled_path, load_scenario
from jaxgrasp.cli import path as path_fit_cli


def _sample(scn, s):
    r = np.asarray(bspline.evaluate(scn.position, s, scn.degree, nderiv=1))
    th = np.asarray(bspline.evaluate(scn.euler_xyz, s, scn.degree, nderiv=1))
    return r, th


def _toml_list(a) -> str:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        return "[" + ", ".join(repr(float(x)) for x in a) + "]"
    return "[" + ", ".join(_toml_list(x) for x in a) + "]"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["3D1", "6D1"])
def test_recovers_the_bundled_spline(name, tmp_path):
    """Poses sampled on the scenario's spline at 31 values of s, fitted with its n and degree
    through the command line, give back its control points and a scenario that loads."""
    scn = load_scenario(bundled_path(name))
    s = np.linspace(0.0, 1.0, 31)
    r, th = _sample(scn, s)
    wp = tmp_path / "wp.toml"
    wp.write_text(f'name = "{name}-fit"\ntemplate = "{name}"\n[waypoints]\ndegree = {scn.degree}\n'
                  f"n_ctrl = {scn.n_ctrl}\ns = {_toml_list(s)}\nposition = {_toml_list(r[:, 0])}\n"
                  f"euler_xyz = {_toml_list(th[:, 0])}\n")
    out = tmp_path / "fit.toml"
    assert path_fit_cli.main(["fit", str(wp), "--out", str(out), "--no-check"]) == 0
    back = load_scenario(out)
    assert back.n_ctrl == scn.n_ctrl and back.degree == scn.degree and back.name == f"{name}-fit"
    np.testing.assert_allclose(np.asarray(back.position), np.asarray(scn.position), atol=1e-9)
    np.testing.assert_allclose(np.asarray(back.euler_xyz), np.asarray(scn.euler_xyz), atol=1e-9)
    assert float(back.mass) == float(scn.mass) and np.array_equal(np.asarray(back.q0_left), np.asarray(scn.q0_left))


@pytest.mark.slow
@pytest.mark.parametrize("param", ["chord", "uniform", "greville"])
def test_interpolates_and_reports_the_error(param):
    """As many control points as poses: the spline passes through every pose; with fewer, a
    least-squares fit whose reported error is the distance at the poses, recomputed here."""
    scn = load_scenario(bundled_path("6D1"))
    s = np.linspace(0.0, 1.0, 9) ** 1.3
    r, th = _sample(scn, s)
    rep = path_fit.fit(path_fit.waypoints(r[:, 0] + 0.01 * np.sin(7 * s)[:, None], th[:, 0], parametrisation=param))
    assert rep.position.shape == (9, 3)
    assert np.max(rep.position_error) <= 1e-9 and np.max(rep.euler_error) <= 1e-9
    rep = path_fit.fit(path_fit.waypoints(r[:, 0], th[:, 0], n_ctrl=6, parametrisation="uniform" if param ==
                                          "greville" else param))
    again = np.asarray(bspline.evaluate(rep.position, rep.s, 4, nderiv=0))[:, 0]
    np.testing.assert_allclose(rep.position_error, np.linalg.norm(again - r[:, 0], axis=1), atol=1e-12)
    assert np.max(rep.position_error) > 1e-6  # 6 control points cannot pass through 9 poses of a 9-point spline
    assert rep.position_error[0] <= 1e-12 and rep.position_error[-1] <= 1e-12  # end poses exact


@pytest.mark.slow
def test_end_tangents_and_times():
    scn = load_scenario(bundled_path("6D1"))
    s = np.linspace(0.0, 1.0, 7)
    r, th = _sample(scn, s)
    t0, t1 = np.array([0.3, -0.2, 0.1]), np.array([0.0, 0.4, -0.5])
    wp = path_fit.waypoints(r[:, 0], th[:, 0], times=2.0 + 3.0 * s, tangent_start={"position": t0},
                            tangent_end={"position": t1, "euler_xyz": -t1})
    assert wp.n_ctrl == 9 and np.allclose(wp.s, s)
    rep = path_fit.fit(wp)
    ends = np.asarray(bspline.evaluate(rep.position, np.array([0.0, 1.0]), 4, nderiv=1))[:, 1]
    np.testing.assert_allclose(ends, [t0, t1], atol=1e-12)
    dth = np.asarray(bspline.evaluate(rep.euler_xyz, np.array([1.0]), 4, nderiv=1))[0, 1]
    np.testing.assert_allclose(dth, -t1, atol=1e-12)
    assert np.max(rep.position_error) <= 1e-9


@pytest.mark.parametrize("body,key,value", [
    ('[waypoints]\nposition = [[0, 0, 0.5], [0.1, 0.2]]', "waypoints.position", "[[0, 0, 0.5], [0.1, 0.2]]"),
    ('[waypoints]\nposition = [[0, 0, 0.5], [0.1, 0, 0.5], [0.2, 0, 0.5]]\ns = [0, 0.7, 0.5]', "waypoints.s",
     "[0, 0.7, 0.5]"),
    ('[waypoints]\nposition = [[0, 0, 0.5], [0.2, 0, 0.5]]\ndegree = 2', "waypoints.degree", "2"),
    ('[waypoints]\nposition = [[0, 0, 0.5], [0.2, 0, 0.5]]\nknots = [0, 1]', "waypoints.knots", "[0, 1]"),
    ('[waypoints]\nposition = [[0, 0, 0.5], [0.2, 0, 0.5]]\nparametrisation = "arc"', "waypoints.parametrisation",
     "'arc'"),
    ('[waypoints]\nposition = [[0, 0, 0.5], [0.1, 0, 0.5], [0.2, 0, 0.5]]\nn_ctrl = 4', "waypoints.n_ctrl", "4"),
    ('[waypoints]\nposition = [[0, 0, 0.5], [0.2, 0, 0.5]]\ntimes = [1.0, 1.0]', "waypoints.times", "[1.0, 1.0]"),
    ('[waypoints]\nposition = [[0, 0, 0.5], [0.2, 0, 0.5]]\ntangent_end = { position = [1, 0] }',
     "waypoints.tangent_end.position", "[1, 0]"),
])
def test_errors_name_file_key_and_value(tmp_path, capsys, body, key, value):
    wp = tmp_path / "bad.toml"
    wp.write_text('name = "bad"\ntemplate = "3D1"\n' + body + "\n")
    with pytest.raises(ScenarioError) as exc:
        path_fit.fit_file(wp)
    msg = str(exc.value)
    assert exc.value.key == key and str(wp) in msg and value.replace(" ", "") in msg.replace(" ", ""), msg
    assert path_fit_cli.main(["fit", str(wp), "--out", str(tmp_path / "x.toml")]) == 2
    assert key in capsys.readouterr().err and not (tmp_path / "x.toml").exists()


def test_missing_tables_without_template(tmp_path):
    wp = tmp_path / "bare.toml"
    wp.write_text('name = "bare"\n[waypoints]\nposition = [[0, 0, 0.5], [0.2, 0, 0.5]]\n')
    with pytest.raises(ScenarioError, match=r"\[object\]"):
        path_fit.fit_file(wp)


def test_two_poses_give_the_least_bending_spline():
    """Two poses and degree 4: five control points, the three free ones on the straight segment
    between them (the least-bending choice), evenly spaced."""
    rep = path_fit.fit(path_fit.waypoints([[0.0, -0.4, 0.5], [0.0, 0.4, 0.7]]))
    np.testing.assert_allclose(rep.position, np.linspace([0.0, -0.4, 0.5], [0.0, 0.4, 0.7], 5), atol=1e-12)
    assert np.max(rep.position_error) <= 1e-12


@pytest.mark.slow
def test_python_m_jaxgrasp_path_fit(tmp_path):
    """The documented command line: ``python -m jaxgrasp.path fit WAYPOINTS.toml --out SCENARIO.toml``."""
    import os
    import subprocess
    import sys

    from conftest import ROOT

    wp = tmp_path / "wp.toml"
    wp.write_text('name = "cli"\ntemplate = "6D1"\n[waypoints]\n'
                  "position = [[0.0, -0.4, 0.5], [0.05, 0.0, 0.7], [0.0, 0.4, 0.6]]\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "cli.toml"
    r = subprocess.run([sys.executable, "-m", "jaxgrasp.path", "fit", str(wp), "--out", str(out), "--no-check"],
                       capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "fit error at 3 waypoints" in r.stdout and load_scenario(out).n_ctrl == 5
