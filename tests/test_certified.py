"""Certify, then tighten (jaxgrasp.planning.certified) and the statuses it decides: a coarse
default plan (N = 20, where the joint speeds rise ~1 % above their limit between the points)
is re-solved until certified, the result is checked independently on 10^5 instants of the
exact kinematics, and the command line keeps the paper's node-only form untightened."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.cli import solve
from jaxgrasp.model import arms, friction
from jaxgrasp.ocp import outcome, verify
from jaxgrasp.ocp.certify import TOLERANCE
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning import certified, planner


@pytest.mark.slow
def test_tightening_certifies_a_coarse_default_plan(scn_3d1):
    sol = planner.solve_ocp(scn_3d1, OCPOptions(N=20))
    assert sol.converged and not sol.verification.certified
    before = sol.verification.certificate.bound["joint_speed"]
    assert before > 1e-3                                    # between the points, above the limit
    best, tg = certified.tighten(sol)
    assert tg.certified and best.certified and 1 <= tg.rounds <= certified.ROUNDS
    assert 0.0 < tg.price < 0.02 and np.all(tg.backoff >= 0.0)
    assert len(tg.history) == tg.rounds + 1 and tg.history[0]["bound"]["joint_speed"] == pytest.approx(before)
    # independently of the enclosure: 10^5 instants of the exact IK and exact norms
    t = np.linspace(0.0, float(best.t_e), 100_001)
    xs = np.asarray(verify.sample_trajectory(best.t_e, best.x, best.u, jnp.asarray(t)))
    s = np.clip(xs[:, 0], 0.0, 1.0)
    qd = np.asarray(arms.joint_speeds_path(scn_3d1, s, xs[:, 2]))
    ratio = np.abs(qd) / np.concatenate([scn_3d1.qdot_max, scn_3d1.qdot_max])
    ns = np.asarray(friction.no_slip_constraints(scn_3d1, s, xs[:, 2], xs[:, 4], xs[:, 1], eps=0.0))
    gap = best.verification.certificate.table_gap
    assert ratio.max() - 1.0 <= TOLERANCE["joint_speed"] + gap["joint_speed"]
    assert ns[:, :10].max() <= TOLERANCE["friction_cone"] + max(gap.values())
    assert outcome.verified_status("converged", "m", best.verification) == ("converged", "m")


def test_step_backoff_raises_the_interval_and_its_neighbours():
    from jaxgrasp.ocp.certify import Certificate

    rows = np.full((5, 34), -1.0)
    rows[2, 10] = 0.01                                      # interval 2, joint 0 above its limit
    cert = Certificate(bound={}, sampled={}, interval={}, rows=rows, spans=5, rounds=0, seconds=0.0)
    b = certified.step_backoff(np.zeros((6, 34)), cert)
    want = certified.OVERSHOOT * 0.01 + TOLERANCE["joint_speed"]
    np.testing.assert_allclose(b[[1, 2, 3], 10], want)
    assert np.count_nonzero(b) == 3 and b[2, 11] == 0.0


@pytest.mark.slow
def test_cli_certifies_by_default_and_keeps_the_node_only_form_untightened(tmp_path, capsys):
    out = tmp_path / "plan.json"
    rc = solve.main(["3D1", "--N", "20", "--json", str(out)])
    rec = json.loads(out.read_text())
    cert = rec["certificate"]
    assert rc == 0 and rec["status"] == "converged" and cert["certified"], rec["message"]
    assert cert["tightening"]["rounds"] >= 1 and cert["tightening"]["price"] > 0.0
    for f in ("normal_force", "friction_cone", "torsion", "fp_bounds", "joint_speed"):
        fam = cert["families"][f]
        assert fam["bound"] <= fam["tolerance"] and fam["margin"] == -fam["bound"]
        assert fam["bound"] >= fam["sampled"] - 1e-9 and 0 <= fam["interval"] < 20
    assert "certificate (certified" in capsys.readouterr().out
    # the plan as solved: within the sampled tolerance or not, it is not certified
    rc = solve.main(["3D1", "--N", "20", "--no-certify", "--json", str(out)])
    rec = json.loads(out.read_text())
    assert rc == 1 and rec["status"] in (outcome.SAMPLED, outcome.UNVERIFIED)
    assert not rec["certificate"]["certified"] and "tightening" not in rec["certificate"]
    # the paper's form: nodes only, untightened, its certificate reported
    rc = solve.main(["3D1", "--N", "20", "--node-only", "--json", str(out)])
    rec = json.loads(out.read_text())
    assert rc == 1 and not rec["certificate"]["certified"] and "tightening" not in rec["certificate"]
    assert rec["certificate"]["families"]["friction_cone"]["bound"] > 0.05
