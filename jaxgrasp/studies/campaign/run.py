"""The paper's campaign in one command: plan, cross-check, roll out and report.

    python -m jaxgrasp.campaign [--out DIR] [--solver jax|casadi] [--scenarios 3D1,3D2,6D1,6D2]
        [--variants const,vary] [--N 100] [--points 4 | --node-only]
        [--no-rollout] [--no-crosscheck]

Every scenario is planned in both variants (const and vary f_p) with the JAX solver (or
IPOPT with ``--solver casadi``, the reference, then without a cross-check); each JAX plan is
re-solved by IPOPT and its objective and t_e compared (flagged beyond 0.1 %); every plan is
rolled out in the simulated MuJoCo cell (C MuJoCo) and the force-tracking indices of
eqs. 36-38 computed from the simulated pad normal forces. ``DIR/report.md`` holds the
analogues of the paper's Tables 1-3 beside the published values, the cross-check, the
hold/slip result of each rollout and links to the figures (Figs. 8-12 per plan, Figs. 14-15);
``DIR/plans/*.json`` the plans, ``DIR/campaign.json`` the summary.

The IPOPT re-solves and the rollouts run in a pool of worker processes, one per usable core
(``CampaignConfig.workers``), one fewer while this process plans and draws the figures; the
pool starts the longest job waiting first (the rollouts, then the re-solves).
Each IPOPT plan is checked on the fine grid here, where the check's programs are loaded. The
phases (planning, figures, cross-check, rollouts, report) and their wall-clock spans are in
``campaign.json``'s ``timings.phases`` and in report.md.

Exit code: 0 iff every plan converged, passed its fine-grid check, matched IPOPT within
0.1 % (when cross-checked) and held the box (when rolled out); 1 otherwise; 2 for bad input.
"""


from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from jaxgrasp.studies.campaign.config import CROSSCHECK_TOL, VARIANTS, CampaignConfig, force_accuracy, verdict
from jaxgrasp.studies.campaign.pool import JobPool, Phases, usable_cores
from jaxgrasp.studies.campaign.report import PAPER, TABLE1, TABLE2, TABLE3, figures_14_15, static_fp_bounds, write_outputs


# ---------------------------------------------------------------------------------------
# Jobs (run in the worker process or here)
# ---------------------------------------------------------------------------------------


def _load(name: str):
    from jaxgrasp.model import arms
    from jaxgrasp.model.scenario import bundled_path, load_scenario

    return arms.resolve_ik(load_scenario(bundled_path(name)))


def _opts(variant: str, N: int, points: int):
    from jaxgrasp.ocp.problem import OCPOptions

    return OCPOptions(variant=variant, formulation="reduced", N=N, constraint_points=points)


def warm_worker() -> float:
    """Import what the jobs need (JAX, MuJoCo, CasADi); returns the seconds it took."""
    t0 = time.perf_counter()
    import jaxgrasp.sim  # noqa: F401
    import jaxgrasp.ocp.plan  # noqa: F401

    return time.perf_counter() - t0


def _scenario(scn):
    """A loaded scenario, or the bundled name / TOML path of one."""
    return _load(scn) if isinstance(scn, (str, Path)) else scn


def crosscheck_job(scn, variant: str, N: int, points: int) -> dict[str, Any]:
    """IPOPT's plan of one case (``scn``: the scenario or its name), before its fine-grid
    check, which the campaign makes in its main process (:func:`check_crosscheck`)."""
    from jaxgrasp.planning.backends import solve_casadi_plan

    return {"plan": solve_casadi_plan(_scenario(scn), _opts(variant, N, points))}


def check_crosscheck(scn, job: dict[str, Any]) -> dict[str, Any]:
    """A :func:`crosscheck_job` result with IPOPT's plan checked on the fine grid: its plan
    JSON (:meth:`jaxgrasp.ocp.plan.Plan.to_json`), ``within`` and the job's wall and CPU time."""
    if "error" in job:
        return job
    plan, ver = job["plan"].checked(scn)
    return {"record": plan.to_json(), "within": bool(ver.within()), "wall_s": job.get("wall_s"),
            "cpu_s": job.get("cpu_s")}


