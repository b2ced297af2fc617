"""The paper's campaign in one command: plan, cross-check, roll out and report (issue 18).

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

The IPOPT cross-checks and the rollouts run in one worker process (``spawn``) concurrently
with the JAX compilations and solves; rollouts still queued when the planning is done are
taken back and run in this process, so both cores stay busy.

Exit code: 0 iff every plan converged, passed its fine-grid check, matched IPOPT within
0.1 % (when cross-checked) and held the box (when rolled out); 1 otherwise; 2 for bad input.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import datetime
import json
import multiprocessing
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

VARIANTS = ("const", "vary")
CROSSCHECK_TOL = 1e-3
"""Relative difference of the objective or t_e from IPOPT's beyond which a plan is flagged."""

# The paper's published values (Tables 1-3 of /work/shared/paper/dual-arm-unilateral-
# grasping.txt, section 5). Table 1 typesets the angular speed and acceleration as
# ||omega_dot||_max [rad/s] and ||omega_ddot||_max [rad/s^2]; by their units they are
# ||omega||_max and ||omega_dot||_max, and are keyed so here.
PAPER: dict[tuple[str, str], dict[str, float]] = {
    ("3D1", "const"): dict(max_speed=0.5, max_accel=3.6, max_omega=0.0, max_omega_dot=0.0,
                           t_e=4.93, f_p0=26.9, f_p_max=26.9, f_p_mean=26.9,
                           eps_l_max=24.1, eps_l_med=1.8, eps_r_max=24.7, eps_r_med=0.8),
    ("3D1", "vary"): dict(max_speed=0.5, max_accel=3.9, max_omega=0.0, max_omega_dot=0.0,
                          t_e=4.86, f_p0=22.0, f_p_max=29.3, f_p_mean=25.0,
                          eps_l_max=15.6, eps_l_med=1.0, eps_r_max=33.3, eps_r_med=2.7),
    ("3D2", "const"): dict(max_speed=0.7, max_accel=4.5, max_omega=0.0, max_omega_dot=0.0,
                           t_e=5.47, f_p0=26.8, f_p_max=26.8, f_p_mean=26.8,
                           eps_l_max=44.2, eps_l_med=4.6, eps_r_max=29.5, eps_r_med=5.2),
    ("3D2", "vary"): dict(max_speed=0.7, max_accel=4.6, max_omega=0.0, max_omega_dot=0.0,
                          t_e=5.44, f_p0=25.2, f_p_max=29.3, f_p_mean=25.3,
                          eps_l_max=42.3, eps_l_med=5.6, eps_r_max=26.0, eps_r_med=5.9),
    ("6D1", "const"): dict(max_speed=0.6, max_accel=4.5, max_omega=1.1, max_omega_dot=7.4,
                           t_e=6.65, f_p0=25.8, f_p_max=25.8, f_p_mean=25.8,
                           eps_l_max=28.0, eps_l_med=-0.3, eps_r_max=28.6, eps_r_med=-3.6),
    ("6D1", "vary"): dict(max_speed=0.6, max_accel=4.5, max_omega=1.1, max_omega_dot=7.3,
                          t_e=6.65, f_p0=20.7, f_p_max=27.1, f_p_mean=23.4,
                          eps_l_max=27.0, eps_l_med=1.5, eps_r_max=14.7, eps_r_med=-0.35),
    ("6D2", "const"): dict(max_speed=0.6, max_accel=4.3, max_omega=1.1, max_omega_dot=6.6,
                           t_e=6.76, f_p0=26.3, f_p_max=26.3, f_p_mean=26.3,
                           eps_l_max=24.0, eps_l_med=2.5, eps_r_max=19.1, eps_r_med=-0.5),
    ("6D2", "vary"): dict(max_speed=0.6, max_accel=4.3, max_omega=1.1, max_omega_dot=6.7,
                          t_e=6.71, f_p0=23.5, f_p_max=27.7, f_p_mean=24.3,
                          eps_l_max=16.5, eps_l_med=1.5, eps_r_max=16.2, eps_r_med=-3.3),
}

