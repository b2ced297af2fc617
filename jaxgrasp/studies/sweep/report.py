"""The sweep's outputs: results.csv, results.json, summary.md and the plots, and the check
that a sweep never writes over another one's results.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from pathlib import Path

import numpy as np

from jaxgrasp.ocp.plan import METRIC_KEYS
from jaxgrasp.studies.sweep.grammar import SweepConfig, SweepError
from jaxgrasp.studies.sweep.store import MANIFEST, write_atomic

ROW_METRICS = METRIC_KEYS
"""The plan metrics of a row (those of the plan JSON)."""

RESULT_FILES = ("results.json", "results.csv", "summary.md")


def check_output_folder(cfg: SweepConfig) -> None:
    """SweepError when ``cfg.out`` is a file, or a folder holding a sweep's results and
    ``cfg.overwrite`` is not set (nor ``cfg.resume``, for a folder of chunks): a sweep never
    overwrites another one silently."""
    out = cfg.out
    if out is None or not out.exists():
        return
    if not out.is_dir():
        raise SweepError(f"--out {out}: exists and is not a folder")
    held = [f for f in RESULT_FILES if (out / f).exists()]
    if held and not cfg.overwrite and not (cfg.resume and (out / MANIFEST).exists()):
        raise SweepError(f"--out {out}: holds another sweep's results ({', '.join(held)}); "
                         "choose another folder or pass --overwrite")


SUMMARY_ROWS_MAX = 50
"""Points up to which summary.md holds one row per point; above, quantiles and the failures
(results.csv keeps every row)."""

QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
SUMMARY_METRICS = (("t_e", "t_e [s]"), ("f_p0", "f_p(0) [N]"), ("f_p_max", "f_p,max [N]"),
                   ("f_p_mean", "f_p,med [N]"), ("objective", "objective"))
FAILURES_LISTED = 200
"""Failed points listed by name in a many-point summary (the rest are counted)."""


def write_results(out: Path, cfg: SweepConfig, rows: list[dict], min_mu: dict, min_mu_bound: dict | None = None,
                  solver: dict | None = None, timings=None, processes: list[dict] | None = None):
    """results.csv, summary.md, the plots and results.json of the sweep's rows into ``out``;
    ``solver``: what solved them (the back end's ``describe()``); ``timings``: a callable
    giving results.json's ``timings`` (called last, so the reports' own seconds are in it);
    ``processes``: the record of every process that solved chunks of it (host, pid, devices,
    chunks, timings; :func:`jaxgrasp.studies.sweep.store.processes`)."""
    import time

    t0 = time.perf_counter()
    min_mu_bound = min_mu_bound or {}
    keys = list(cfg.values)
    cols = ["scenario", "variant", *keys, "solver", "status"] + list(ROW_METRICS)
    extra = sorted({k for r in rows for k in r if k not in cols and k != "message"})
    cols += extra + ["message"]
    fh = io.StringIO(newline="")
    w = csv.DictWriter(fh, fieldnames=cols)
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in cols})
    write_atomic(out / "results.csv", fh.getvalue().encode())     # whole or absent, whenever read
    lines = [f"# Sweep over {', '.join(keys)}", "", f"solver {cfg.solver}, formulation {cfg.formulation}, N = {cfg.N}, "
             f"{'node-only' if cfg.node_only else '4 constraint points per interval'}", ""]
    many = len(rows) > SUMMARY_ROWS_MAX
    if many:
        lines += [f"{len(rows)} points: quantiles over the converged points of each path and variant, and the "
                  "points that did not converge; every point is in results.csv.", ""]
    for scn in dict.fromkeys(r["scenario"] for r in rows):
        for variant in cfg.variants:
            mine = [r for r in rows if r["scenario"] == scn and r["variant"] == variant]
            lines += [f"## {scn} ({variant})", ""] + _min_mu_lines(scn, variant, min_mu, min_mu_bound)
            lines += _quantile_lines(mine) if many else _point_lines(cfg, keys, mine)
            lines.append("")
    if many:
        lines += _failure_lines(keys, rows)
    lines += ["## Plots", ""] + [f"- {key}: [sweep_{key.replace('.', '_')}.png](sweep_{key.replace('.', '_')}.png)"
                                 for key in cfg.values] + [""]
    write_atomic(out / "summary.md", "\n".join(lines).encode())
    _plots(out, cfg, rows, min_mu)
    from jaxgrasp.runtime.provenance import provenance

    record = {"config": {**dataclasses.asdict(cfg), "out": str(out)}, "jaxgrasp": provenance(), "solver": solver,
              "rows": rows, "min_mu": min_mu, "min_mu_bound": min_mu_bound}
    if processes is not None:
        record["processes"] = processes
    if timings is not None:
        record["timings"] = timings(time.perf_counter() - t0)
    write_atomic(out / "results.json", json.dumps(record, indent=1, default=str).encode())


def _min_mu_lines(scn: str, variant: str, min_mu: dict, min_mu_bound: dict) -> list[str]:
    """The minimal mu of the convex bound and of the plans, where the sweep found them."""
    lines = []
    if min_mu_bound.get(scn) is not None:
        lines += [f"minimal mu of the convex bound (SOCP, any speed): {min_mu_bound[scn]:.4f} "
                  "(no plan exists below it)", ""]
    if f"{scn}/{variant}" in min_mu:
        m = min_mu[f"{scn}/{variant}"]
        lines += [f"minimal feasible mu of the plans (bisection to 1e-3): {m:.4f}" if m is not None
                  else "minimal feasible mu of the plans: not bracketed (every swept mu feasible)", ""]
    return lines


def _point_lines(cfg: SweepConfig, keys: list[str], mine: list[dict]) -> list[str]:
    """One table row per point (a sweep of few points)."""
    gap = ["t_e_bound", "gap_t_e", "objective_bound", "gap_objective"] if cfg.bound else []
    heads = ["t_e bound [s]", "t_e gap", "J bound", "J gap"] if cfg.bound else []
    lines = ["| " + " | ".join(keys + ["status", "t_e [s]", "f_p(0) [N]", "f_p,max [N]", "f_p,med [N]"]
                               + heads) + " |", "|" + "---|" * (len(keys) + 5 + len(heads))]
    for r in mine:
        def f(k):
            v = r.get(k)
            if isinstance(v, (int, float)) and k.startswith("gap_"):
                return f"{100 * v:+.2f} %"
            return f"{v:.4g}" if isinstance(v, (int, float)) else "-"
        lines.append("| " + " | ".join([f(k) for k in keys] + [r["status"]] + [f(k) for k in ("t_e", "f_p0", "f_p_max", "f_p_mean")]
                                       + [f(k) for k in gap]) + " |")
    return lines


def _quantile_lines(mine: list[dict]) -> list[str]:
    """The quantiles of t_e, f_p and the objective over the converged points of one group."""
    ok = [r for r in mine if r["status"] == "converged"]
    lines = [f"{len(ok)} of {len(mine)} points converged.", ""]
    if not ok:
        return lines
    cols = [np.array([float(r.get(k, np.nan)) for r in ok]) for k, _ in SUMMARY_METRICS]
    lines += ["| quantile | " + " | ".join(lab for _, lab in SUMMARY_METRICS) + " |",
              "|---|" + "---|" * len(SUMMARY_METRICS)]
    names = {0.0: "min", 0.5: "median", 1.0: "max"}
    for q in QUANTILES:
        vals = [f"{np.nanquantile(c, q):.4g}" if np.any(np.isfinite(c)) else "-" for c in cols]
        lines.append(f"| {names.get(q, f'{100 * q:g} %')} | " + " | ".join(vals) + " |")
    return lines


def _failure_lines(keys: list[str], rows: list[dict]) -> list[str]:
    """Every point that did not converge (the first FAILURES_LISTED by name, the rest counted)."""
    bad = [r for r in rows if r["status"] != "converged"]
    lines = [f"## Points that did not converge ({len(bad)})", ""]
    if not bad:
        return lines + ["None.", ""]
    lines += ["| scenario | variant | " + " | ".join(keys) + " | status | message |",
              "|---|---|" + "---|" * (len(keys) + 2)]
    for r in bad[:FAILURES_LISTED]:
        vals = [f"{r[k]:.6g}" if isinstance(r.get(k), (int, float)) else str(r.get(k, "-")) for k in keys]
        msg = str(r.get("message") or "").replace("|", "/").replace("\n", " ")[:120]
        lines.append(f"| {r['scenario']} | {r['variant']} | " + " | ".join(vals) + f" | {r['status']} | {msg} |")
    if len(bad) > FAILURES_LISTED:
        lines.append(f"\n… and {len(bad) - FAILURES_LISTED} more (results.csv).")
    return lines + [""]


def _plots(out: Path, cfg: SweepConfig, rows: list[dict], min_mu: dict):
    """t_e, f_p,max and f_p,med against each swept key (the minimal mu dotted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for key in cfg.values:
        fig, ax = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
        for scn in dict.fromkeys(r["scenario"] for r in rows):
            for variant in cfg.variants:
                mine = [r for r in rows if r["scenario"] == scn and r["variant"] == variant]
                xs = np.array([r[key] for r in mine])
                ok = np.array([r["status"] == "converged" for r in mine])
                te = np.array([r.get("t_e", np.nan) if r["status"] == "converged" else np.nan for r in mine], float)
                fmax = np.array([r.get("f_p_max", np.nan) if r["status"] == "converged" else np.nan for r in mine], float)
                fmed = np.array([r.get("f_p_mean", np.nan) if r["status"] == "converged" else np.nan for r in mine], float)
                lab = f"{scn} {variant}"
                (l,) = ax[0].plot(xs, te, "o-", label=lab)
                if cfg.bound:
                    tb = np.array([r.get("t_e_bound", np.nan) for r in mine], float)
                    ax[0].plot(xs, tb, "--", color=l.get_color(), lw=1, label=f"{lab} convex bound")
                ax[0].plot(xs[~ok], np.full((~ok).sum(), np.nanmin(te) if np.any(ok) else 0.0), "x",
                           color=l.get_color())
                ax[1].plot(xs, fmax, "o-", color=l.get_color(), label=f"{lab} f_p,max")
                ax[1].plot(xs, fmed, "s--", color=l.get_color(), label=f"{lab} f_p,med")
                m = min_mu.get(f"{scn}/{variant}")
                if key == "mu" and m is not None:
                    for a in ax:
                        a.axvline(m, color=l.get_color(), ls=":", lw=1)
        ax[0].set(xlabel=key, ylabel="t_e [s]", title="final time (x: infeasible / failed; dotted: minimal mu"
                  + ("; dashed: the convex lower bound)" if cfg.bound else ")"))
        ax[1].set(xlabel=key, ylabel="N", title="internal force")
        ax[0].legend(fontsize=7)
        ax[1].legend(fontsize=6, ncol=2)
        fig.savefig(out / f"sweep_{key.replace('.', '_')}.png", dpi=110)
        plt.close(fig)
