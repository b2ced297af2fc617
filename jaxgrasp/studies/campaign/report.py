"""The campaign's outputs: campaign.json, report.md (the analogues of the paper's Tables 1-3
beside the published values, the cross-check, the rollouts, the timings) and Figs. 14-15.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from jaxgrasp.studies.campaign.config import CROSSCHECK_TOL, CampaignConfig, verdict

PAPER_KEYS = ("max_speed", "max_accel", "max_omega", "max_omega_dot", "t_e", "f_p0", "f_p_max", "f_p_mean",
              "eps_l_max", "eps_l_med", "eps_r_max", "eps_r_med")
"""The columns of :data:`PAPER`: Table 1 (m/s, m/s^2, rad/s, rad/s^2), Table 2 (s, N), Table 3 (%)."""

# The paper's published values (Tables 1-3 of Di Leva et al., section 5). Table 1 typesets the angular speed and acceleration as
# ||omega_dot||_max [rad/s] and ||omega_ddot||_max [rad/s^2]; by their units they are
# ||omega||_max and ||omega_dot||_max, and are keyed so here.
PAPER: dict[tuple[str, str], dict[str, float]] = {case: dict(zip(PAPER_KEYS, row)) for case, row in (
    (("3D1", "const"), (0.5, 3.6, 0.0, 0.0, 4.93, 26.9, 26.9, 26.9, 24.1, 1.8, 24.7, 0.8)),
    (("3D1", "vary"), (0.5, 3.9, 0.0, 0.0, 4.86, 22.0, 29.3, 25.0, 15.6, 1.0, 33.3, 2.7)),
    (("3D2", "const"), (0.7, 4.5, 0.0, 0.0, 5.47, 26.8, 26.8, 26.8, 44.2, 4.6, 29.5, 5.2)),
    (("3D2", "vary"), (0.7, 4.6, 0.0, 0.0, 5.44, 25.2, 29.3, 25.3, 42.3, 5.6, 26.0, 5.9)),
    (("6D1", "const"), (0.6, 4.5, 1.1, 7.4, 6.65, 25.8, 25.8, 25.8, 28.0, -0.3, 28.6, -3.6)),
    (("6D1", "vary"), (0.6, 4.5, 1.1, 7.3, 6.65, 20.7, 27.1, 23.4, 27.0, 1.5, 14.7, -0.35)),
    (("6D2", "const"), (0.6, 4.3, 1.1, 6.6, 6.76, 26.3, 26.3, 26.3, 24.0, 2.5, 19.1, -0.5)),
    (("6D2", "vary"), (0.6, 4.3, 1.1, 6.7, 6.71, 23.5, 27.7, 24.3, 16.5, 1.5, 16.2, -3.3)),
)}

TABLE1 = [("max_speed", "max ‖ṙ‖ [m/s]"), ("max_accel", "max ‖r̈‖ [m/s²]"),
          ("max_omega", "max ‖ω‖ [rad/s]"), ("max_omega_dot", "max ‖ω̇‖ [rad/s²]")]
TABLE2 = [("t_e", "t_e [s]"), ("f_p0", "f_p(0) [N]"), ("f_p_max", "f_p,max [N]"),
          ("f_p_mean", "f_p,med [N]")]
TABLE3 = [("eps_l_max", "ε_l,max [%]"), ("eps_l_med", "ε_l,med [%]"),
          ("eps_r_max", "ε_r,max [%]"), ("eps_r_med", "ε_r,med [%]")]


def _provenance() -> dict[str, Any]:
    """jaxgrasp.provenance(), or the version and git commit when it is not there."""
    import jaxgrasp

    fn = getattr(jaxgrasp, "provenance", None)
    if callable(fn):
        return fn()
    try:
        out = subprocess.run(["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=10, check=False)
        commit = out.stdout.strip() if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"jaxgrasp_version": getattr(jaxgrasp, "__version__", "unknown"), "git_commit": commit}


# ---------------------------------------------------------------------------------------
# Outputs
# ---------------------------------------------------------------------------------------


def _ours(row: dict[str, Any], key: str) -> float | None:
    if key.startswith("eps_"):
        ro = row.get("rollout")
        return None if ro is None or "error" in ro else ro["eps"][key]
    return row["metrics"][key]


def _fmt(x: float | None, nd: int = 2) -> str:
    return "–" if x is None else f"{x:.{nd}f}"


def _paper_table(rows, keys, nd=2) -> list[str]:
    head = "| motion | variant | " + " | ".join(f"{lab} ours | paper" for _, lab in keys) + " |"
    lines = [head, "|---|---|" + "---|---|" * len(keys)]
    for r in rows:
        p = PAPER.get((r["scenario"], r["variant"]), {})
        cells = [f"{_fmt(_ours(r, k), nd)} | {_fmt(p.get(k), nd)}" for k, _ in keys]
        lines.append(f"| {r['scenario']} | {r['variant']} | " + " | ".join(cells) + " |")
    return lines


def static_fp_bounds(scn) -> tuple[float, float]:
    """(m g / (2 mu*), m g / mu*) in N: the static lower bound of f_p(0) with the factor 1/2
    of each pad carrying half the weight (MODEL.md), and eq. 35 as the paper prints it."""
    from jaxgrasp.model.scenario import GRAVITY

    mu_star = float(scn.mu_star)
    w = float(scn.mass) * GRAVITY
    return w / (2.0 * mu_star), w / mu_star


def figures_14_15(cfg: CampaignConfig, rows, out: Path) -> dict[str, str]:
    """Figs. 14-15 analogues: the simulated pad forces of every rollout, per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = {}
    for fig_no, v in (("14", "const"), ("15", "vary")):
        rs = [r for r in rows if r["variant"] == v and r.get("rollout") and "error" not in r["rollout"]]
        if not rs:
            continue
        fig, ax = plt.subplots(2, len(rs), figsize=(4.2 * len(rs), 6.4), squeeze=False, constrained_layout=True)
        for c, r in enumerate(rs):
            ro = r["rollout"]
            t, mu = np.asarray(ro["t"]), ro["mu_true"]
            sel = (t >= -0.25) & (t <= ro["t_e"] + 0.25)
            for j, side in enumerate(("left", "right")):
                a = ax[j, c]
                s = side[0]
                a.plot(t[sel], ro["fN_sim"][sel, j], "b", lw=1.0, label=rf"$|\hat f_{{{s},N}}|$ sim")
                a.plot(t[sel], ro["fT_sim"][sel, j] / mu, color="purple", lw=1.0,
                       label=rf"$|\hat f_{{{s},T}}|/\mu$ sim")
                a.plot(t[sel], ro["fN_mod"][sel, j], "k--", lw=0.8, label=r"$|f_N|$ model")
                a.axvline(0.0, color="0.6", lw=0.6)
                a.axvline(ro["t_e"], color="0.6", lw=0.6)
                a.set(xlabel="t [s]", ylabel="N", title=f"{r['scenario']} {v}: {side} pad")
                a.legend(fontsize=7, loc="upper right")
        fig.suptitle(f"Fig. {fig_no} analogue: simulated pad forces, {v} f_p\n"
                     f"(mu = scenario mu; grey lines: motion start and end)")
        name = f"figures/fig{fig_no}_{v}.png"
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        figs[v] = name
    return figs