TABLE1 = [("max_speed", "max ‖ṙ‖ [m/s]"), ("max_accel", "max ‖r̈‖ [m/s²]"),
          ("max_omega", "max ‖ω‖ [rad/s]"), ("max_omega_dot", "max ‖ω̇‖ [rad/s²]")]
TABLE2 = [("t_e", "t_e [s]"), ("f_p0", "f_p(0) [N]"), ("f_p_max", "f_p,max [N]"),
          ("f_p_mean", "f_p,med [N]")]
TABLE3 = [("eps_l_max", "ε_l,max [%]"), ("eps_l_med", "ε_l,med [%]"),
          ("eps_r_max", "ε_r,max [%]"), ("eps_r_med", "ε_r,med [%]")]


# ---------------------------------------------------------------------------------------
# Eqs. 36-38
# ---------------------------------------------------------------------------------------


def force_accuracy(fN_exp: Sequence[float], fN_mod: Sequence[float]) -> tuple[float, float]:
    """(eps_max, eps_med) in % of eqs. 36-37 from the normal force of one pad, measured (or
    simulated) and modelled, at the same N_tot instants of the motion: eps_max compares the
    largest |f_N|, eps_med the mean |f_N| of eq. 38, each relative to the model's."""
    e, m = np.abs(np.asarray(fN_exp, dtype=float)), np.abs(np.asarray(fN_mod, dtype=float))
    if e.ndim != 1 or e.shape != m.shape or e.size == 0:
        raise ValueError(f"force_accuracy: need two equal 1-D sample arrays, got {e.shape} and {m.shape}")
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(m))) or m.max() <= 0.0:
        raise ValueError("force_accuracy: non-finite samples or a model force that is zero throughout")
    eps_max = 100.0 * (e.max() - m.max()) / m.max()
    eps_med = 100.0 * (e.mean() - m.mean()) / m.mean()
    return float(eps_max), float(eps_med)


# ---------------------------------------------------------------------------------------
# Configuration and verdict
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CampaignConfig:
    """What one campaign run does (the command line's options)."""

    out: Path
    """output folder (created; must be new or empty)."""
    solver: str = "jax"
    """'jax' (cross-checked by IPOPT) or 'casadi' (IPOPT, the reference)."""
    scenarios: tuple[str, ...] = ("3D1", "3D2", "6D1", "6D2")
    """bundled names or TOML paths."""
    variants: tuple[str, ...] = VARIANTS
    N: int = 100
    """intervals of the transcription."""
    constraint_points: int = 4
    """constraint points per interval (1 = nodes only, as the paper)."""
    crosscheck: bool = True
    """re-solve every JAX plan with IPOPT (ignored for solver 'casadi')."""
    rollout: bool = True
    """roll every plan out in the C MuJoCo cell."""
    t_squeeze: float = 3.0
    """s, squeeze-up before each rollout's motion (paper: about 3 s)."""
    t_after: float = 0.5
    """s, hold at the end pose after each rollout's motion."""

    def __post_init__(self):
        if self.solver not in ("jax", "casadi"):
            raise ValueError(f"solver: {self.solver!r} is not 'jax' or 'casadi'")
        bad = [v for v in self.variants if v not in VARIANTS]
        if bad or not self.variants:
            raise ValueError(f"variants: {bad or 'none'} (choose from {', '.join(VARIANTS)})")
        if not self.scenarios:
            raise ValueError("scenarios: none given")
        if self.N < 2:
            raise ValueError(f"N: {self.N} (need >= 2)")
        if self.constraint_points < 1:
            raise ValueError(f"constraint_points: {self.constraint_points} (need >= 1)")

    @property
    def crosschecked(self) -> bool:
        return self.crosscheck and self.solver == "jax"