def rollout_job(scn, plan, t_squeeze: float, t_after: float) -> dict[str, Any]:
    """One C MuJoCo rollout of ``plan`` at the scenario's mu (``scn``: the scenario or its
    name): :mod:`jaxgrasp.sim.metrics`, the eq. 36-37 indices recomputed by
    :func:`force_accuracy`, and the pad-force traces of Figs. 14-15 (|f_N| and |f_T| per
    pad, simulated and modelled)."""
    from jaxgrasp import sim

    scn = _scenario(scn)
    t0, c0 = time.perf_counter(), time.process_time()
    res = sim.rollout(scn, plan, cfg=sim.RolloutConfig(t_squeeze=t_squeeze, t_after=t_after))
    f_loc, _ = sim.local_forces(scn, res.rec)
    f_sim, f_mod = np.asarray(f_loc), np.asarray(res.ref.f_model)
    t = np.asarray(res.ref.t)
    mot = np.asarray(res.ref.in_motion) > 0
    eps = {}
    for j, side in enumerate("lr"):
        eps[f"eps_{side}_max"], eps[f"eps_{side}_med"] = force_accuracy(f_sim[mot, j, 2], f_mod[mot, j, 2])
    return {
        "metrics": res.metrics, "eps": eps, "mu_true": res.mu_true, "t_e": float(res.plan.t_e),
        "sim_wall_s": res.wall_s, "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
        "t": t, "fN_sim": np.abs(f_sim[..., 2]), "fT_sim": np.hypot(f_sim[..., 0], f_sim[..., 1]),
        "fN_mod": np.abs(f_mod[..., 2]), "fT_mod": np.hypot(f_mod[..., 0], f_mod[..., 1]),
    }


# ---------------------------------------------------------------------------------------
# Progress
# ---------------------------------------------------------------------------------------


class Progress:
    """A bar over the campaign's steps on stderr (redrawn in place on a terminal)."""

    def __init__(self, total: int, stream=None):
        self.total, self.done, self.t0 = total, 0, time.perf_counter()
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.last = ""

    def _bar(self, label: str) -> str:
        w = 24
        k = int(round(w * self.done / max(self.total, 1)))
        return (f"[{'#' * k}{'.' * (w - k)}] {self.done}/{self.total} "
                f"{time.perf_counter() - self.t0:6.1f} s  {label}")

    def step(self, label: str):
        self.done += 1
        self.last = self._bar(label)
        self.stream.write(("\r\033[K" + self.last) if self.tty else self.last + "\n")
        self.stream.flush()

    def note(self, msg: str):
        self.stream.write(("\r\033[K" + msg + "\n" + self.last) if self.tty else msg + "\n")
        self.stream.flush()

    def close(self):
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


# ---------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------


def _check_out_dir(out: Path):
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ValueError(f"--out {out}: exists and is not an empty folder (the campaign writes only to a new one)")


def prepare(cfg: CampaignConfig) -> dict[str, Any]:
    """Check the output folder and load the scenarios before any work (bad input raises
    ``ValueError`` / ``ScenarioError`` naming the value)."""
    _check_out_dir(cfg.out)
    return {name: _load(name) for name in cfg.scenarios}