def write_outputs(cfg: CampaignConfig, rows, timings, figs, scns) -> dict[str, Any]:
    """campaign.json and report.md of the campaign's rows; returns the campaign.json dict."""
    out = cfg.out
    ok, reasons = verdict(rows)
    prov = _provenance()
    json_rows = []
    for r in rows:
        jr = {k: v for k, v in r.items() if k != "rollout"}
        ro = r.get("rollout")
        if ro is not None:
            jr["rollout"] = {k: ro[k] for k in ro if k not in ("t", "fN_sim", "fT_sim", "fN_mod", "fT_mod")}
        json_rows.append(jr)
    summary = {
        "provenance": prov,
        "command": " ".join(["python -m jaxgrasp.campaign"] + sys.argv[1:]) if sys.argv else None,
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(cfg).items()},
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()},
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "timings": timings, "ok": ok, "reasons": reasons, "figures_14_15": figs, "plans": json_rows,
    }
    (out / "campaign.json").write_text(json.dumps(summary, indent=1, default=_json_default))
    (out / "report.md").write_text(_report(cfg, scns, rows, summary))
    return summary


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON: {type(o).__name__}")


def _crosscheck_line(r: dict[str, Any], c: dict[str, Any]) -> str:
    """The cross-check table's line of plan ``r`` (its IPOPT job ``c``)."""
    head = f"| {r['scenario']} | {r['variant']} | "
    if "error" in c:
        return head + f"error: {c['error']} | | | | | | | | **FLAG** |"
    return head + (f"{c['status']} | {r['metrics']['objective']:.8g} | "
                   f"{c['objective']:.8g} | {c['rel_objective']:+.1e} | {r['metrics']['t_e']:.5f} | "
                   f"{c['t_e']:.5f} | {c['rel_t_e']:+.1e} | {c['solve_time_s']:.2f} | "
                   f"{'**FLAG**' if c['flag'] else 'ok'} |")