def verdict(rows: list[dict[str, Any]]) -> tuple[bool, list[str]]:
    """(all good, reasons) over the per-plan rows: converged, fine-grid check passed,
    IPOPT cross-check within CROSSCHECK_TOL (where run), box held (where rolled out): not
    dropped, and no slip start (tangential slip on a pad beyond the rollout's 1 mm threshold
    or a rotation beyond 1 deg; MuJoCo's soft-friction floor over a campaign motion is
    0.1-0.6 mm)."""
    reasons = []
    for r in rows:
        tag = f"{r['scenario']} {r['variant']}"
        if r["status"] != "converged":
            reasons.append(f"{tag}: plan {r['status']}")
        if not r["within"]:
            reasons.append(f"{tag}: fine-grid check failed ({r['worst'][0]} = {r['worst'][1]:.3g})")
        cc = r.get("crosscheck")
        if cc is not None:
            if cc.get("error"):
                reasons.append(f"{tag}: IPOPT cross-check failed to run ({cc['error']})")
            elif cc["status"] != "converged":
                reasons.append(f"{tag}: IPOPT cross-check {cc['status']}")
            elif cc["flag"]:
                reasons.append(f"{tag}: differs from IPOPT by {cc['rel_objective']:.2e} (objective), "
                               f"{cc['rel_t_e']:.2e} (t_e)")
        ro = r.get("rollout")
        if ro is not None:
            if ro.get("error"):
                reasons.append(f"{tag}: rollout failed to run ({ro['error']})")
            elif ro["metrics"]["dropped"]:
                reasons.append(f"{tag}: box dropped at t = {ro['metrics']['dropped_s']} s")
            elif ro["metrics"]["slip_started_s"] is not None:
                reasons.append(f"{tag}: box slipped from t = {ro['metrics']['slip_started_s']:.2f} s "
                               f"({ro['metrics']['slip_max_mm']:.1f} mm, {ro['metrics']['rot_slip_max_deg']:.2f} deg)")
    return not reasons, reasons


# ---------------------------------------------------------------------------------------
# Jobs (run in the worker process or here)
# ---------------------------------------------------------------------------------------


def _load(name: str):
    from jaxgrasp import arms
    from jaxgrasp.scenario import bundled_path, load_scenario

    return arms.resolve_ik(load_scenario(bundled_path(name)))


def _opts(variant: str, N: int, points: int):
    from jaxgrasp.problem import OCPOptions

    return OCPOptions(variant=variant, formulation="reduced", N=N, constraint_points=points)


def warm_worker() -> float:
    """Import what the jobs need (JAX, MuJoCo, CasADi); returns the seconds it took."""
    t0 = time.perf_counter()
    import jaxgrasp.sim  # noqa: F401
    import jaxgrasp.plan_record  # noqa: F401

    return time.perf_counter() - t0


