"""The epsilon-constraint front: its slope from the multipliers against finite differences,
and the bound's front below it."""

import math

import numpy as np
import pytest

from jaxgrasp.studies import front
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import load_scenario
from jaxgrasp.cli import front as front_cli

OPTS = OCPOptions(N=12, constraint_points=1)


@pytest.fixture(scope="module")
def rows():
    scn = load_scenario("3D1")
    # a tight triple around 25 N, where the cap binds (the plan under a 40 N cap uses ~37 N) (central difference error ~h^2) and one cap below the
    # force that holds the box at rest (about 21 N)
    return front.pareto_front(scn, [15.0, 24.98, 25.0, 25.02, 40.0], "const", OPTS, grid=200)


@pytest.mark.slow
def test_cap_below_the_rest_force_is_infeasible(rows):
    assert rows[0].status == "infeasible" and math.isnan(rows[0].t_e)


def test_slope_from_multipliers_matches_finite_difference(rows):
    r = rows[2]
    assert r.status == "converged" and r.slope < 0
    assert r.f_p_max == pytest.approx(25.0, abs=1e-6)          # the cap binds
    assert r.slope == pytest.approx(r.slope_fd, rel=1e-3)
    # a looser binding cap is faster; the bound's front lies below the plans'
    assert rows[1].t_e > rows[2].t_e > rows[3].t_e
    assert all(x.bound_t_e <= x.t_e for x in rows[1:])


def test_cli_writes_json_and_plot(tmp_path):
    js, png = tmp_path / "front.json", tmp_path / "front.png"
    assert front_cli.main(["3D1", "--fp-max", "25,40", "--N", "12", "--node-only", "--grid", "0",
                       "--json", str(js), "--plot", str(png)]) == 0
    import json

    data = json.loads(js.read_text())
    assert [r["status"] for r in data["rows"]] == ["converged", "converged"] and png.stat().st_size > 0


def test_bad_caps_are_a_one_line_error(capsys):
    with pytest.raises(SystemExit) as exc:
        front_cli.main(["3D1", "--fp-max", "a:b:c"])
    assert exc.value.code == 2 and "LO:HI:N" in capsys.readouterr().err