def _rollout_line(r: dict[str, Any], ro: dict[str, Any]) -> str:
    """The rollout table's line of plan ``r`` (its rollout job ``ro``)."""
    head = f"| {r['scenario']} | {r['variant']} | "
    if "error" in ro:
        return head + f"– | error: {ro['error']} | | | | | | |"
    m = ro["metrics"]
    held = not m["dropped"] and m["slip_started_s"] is None
    return head + (f"{'yes' if held else '**NO**'} | "
                   f"{m['dropped']} | {m['slip_max_mm']:.3f} | {m['rot_slip_max_deg']:.3f} | "
                   f"{_fmt(m['slip_started_s'])} | "
                   f"{m['track_err_max_mm']:.2f} | {m['friction_use_max_l']:.2f} / {m['friction_use_max_r']:.2f} | "
                   f"{ro['wall_s']:.1f} ({ro['where']}) |")


PHASES = (("planning", "planning (JAX compile and solves, or IPOPT, with the fine-grid checks), here"),
          ("figures", "Figs. 8-12, here"),
          ("crosscheck", "IPOPT cross-checks (re-solves in the pool, fine-grid checks here)"),
          ("rollouts", "C MuJoCo rollouts, in the pool"),
          ("report", "Figs. 14-15 and the report, here"))
"""The phases of ``timings.phases`` in campaign.json, in report.md's words."""


def _phase_lines(tm: dict[str, Any]) -> list[str]:
    """The timing section's lines: the total and every phase's span from the campaign's start."""
    lines = [f"- total {tm['total_s']:.1f}, with {tm.get('workers', 0)} worker process(es); phases as spans "
             "from the campaign's start (the pool's overlap the planning):", "",
             "| phase | start | end | wall | jobs | jobs' wall | jobs' CPU |", "|---|---|---|---|---|---|---|"]
    for key, text in PHASES:
        p = tm.get("phases", {}).get(key)
        if p is None:
            continue
        jobs = (f"{p['jobs']} | {p['job_wall_s']:.1f} | {p['job_cpu_s']:.1f}" if "jobs" in p else "| | ")
        lines.append(f"| {text} | {p['start_s']:.1f} | {p['end_s']:.1f} | {p['wall_s']:.1f} | {jobs} |")
    return lines + [""]