def crosscheck_job(name: str, variant: str, N: int, points: int) -> dict[str, Any]:
    """IPOPT's plan of one case: its record (JSON keys of ``jaxgrasp.solve``) and wall time."""
    from jaxgrasp.plan_record import run_casadi

    t0, c0 = time.perf_counter(), time.process_time()
    rec, ver = run_casadi(_load(name), _opts(variant, N, points))
    return {"record": rec, "within": bool(ver.within()), "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0}


def rollout_job(name: str, plan: dict[str, Any], t_squeeze: float, t_after: float) -> dict[str, Any]:
    """One C MuJoCo rollout of ``plan`` at the scenario's mu: :mod:`jaxgrasp.sim.metrics`, the
    eq. 36-37 indices recomputed by :func:`force_accuracy`, and the pad-force traces of
    Figs. 14-15 (|f_N| and |f_T| per pad, simulated and modelled)."""
    from jaxgrasp import sim

    scn = _load(name)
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


def _plan_of(rec: dict[str, Any]) -> dict[str, Any]:
    x = np.stack([np.asarray(rec[k], dtype=float) for k in ("s", "f_p", "s_dot", "fp_dot", "s_ddot", "fp_ddot")], -1)
    return {"t_e": float(rec["t_e"]), "x": x.tolist(), "u": rec["u"]}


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


def _provenance() -> dict[str, Any]:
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
    steps = len(cases) * (1 + int(cfg.crosschecked) + int(cfg.rollout))
    bar = Progress(steps, progress_stream)
    t_start, c_start = time.perf_counter(), time.process_time()
    timings: dict[str, float] = {}
    N, P = cfg.N, cfg.constraint_points
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    pool = None
    if cfg.crosschecked or cfg.rollout:
        pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
    try:
        if pool is not None:
            pool.submit(warm_worker)       # its imports overlap with the first plan
        cc_futs: dict[tuple[str, str], cf.Future] = {}
        if cfg.crosschecked:
            for v, n in cases:
                cc_futs[(n, v)] = pool.submit(crosscheck_job, n, v, N, P)
        ro_futs: dict[tuple[str, str], cf.Future] = {}

        def collect(wait: bool = False):
            """Take in the worker's finished jobs (all of them, waiting, if ``wait``)."""
            for key, fut in cc_futs.items():
                if key in rows and "crosscheck" not in rows[key] and (wait or fut.done()):
                    c = rows[key]["crosscheck"] = _crosscheck_row(rows[key], _result(fut), out)
                    bar.step(f"cross-check {rows[key]['scenario']} {key[1]}: " + (c.get("error") or
                             f"objective {c['rel_objective']:+.1e}, t_e {c['rel_t_e']:+.1e}"))
            for key, fut in ro_futs.items():
                if "rollout" not in rows[key] and not fut.cancelled() and (wait or fut.done()):
                    r = rows[key]["rollout"] = _result(fut)
                    r["where"] = "worker"
                    bar.step(f"rollout {rows[key]['scenario']} {key[1]}" +
                             (f": {r['error']}" if "error" in r else f" ({r['wall_s']:.1f} s)"))

        t_plan0 = time.perf_counter()
        from jaxgrasp.plots import plot_plan
        from jaxgrasp.plan_record import run_casadi, run_jax

        compiled = set()     # the programs a plan runs: the variant's solver program, the path shape's set-up
        vers = {}
        for v, n in cases:
            opts = _opts(v, N, P)
            needed = {("solver", v), ("set-up", scns[n].unlabelled().shape_key())} - compiled
            if cfg.solver == "jax" and needed:
                what = " and ".join(sorted({f"the N = {N} reduced {v} solver program" if k == "solver"
                                            else f"the set-up program for {scns[n].name}'s path shape"
                                            for k, _ in needed}))
                bar.note(f"compiling {what} ({P} constraint point(s) per interval; first run only, "
                         f"seconds from the persistent cache)")
            t0 = time.perf_counter()
            rec, ver = (run_jax if cfg.solver == "jax" else run_casadi)(scns[n], opts)
            wall = time.perf_counter() - t0
            if cfg.solver == "jax" and needed:
                compiled |= needed
                bar.note(f"  ready: compile {rec['compile_time_s']:.1f} s")
            label = scns[n].name
            stem = f"{label}_{v}_{cfg.solver}"
            (out / "plans" / f"{stem}.json").write_text(json.dumps(rec, indent=1))
            if cfg.rollout:
                ro_futs[(n, v)] = pool.submit(rollout_job, n, _plan_of(rec), cfg.t_squeeze, cfg.t_after)
            vers[(n, v)] = ver
            rows[(n, v)] = {
                "scenario": label, "variant": v, "solver": cfg.solver, "status": rec["status"],
                "message": rec["message"], "within": bool(ver.within()), "worst": list(ver.worst()),
                "metrics": {k: rec[k] for k in ("t_e", "objective", "f_p0", "f_p_max", "f_p_mean",
                                                "max_speed", "max_accel", "max_omega", "max_omega_dot",
                                                "max_joint_speed_ratio")},
                "violations": rec["violations"], "iterations": rec["iterations"],
                "solve_time_s": rec["solve_time_s"], "compile_time_s": rec["compile_time_s"],
                "plan_wall_s": wall, "plan_json": f"plans/{stem}.json", "figure": f"figures/plan_{label}_{v}.png",
            }
            bar.step(f"plan {label} {v}: {rec['status']}, t_e = {rec['t_e']:.3f} s ({wall:.1f} s)")
            collect()
        timings["planning_s"] = time.perf_counter() - t_plan0
        # the figures after the plans: the worker's rollouts run meanwhile
        t0 = time.perf_counter()
        for (n, v), ver in vers.items():
            r = rows[(n, v)]
            plot_plan(scns[n], ver, f"{r['scenario']} {v} reduced N = {N} ({cfg.solver})", out / r["figure"])
            collect()
        timings["figures_8_12_s"] = time.perf_counter() - t0
        bar.note(f"Figs. 8-12 of {len(vers)} plans drawn in {timings['figures_8_12_s']:.1f} s")
        # rollouts still queued in the worker are taken back and run here, last first
        t0 = time.perf_counter()
        for key in reversed(list(ro_futs)):
            if ro_futs[key].cancel():
                t1 = time.perf_counter()
                r = rows[key]["rollout"] = _guard(rollout_job, key[0], _plan_of(_read_plan(out, rows[key])),
                                                  cfg.t_squeeze, cfg.t_after)
                r["where"] = "main"
                bar.step(f"rollout {rows[key]['scenario']} {key[1]} (here, {time.perf_counter() - t1:.1f} s)")
                collect()
        timings["rollouts_here_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        collect(wait=True)
        timings["waiting_for_worker_s"] = time.perf_counter() - t0
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    bar.close()
    t0 = time.perf_counter()
    figs = _figs_14_15(cfg, [rows[(n, v)] for v, n in cases], out) if cfg.rollout else {}
    timings["outputs_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start
    timings["main_cpu_s"] = time.process_time() - c_start
    timings["worker_jobs_cpu_s"] = float(sum(
        r[k]["cpu_s"] for r in rows.values() for k in ("crosscheck", "rollout")
        if r.get(k) and "cpu_s" in r[k]))
    return _write_outputs(cfg, [rows[(n, v)] for v, n in cases], timings, figs, scns)


def _guard(fn, *args) -> dict[str, Any]:
    """``fn(*args)``, or ``{"error": ...}`` if it raises."""
    try:
        return fn(*args)
    except Exception as exc:  # noqa: BLE001 -- one failed job is reported, not fatal
        return {"error": f"{type(exc).__name__}: {exc}"}


def _result(fut: cf.Future) -> dict[str, Any]:
    try:
        return fut.result()
    except Exception as exc:  # noqa: BLE001
        return {"error": f"{type(exc).__name__}: {exc}"}


def _read_plan(out: Path, row: dict[str, Any]) -> dict[str, Any]:
    return json.loads((out / row["plan_json"]).read_text())


def _crosscheck_row(row: dict[str, Any], cc: dict[str, Any], out: Path) -> dict[str, Any]:
    if "error" in cc:
        return {"error": cc["error"], "flag": True}
    rec = cc["record"]
    path = f"plans/{row['scenario']}_{row['variant']}_casadi.json"
    (out / path).write_text(json.dumps(rec, indent=1))
    m = row["metrics"]
    rel_j = (m["objective"] - rec["objective"]) / abs(rec["objective"])
    rel_t = (m["t_e"] - rec["t_e"]) / abs(rec["t_e"])
    return {"status": rec["status"], "objective": rec["objective"], "t_e": rec["t_e"],
            "rel_objective": rel_j, "rel_t_e": rel_t, "within": cc["within"],
            "flag": bool(max(abs(rel_j), abs(rel_t)) > CROSSCHECK_TOL or rec["status"] != "converged"),
            "solve_time_s": rec["solve_time_s"], "wall_s": cc["wall_s"], "cpu_s": cc.get("cpu_s"),
            "plan_json": path}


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
    from jaxgrasp.scenario import GRAVITY

    mu_star = float(scn.mu_star)
    w = float(scn.mass) * GRAVITY
    return w / (2.0 * mu_star), w / mu_star


def _figs_14_15(cfg: CampaignConfig, rows, out: Path) -> dict[str, str]:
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


def _write_outputs(cfg: CampaignConfig, rows, timings, figs, scns) -> dict[str, Any]:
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


def _report(cfg: CampaignConfig, scns, rows, summary) -> str:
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
        for r in rows:
            c = r["crosscheck"]
            if "error" in c:
                L.append(f"| {r['scenario']} | {r['variant']} | error: {c['error']} | | | | | | | | **FLAG** |")
                continue
            L.append(f"| {r['scenario']} | {r['variant']} | {c['status']} | {r['metrics']['objective']:.8g} | "
                     f"{c['objective']:.8g} | {c['rel_objective']:+.1e} | {r['metrics']['t_e']:.5f} | "
                     f"{c['t_e']:.5f} | {c['rel_t_e']:+.1e} | {c['solve_time_s']:.2f} | "
                     f"{'**FLAG**' if c['flag'] else 'ok'} |")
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
        for r in rows:
            ro = r["rollout"]
            if "error" in ro:
                L.append(f"| {r['scenario']} | {r['variant']} | – | error: {ro['error']} | | | | | | |")
                continue
            m = ro["metrics"]
            held = not m["dropped"] and m["slip_started_s"] is None
            L.append(f"| {r['scenario']} | {r['variant']} | {'yes' if held else '**NO**'} | "
                     f"{m['dropped']} | {m['slip_max_mm']:.3f} | {m['rot_slip_max_deg']:.3f} | "
                     f"{_fmt(m['slip_started_s'])} | "
                     f"{m['track_err_max_mm']:.2f} | {m['friction_use_max_l']:.2f} / {m['friction_use_max_r']:.2f} | "
                     f"{ro['wall_s']:.1f} ({ro['where']}) |")
    else:
        L.append("Not run (`--no-rollout`).")
    tm = summary["timings"]
    L += ["", "## Timing (wall seconds)", "",
          f"- total {tm['total_s']:.1f}: planning loop {tm['planning_s']:.1f} (JAX compile and solves, or "
          f"IPOPT, with the fine-grid checks), Figs. 8-12 {tm.get('figures_8_12_s', 0.0):.1f}, rollouts "
          f"taken back from the worker {tm.get('rollouts_here_s', 0.0):.1f}, then waiting for the worker "
          f"{tm.get('waiting_for_worker_s', 0.0):.1f}, Figs. 14-15 and report {tm.get('outputs_s', 0.0):.1f}",
          f"- CPU seconds (this machine's load moves wall times): this process {tm['main_cpu_s']:.1f}, "
          f"the worker's jobs {tm['worker_jobs_cpu_s']:.1f}",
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


# ---------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxgrasp.campaign", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder (default runs/campaign-YYYYmmdd-HHMMSS; must be new or empty)")
    ap.add_argument("--solver", choices=("jax", "casadi"), default="jax")
    ap.add_argument("--scenarios", default="3D1,3D2,6D1,6D2", help="comma-separated bundled names or TOML files")
    ap.add_argument("--variants", default="const,vary")
    ap.add_argument("--N", type=int, default=100, help="intervals (default 100)")
    ap.add_argument("--points", type=int, default=4, help="constraint points per interval (default 4)")
    ap.add_argument("--node-only", action="store_true", help="constrain the nodes only (as the paper)")
    ap.add_argument("--no-rollout", action="store_true")
    ap.add_argument("--no-crosscheck", action="store_true")
    ap.add_argument("--t-squeeze", type=float, default=3.0, help="s, squeeze-up before each rollout (default 3)")
    ap.add_argument("--t-after", type=float, default=0.5, help="s, hold after each rollout's motion (default 0.5)")
    args = ap.parse_args(argv)
    from jaxgrasp.extras import MissingExtra, require
    from jaxgrasp.scenario import ScenarioError

    out = args.out or Path("runs") / datetime.datetime.now().strftime("campaign-%Y%m%d-%H%M%S")
    try:
        cfg = CampaignConfig(out=out, solver=args.solver,
                             scenarios=tuple(s for s in args.scenarios.split(",") if s),
                             variants=tuple(s for s in args.variants.split(",") if s), N=args.N,
                             constraint_points=1 if args.node_only else args.points,
                             crosscheck=not args.no_crosscheck, rollout=not args.no_rollout,
                             t_squeeze=args.t_squeeze, t_after=args.t_after)
        scns = prepare(cfg)
        if cfg.rollout:
            require("mujoco", "sim", "the campaign's rollouts (--no-rollout skips them)")
        if cfg.crosschecked or cfg.solver == "casadi":
            require("casadi", "reference", "the IPOPT reference (--no-crosscheck skips the cross-check)")
    except (ScenarioError, ValueError, MissingExtra) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary = run_campaign(cfg, scns=scns)
    print(f"report: {out / 'report.md'}  ({summary['timings']['total_s']:.1f} s)")
    if not summary["ok"]:
        for r in summary["reasons"]:
            print(f"jaxgrasp.campaign: {r}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
