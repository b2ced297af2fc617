"""The campaign command: eqs. 36-38, the verdict, the paper's values and one small real run."""

import json
import re

import numpy as np
import pytest

from conftest import SHARED
from jaxgrasp.studies.campaign import run as campaign
from jaxgrasp.cli import campaign as campaign_cli

PAPER_TXT = SHARED / "paper" / "dual-arm-unilateral-grasping.txt"


def test_force_accuracy_hand_example():
    # sim |f_N| = 10, 12, 11, 9 (a right pad's forces are negative: only |f_N| counts);
    # model 10 throughout: eps_max = (12 - 10)/10 = 20 %, eps_med = (10.5 - 10)/10 = 5 %
    eps_max, eps_med = campaign.force_accuracy([-10.0, -12.0, -11.0, -9.0], [-10.0] * 4)
    assert eps_max == pytest.approx(20.0)
    assert eps_med == pytest.approx(5.0)
    # the model's maximum and mean, not the values at the same instant: model 8, 16 ->
    # max 16, mean 12; sim 12, 12 -> eps_max = -25 %, eps_med = 0 %
    eps_max, eps_med = campaign.force_accuracy([12.0, 12.0], [8.0, 16.0])
    assert eps_max == pytest.approx(-25.0)
    assert eps_med == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("exp, mod", [([1.0, 2.0], [1.0]), ([], []), ([1.0], [0.0]), ([np.nan], [1.0])])
def test_force_accuracy_rejects_bad_samples(exp, mod):
    with pytest.raises(ValueError, match="force_accuracy"):
        campaign.force_accuracy(exp, mod)


def _row(**kw):
    row = {"scenario": "3D1", "variant": "const", "status": "converged", "within": True,
           "worst": ["joint_speed", 1e-4],
           "crosscheck": {"status": "converged", "flag": False, "rel_objective": 1e-8, "rel_t_e": 1e-7},
           "rollout": {"metrics": {"dropped": False, "dropped_s": None, "slip_started_s": None,
                                   "slip_max_mm": 0.3, "rot_slip_max_deg": 0.01}}}
    row.update(kw)
    return row


def test_verdict_names_each_failure():
    assert campaign.verdict([_row(), _row(variant="vary")]) == (True, [])
    # not cross-checked / not rolled out: those conditions do not apply
    assert campaign.verdict([_row(crosscheck=None, rollout=None)])[0]
    cases = {
        "plan infeasible": _row(status="infeasible"),
        "fine-grid check failed": _row(within=False),
        "differs from IPOPT": _row(crosscheck={"status": "converged", "flag": True,
                                              "rel_objective": 2e-3, "rel_t_e": 1e-4}),
        "IPOPT cross-check max_iter": _row(crosscheck={"status": "max_iter", "flag": True,
                                                       "rel_objective": 0.0, "rel_t_e": 0.0}),
        "cross-check failed to run": _row(crosscheck={"error": "BrokenProcessPool", "flag": True}),
        "box dropped": _row(rollout={"metrics": {"dropped": True, "dropped_s": 1.2, "slip_started_s": 1.0}}),
        "box slipped from t = 2.10 s (3.0 mm": _row(rollout={"metrics": {
            "dropped": False, "dropped_s": None, "slip_started_s": 2.1, "slip_max_mm": 3.0,
            "rot_slip_max_deg": 0.2}}),
        "rollout failed to run": _row(rollout={"error": "ValueError: x"}),
    }
    for text, row in cases.items():
        ok, reasons = campaign.verdict([_row(), row])
        assert not ok and len(reasons) == 1 and text in reasons[0], (text, reasons)


def test_crosscheck_flag_at_the_tolerance(tmp_path):
    (tmp_path / "plans").mkdir()
    row = {"scenario": "3D1", "variant": "const", "metrics": {"objective": 100.2, "t_e": 5.0}}
    rec = {"status": "converged", "objective": 100.0, "t_e": 5.0, "solve_time_s": 1.0}
    c = campaign._crosscheck_row(row, {"record": rec, "within": True, "wall_s": 1.0}, tmp_path)
    assert c["rel_objective"] == pytest.approx(2e-3) and c["flag"]
    row["metrics"]["objective"] = 100.05
    c = campaign._crosscheck_row(row, {"record": rec, "within": True, "wall_s": 1.0}, tmp_path)
    assert c["rel_objective"] == pytest.approx(5e-4) and not c["flag"]


@pytest.mark.skipif(not PAPER_TXT.exists(), reason="paper text not available")
def test_paper_values_match_the_paper_text():
    """Tables 1-3 re-read from the paper text: each motion row holds 4 values (3Dk const,
    3Dk vary, 6Dk const, 6Dk vary), 4 rows per motion pair."""
    lines = PAPER_TXT.read_text().splitlines()
    keys = {"Table 1": [k for k, _ in campaign.TABLE1], "Table 2": [k for k, _ in campaign.TABLE2],
            "Table 3": [k for k, _ in campaign.TABLE3]}
    for table, rows in keys.items():
        start = next(i for i, ln in enumerate(lines) if ln.strip() == table)
        found = 0
        for k in (1, 2):
            i = next(i for i in range(start, len(lines)) if lines[i].startswith(f"3D{k}-motion"))
            for r, key in enumerate(rows):
                vals = [float(v) for v in re.findall(r"= (-?[\d.]+)", lines[i + r])]
                assert len(vals) == 4, (table, lines[i + r])
                want = [campaign.PAPER[(f"3D{k}", "const")][key], campaign.PAPER[(f"3D{k}", "vary")][key],
                        campaign.PAPER[(f"6D{k}", "const")][key], campaign.PAPER[(f"6D{k}", "vary")][key]]
                assert vals == want, (table, key, k)
                found += 4
        assert found == 32