def run_campaign(cfg: CampaignConfig, progress_stream=None, scns: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the campaign of ``cfg``; writes ``cfg.out`` and returns the campaign.json dict."""
    if scns is None:
        scns = prepare(cfg)
    out = cfg.out
    (out / "plans").mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(exist_ok=True)
    cases = [(v, n) for v in cfg.variants for n in cfg.scenarios]
    bar = Progress(len(cases) * (1 + int(cfg.crosschecked) + int(cfg.rollout)), progress_stream)
    t_start, c_start = time.perf_counter(), time.process_time()
    phases = Phases()
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    workers = cfg.workers or usable_cores()
    pool = JobPool(workers) if cfg.crosschecked or cfg.rollout else None
    try:
        if cfg.crosschecked:
            for v, n in cases:      # queued at once: the pool starts them while the plans are made
                pool.add(("crosscheck", (n, v)), 0.0, crosscheck_job, scns[n], v, cfg.N, cfg.constraint_points)
        held: list = []     # cross-checks done before their JAX plan
        take = (lambda wait=False: _take(held + pool.finished(wait), held, rows, scns, bar, out, phases)) \
            if pool else None
        vers = _plan_all(cfg, cases, scns, rows, bar, phases, pool, take)
        phases.begin("figures")
        from jaxgrasp.ocp.plots import plot_plan

        for (n, v), ver in vers.items():
            r = rows[(n, v)]
            plot_plan(scns[n], ver, f"{r['scenario']} {v} reduced N = {cfg.N} ({cfg.solver})", out / r["figure"])
            if take:
                take()
        phases.end("figures")
        bar.note(f"Figs. 8-12 of {len(vers)} plans drawn in {phases.spans['figures']['wall_s']:.1f} s")
        t0 = time.perf_counter()
        if pool is not None:
            pool.release()
        while pool is not None and pool.busy:
            take(wait=True)
        if take:
            take()
        waiting = time.perf_counter() - t0
    finally:
        if pool is not None:
            pool.close()
    bar.close()
    phases.begin("report")
    figs = figures_14_15(cfg, [rows[(n, v)] for v, n in cases], out) if cfg.rollout else {}
    phases.end("report")
    spans = phases.record()
    timings = {"planning_s": spans["planning"]["wall_s"], "figures_8_12_s": spans["figures"]["wall_s"],
               "waiting_for_workers_s": waiting, "outputs_s": spans["report"]["wall_s"],
               "total_s": time.perf_counter() - t_start, "main_cpu_s": time.process_time() - c_start,
               "workers": workers if pool is not None else 0,
               "worker_jobs_cpu_s": float(sum(p.get("job_cpu_s", 0.0) for p in spans.values())),
               "phases": spans}
    return write_outputs(cfg, [rows[(n, v)] for v, n in cases], timings, figs, scns)


def _plan_all(cfg: CampaignConfig, cases, scns, rows, bar: Progress, phases: Phases, pool, take) -> dict:
    """Plan every case here (JAX or IPOPT), write its JSON and queue its rollout; returns the
    fine-grid Verifications by (scenario, variant)."""
    phases.begin("planning")
    from jaxgrasp.planning.backends import plan_casadi, plan_jax

    N, P, out = cfg.N, cfg.constraint_points, cfg.out
    compiled = set()     # the programs a plan runs: the variant's solver program, the path shape's set-up
    vers = {}
    for v, n in cases:
        opts = _opts(v, N, P)
        needed = {("solver", v), ("set-up", scns[n].unlabelled().shape_key())} - compiled
        if cfg.solver == "jax" and needed:
            bar.note(_compile_note(needed, v, scns[n].name, N, P))
        t0 = time.perf_counter()
        plan, ver = (plan_jax if cfg.solver == "jax" else plan_casadi)(scns[n], opts)
        wall = time.perf_counter() - t0
        if cfg.solver == "jax" and needed:
            compiled |= needed
            bar.note(f"  ready: compile {plan.compile_time_s:.1f} s")
        label = scns[n].name
        stem = f"{label}_{v}_{cfg.solver}"
        (out / "plans" / f"{stem}.json").write_text(json.dumps(plan.to_json(), indent=1))
        if cfg.rollout:     # the longest simulated rollout first
            pool.add(("rollout", (n, v)), ROLLOUT_PRIORITY + cfg.t_squeeze + float(plan.t_e) + cfg.t_after,
                     rollout_job, scns[n], plan, cfg.t_squeeze, cfg.t_after)
        vers[(n, v)] = ver
        rows[(n, v)] = _plan_row(plan, ver, v, stem, wall)
        bar.step(f"plan {label} {v}: {plan.status}, t_e = {plan.t_e:.3f} s ({wall:.1f} s)")
        if take:
            take()
    phases.end("planning")
    return vers


ROLLOUT_PRIORITY = 1000.0
"""Added to a rollout's simulated seconds, its priority in the pool: the rollouts, the longest
jobs, start before the IPOPT re-solves (priority 0)."""


def _compile_note(needed: set, variant: str, name: str, N: int, P: int) -> str:
    """The line announcing the programs a JAX plan compiles first (solver and/or set-up)."""
    what = " and ".join(sorted({f"the N = {N} reduced {variant} solver program" if k == "solver"
                                else f"the set-up program for {name}'s path shape" for k, _ in needed}))
    return f"compiling {what} ({P} constraint point(s) per interval; first run only, seconds from the persistent cache)"


def _plan_row(plan, ver, variant: str, stem: str, wall: float) -> dict[str, Any]:
    """The campaign's row of one checked plan (its JSON in plans/STEM.json)."""
    from jaxgrasp.ocp.plan import METRIC_KEYS

    return {
        "scenario": plan.scenario, "variant": variant, "solver": plan.solver, "status": plan.status,
        "message": plan.message, "within": bool(ver.within()), "worst": list(ver.worst()),
        "metrics": {k: plan.metrics[k] for k in METRIC_KEYS},
        "violations": plan.violations, "iterations": plan.iterations,
        "solve_time_s": plan.solve_time_s, "compile_time_s": plan.compile_time_s,
        "plan_wall_s": wall, "plan_json": f"plans/{stem}.json", "figure": f"figures/plan_{plan.scenario}_{variant}.png",
    }


def _take(done, held: list, rows, scns, bar: Progress, out: Path, phases: Phases) -> None:
    """Take the pool's finished jobs into ``rows`` (an IPOPT plan checked on the fine grid
    here); a cross-check whose plan is not made yet goes back to ``held``."""
    held.clear()
    for (kind, key), res in done:
        if key not in rows:
            held.append(((kind, key), res))
            continue
        name = "crosscheck" if kind == "crosscheck" else "rollouts"
        phases.job(name, res)
        for k in ("start", "end"):
            res.pop(k, None)
        row = rows[key]
        if kind == "crosscheck":
            t0 = time.perf_counter()
            c = row["crosscheck"] = _crosscheck_row(row, check_crosscheck(scns[key[0]], res), out)
            phases.add(name, "main_check_s", time.perf_counter() - t0)
            bar.step(f"cross-check {row['scenario']} {key[1]}: " + (c.get("error") or
                     f"objective {c['rel_objective']:+.1e}, t_e {c['rel_t_e']:+.1e}"))
        else:
            res["where"] = "worker"
            row["rollout"] = res
            bar.step(f"rollout {row['scenario']} {key[1]}" +
                     (f": {res['error']}" if "error" in res else f" ({res['wall_s']:.1f} s)"))


def _crosscheck_row(row: dict[str, Any], cc: dict[str, Any], out: Path) -> dict[str, Any]:
    if "error" in cc:
        return {"error": cc["error"], "flag": True}
    from jaxgrasp.ocp.plan import Plan

    plan = Plan.from_json(cc["record"])
    path = f"plans/{row['scenario']}_{row['variant']}_casadi.json"
    (out / path).write_text(json.dumps(cc["record"], indent=1))
    m = row["metrics"]
    rel_j = (m["objective"] - plan.objective) / abs(plan.objective)
    rel_t = (m["t_e"] - plan.t_e) / abs(plan.t_e)
    return {"status": plan.status, "objective": plan.objective, "t_e": plan.t_e,
            "rel_objective": rel_j, "rel_t_e": rel_t, "within": cc["within"],
            "flag": bool(max(abs(rel_j), abs(rel_t)) > CROSSCHECK_TOL or plan.status != "converged"),
            "solve_time_s": plan.solve_time_s, "wall_s": cc["wall_s"], "cpu_s": cc.get("cpu_s"),
            "plan_json": path}


# ---------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------




__all__ = ["CROSSCHECK_TOL", "PAPER", "TABLE1", "TABLE2", "TABLE3", "VARIANTS", "CampaignConfig", "Progress",
           "check_crosscheck", "crosscheck_job", "force_accuracy", "prepare", "rollout_job", "run_campaign",
           "static_fp_bounds", "verdict", "warm_worker"]