def _checks_section(cfg: CampaignConfig, rows) -> list[str]:
    """report.md's plans, IPOPT cross-check and rollout sections."""
    L: list[str] = []
    L += ["## Plans", "",
          "| motion | variant | status | fine-grid check | worst violation | iterations | solve [s] | compile/build [s] | objective |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['scenario']} | {r['variant']} | {r['status']} | {'pass' if r['within'] else 'FAIL'} | "
                 f"{r['worst'][0]} {r['worst'][1]:.2e} | {r['iterations']} | {r['solve_time_s']:.2f} | "
                 f"{r['compile_time_s']:.1f} | {r['metrics']['objective']:.6g} |")
    L += ["", "## Cross-check against IPOPT", ""]
    if cfg.crosschecked:
        L += [f"Relative differences (ours − IPOPT)/IPOPT; flagged beyond {100 * CROSSCHECK_TOL:.1f} %.", "",
              "| motion | variant | IPOPT status | objective ours | objective IPOPT | Δobjective | t_e ours [s] | t_e IPOPT [s] | Δt_e | IPOPT solve [s] | flag |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
        L += [_crosscheck_line(r, r["crosscheck"]) for r in rows]
    elif cfg.solver == "casadi":
        L.append("None: the plans are IPOPT's (the reference).")
    else:
        L.append("Not run (`--no-crosscheck`).")
    L += ["", "## Rollouts in the simulated cell (C MuJoCo, true μ = scenario μ)", ""]
    if cfg.rollout:
        L += ["Slip: tangential displacement of the box on each pad after the support is released "
              "(MuJoCo's soft friction has a μ-independent floor of 0.1–0.6 mm over such a motion); "
              "held = not dropped and no slip start (slip ≤ 1 mm and rotation ≤ 1°); friction use = "
              "max |f_T|/(μ |f_N|) sensed during the motion (the plan allows μ*/μ = 0.9).", "",
              "| motion | variant | held | dropped | slip [mm] | rotation slip [deg] | slip started [s] | tracking [mm] | friction use l/r | wall [s] |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        L += [_rollout_line(r, r["rollout"]) for r in rows]
    else:
        L.append("Not run (`--no-rollout`).")
    return L


def _report(cfg: CampaignConfig, scns, rows, summary) -> str:
    """report.md: the tables, the cross-check, the rollouts, the timings and the figures."""
    L = [f"# Campaign report: {', '.join(cfg.scenarios)} × {', '.join(cfg.variants)}", ""]
    prov = summary["provenance"]
    L += [f"- solver: **{cfg.solver}**, reduced formulation, N = {cfg.N}, {cfg.constraint_points} "
          f"constraint point(s) per interval" + ("; every plan cross-checked by IPOPT" if cfg.crosschecked else ""),
          f"- code: jaxgrasp {prov.get('jaxgrasp_version')}, commit {prov.get('git_commit')}"
          + (" (uncommitted changes)" if prov.get("git_dirty") else ""),
          f"- machine: {summary['machine']['platform']}, {summary['machine']['cpus']} CPUs; "
          f"{summary['date_utc']}",
          f"- wall time: {summary['timings']['total_s']:.1f} s in all, planning loop "
          f"{summary['timings']['planning_s']:.1f} s",
          f"- verdict: **{'PASS' if summary['ok'] else 'FAIL'}**"
          + ("" if summary["ok"] else ": " + "; ".join(summary["reasons"])), ""]
    L += ["## Table 1: object speeds and accelerations (fine grid of the plan)", ""]
    L += _paper_table(rows, TABLE1)
    L += ["", "Why they differ: the four paths are reconstructions of the paper's Fig. 7 (its "
          "B-spline control points are not published) and the time-optimal motion runs at the "
          "joint-speed limits, so the peaks follow the reconstructed geometry; the paper's "
          "Table 1 prints ‖ω̇‖ and ‖ω̈‖ for what its units show are ‖ω‖ and ‖ω̇‖.", ""]
    L += ["## Table 2: motion time and internal force", ""]
    L += _paper_table(rows, TABLE2)
    by_value: dict[str, list[str]] = {}
    for n in cfg.scenarios:
        half, full = static_fp_bounds(scns[n])
        by_value.setdefault(f"m g/(2μ*) = {half:.2f} N, m g/μ* = {full:.2f} N", []).append(scns[n].name)
    bounds = [f"{', '.join(names)}: {text}" for text, names in by_value.items()]
    L += ["", "Why they differ: t_e follows the reconstructed paths (and our box, pads and μ from "
          "the scenario files); f_p(0) is bounded below by the static condition, which with both "
          "pads carrying half the weight is f_p(0) ≥ m g/(2μ*) — the paper's eq. 35 lacks that "
          "factor ½ (MODEL.md), and the paper's own f_p(0) values sit below m g/μ*. Static bounds: "
          + "; ".join(bounds) + ". f_p,med is the time average of f_p over the motion.", ""]
    L += ["## Table 3: normal-force accuracy indices (eqs. 36–38), simulated pads vs model", ""]
    if cfg.rollout:
        L += _paper_table(rows, TABLE3, nd=1)
        L += ["", "Why they differ: ours compare the simulated cell's exact pad force sensors (MuJoCo "
              "soft contacts, the admittance controller at 500 Hz, the model's own mass and COM) "
              "with the plan's model forces; the paper's compare real UR10e F/T sensors (accuracy "
              "5.5 N) on real robots with an unmodelled force distribution, so its ε_max, driven by "
              "noise peaks, is far larger.", ""]
    else:
        L += ["Not computed (`--no-rollout`).", ""]
    L += _checks_section(cfg, rows)
    tm = summary["timings"]
    L += ["", "## Timing (wall seconds)", ""] + _phase_lines(tm) + [
          f"- CPU seconds (this machine's load moves wall times): this process {tm['main_cpu_s']:.1f}, "
          f"the workers' jobs {tm['worker_jobs_cpu_s']:.1f}",
          "- per plan: " + "; ".join(
              f"{r['scenario']} {r['variant']} plan {r['plan_wall_s']:.1f} (compile {r['compile_time_s']:.1f}, "
              f"solve {r['solve_time_s']:.2f})"
              + (f", IPOPT {r['crosscheck']['wall_s']:.1f}" if r.get("crosscheck") and "wall_s" in r["crosscheck"] else "")
              + (f", rollout {r['rollout']['wall_s']:.1f} ({r['rollout']['where']})"
                 if r.get("rollout") and "wall_s" in r["rollout"] else "")
              for r in rows)]
    L += ["", "## Figures", ""]
    for r in rows:
        L.append(f"- Figs. 8–12, {r['scenario']} {r['variant']}: [{r['figure']}]({r['figure']})")
    for v, name in summary["figures_14_15"].items():
        L.append(f"- Fig. {'14' if v == 'const' else '15'} ({v} f_p): [{name}]({name})")
    L += ["", "## Files", "", "- `campaign.json`: this summary, machine-readable",
          "- `plans/*_{jax,casadi}.json`: every plan (keys of `python -m jaxgrasp.solve --json`)", ""]
    return "\n".join(L)