def test_bad_input_exits_2(tmp_path, capsys):
    assert campaign_cli.main(["--scenarios", "9Z9", "--out", str(tmp_path / "a")]) == 2
    assert "9Z9" in capsys.readouterr().err
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "x").write_text("keep me")
    assert campaign_cli.main(["--scenarios", "3D1", "--out", str(tmp_path / "b")]) == 2
    assert "--out" in capsys.readouterr().err and (tmp_path / "b" / "x").read_text() == "keep me"
    assert campaign_cli.main(["--variants", "fast", "--out", str(tmp_path / "c")]) == 2


@pytest.mark.slow
def test_small_casadi_campaign_writes_the_report(tmp_path):
    """3D1 const, N = 20 node-only, IPOPT, one short rollout (1.5 s squeeze-up) in the worker."""
    out = tmp_path / "run"
    code = campaign_cli.main(["--out", str(out), "--solver", "casadi", "--scenarios", "3D1", "--variants", "const",
                          "--N", "20", "--node-only", "--t-squeeze", "1.5", "--t-after", "0.1"])
    summary = json.loads((out / "campaign.json").read_text())
    (row,) = summary["plans"]
    # node-only at N = 20, IPOPT's plan breaks the friction cone between the nodes (by ~5 N):
    # the fine-grid check fails, and in the cell the box slips on the pads (~20 mm) there
    # without being dropped; those two set the exit code
    ro = row["rollout"]["metrics"]
    assert row["status"] == "converged" and not ro["dropped"] and ro["slip_max_mm"] > 1.0
    assert not row["within"] and row["worst"][0] == "friction_cone" and row["worst"][1] > 0.05
    assert code == 1 and not summary["ok"]
    assert summary["reasons"][0] == f"3D1 const: fine-grid check failed (friction_cone = {row['worst'][1]:.3g})"
    assert len(summary["reasons"]) == 2 and "3D1 const: box slipped from t = " in summary["reasons"][1]
    assert summary["provenance"]["jaxgrasp_version"]
    # eqs. 36-37 recomputed from the traces agree with rollout.py's own metrics
    for key in ("eps_l_max", "eps_l_med", "eps_r_max", "eps_r_med"):
        assert row["rollout"]["eps"][key] == pytest.approx(row["rollout"]["metrics"][key], abs=1e-6)
    md = (out / "report.md").read_text()
    m = row["metrics"]
    table = {1: "Table 1", 2: "Table 2", 3: "Table 3"}
    for t in table.values():
        assert f"## {t}" in md
    line = lambda key_text: next(ln for ln in md.splitlines() if ln.startswith("| 3D1 | const |")  # noqa: E731
                                 and key_text in ln)
    t2 = line(f"{m['t_e']:.2f} | 4.93")
    assert f"{m['f_p0']:.2f} | 26.90" in t2 and f"{m['f_p_mean']:.2f} | 26.90" in t2
    assert f"{m['max_speed']:.2f} | 0.50" in line("| 0.50 |")
    eps = row["rollout"]["eps"]
    assert f"{eps['eps_l_max']:.1f} | 24.1" in md and f"{eps['eps_r_med']:.1f} | 0.8" in md
    assert "m g/(2μ*)" in md and "None: the plans are IPOPT's" in md
    for link in re.findall(r"\]\(([^)]+\.png)\)", md):
        assert (out / link).stat().st_size > 10_000, link
    assert (out / "figures" / "plan_3D1_const.png").exists() and (out / "figures" / "fig14_const.png").exists()
    plan = json.loads((out / "plans" / "3D1_const_casadi.json").read_text())
    assert plan["N"] == 20 and plan["solver"] == "casadi"


@pytest.mark.slow
def test_job_pool_runs_the_highest_priority_waiting_job_next():
    """One worker, one core kept for the main process until release(): the first job starts
    at once, then the waiting job of the highest priority; the phases span the pool's jobs."""
    from jaxgrasp.studies.campaign.pool import JobPool, Phases

    pool, phases = JobPool(workers=1), Phases()
    try:
        for name, prio in (("first", 0.0), ("low", 1.0), ("high", 5.0)):
            pool.add(name, prio, dict, [("name", name)])
        assert len(pool.running) == 1 and len(pool.waiting) == 2
        pool.release()
        done = []
        while pool.busy:
            done += pool.finished(wait=True)
    finally:
        pool.close()
    ordered = sorted(done, key=lambda kr: kr[1]["start"])
    assert [k for k, _ in ordered] == ["first", "high", "low"]
    assert all(r["name"] == k and r["wall_s"] >= 0.0 for k, r in done)
    for _, r in done:
        phases.job("rollouts", r)
    span = phases.record()["rollouts"]
    assert span["jobs"] == 3 and span["end_s"] >= span["start_s"] and span["wall_s"] == span["end_s"] - span["start_s"]
