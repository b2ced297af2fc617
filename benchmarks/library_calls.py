"""The differentiable plan called from a researcher's own code: what each call costs against a solve.

    python benchmarks/library_calls.py [--scenario 3D1] [--variant vary] [--N 40] [--batch 64]
        [--out benchmarks/results/library_calls]

The README's example (``sensitivity.plan_outputs`` with ``OCPOptions(variant, N=N)``), each
case in a fresh process, first with an empty compile cache (cold) and then again with the
cache that run left (warm). In each process, in this order: the first plain call
``t_e(scn.replace(mu=...))`` (set-up, solve and figures, compiling or loading whatever is not
yet held), five later plain calls at other values of mu (each must cost a solve, not a trace),
the first ``jax.grad`` of t_e* in mu and two later ones, the solve's own time (the planner's
programs, as ``planner.timed_solve`` times them: median of 5), ``--batch`` single solves one
after another (the planner's ``solve_ocp``), and ``jax.jit(jax.vmap(jax.grad(...)))`` over
``--batch`` values of mu, its first call (trace, compile or load, run) and a second at other
values. The trace counter of :data:`jaxgrasp.planning.sensitivity.TRACES` and JAX's own count of
traced and compiled programs are recorded per step. Targets (warm cache, new process): first
grad <= 10 s; every later plain call <= 2 x the solve; the vmapped gradient <= 3 x the
``--batch`` single solves. Writes ``OUT.json`` and ``OUT.md``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def child(args) -> dict:
    t0 = time.perf_counter()
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxgrasp
    from jaxgrasp.model import arms
    from jaxgrasp.ocp.problem import OCPOptions
    from jaxgrasp.planning import sensitivity as sens
    from jaxgrasp.planning.planner import solve_ocp, timed_solve

    events = {"traces": 0, "compiles": 0}

    def listen(event, duration, **kw):
        if event == "/jax/core/compile/jaxpr_trace_duration":
            events["traces"] += 1
        elif event == "/jax/core/compile/backend_compile_duration":
            events["compiles"] += 1

    jax.monitoring.register_event_duration_secs_listener(listen)
    scn = arms.resolve_ik(jaxgrasp.load_scenario(args.scenario)).unlabelled()
    opts = OCPOptions(args.variant, N=args.N)
    t_import = time.perf_counter() - t0
    mu0 = float(scn.mu)
    out: dict = {"import_and_ik_s": t_import, "steps": {}}

    def t_e(s):
        return sens.plan_outputs(s, opts).t_e

    def step(name, fn):
        before = dict(events), dict(sens.TRACES)
        t = time.perf_counter()
        val = jax.block_until_ready(fn())
        dt = time.perf_counter() - t
        rec = {"s": dt, "jax_traces": events["traces"] - before[0]["traces"],
               "jax_compiles": events["compiles"] - before[0]["compiles"],
               "own_traces": sum(sens.TRACES.values()) - sum(before[1].values())}
        out["steps"].setdefault(name, []).append(rec)
        print(f"  {name:<14s} {dt:8.2f} s  traces {rec['jax_traces']:4d} (own {rec['own_traces']})  "
              f"compiles {rec['jax_compiles']:4d}", flush=True)
        return val

    step("first_call", lambda: t_e(scn.replace(mu=mu0)))
    for k in range(5):
        step("later_call", lambda: t_e(scn.replace(mu=mu0 * (1.0 + 0.01 * (k + 1)))))
    grad = jax.grad(lambda mu: t_e(scn.replace(mu=mu)))
    g0 = step("first_grad", lambda: grad(mu0))
    for k in range(2):
        step("later_grad", lambda: grad(mu0 * (1.0 - 0.01 * (k + 1))))
    h = 1e-5 * mu0
    fd = (float(t_e(scn.replace(mu=mu0 + h))) - float(t_e(scn.replace(mu=mu0 - h)))) / (2 * h)
    out["dte_dmu"] = {"implicit": float(g0), "central_difference": fd}
    _, _, t_solve = timed_solve(scn.replace(mu=mu0), opts, repeats=5)
    out["solve_s"] = t_solve
    mus = np.linspace(0.8 * mu0, 1.2 * mu0, args.batch)
    solve_ocp(scn.replace(mu=mus[0]), opts)
    t = time.perf_counter()
    for m in mus:
        jax.block_until_ready(solve_ocp(scn.replace(mu=m), opts).t_e)
    out["single_solves_s"] = time.perf_counter() - t
    vg = jax.jit(jax.vmap(jax.grad(lambda mu: t_e(scn.replace(mu=mu)))))
    gb = step("vmapped_grad", lambda: vg(jnp.asarray(mus)))
    step("vmapped_grad", lambda: vg(jnp.asarray(mus * 1.01)))
    out["vmapped_grad_check"] = {"mu": float(mus[0]), "vmapped": float(gb[0]),
                                 "single": float(grad(float(mus[0])))}
    return out


def summarise(rec: dict) -> dict:
    s = rec["steps"]
    solve = rec["solve_s"]
    later = [r["s"] for r in s["later_call"]]
    return {"solve_s": solve, "first_call_s": s["first_call"][0]["s"], "later_call_max_s": max(later),
            "later_call_over_solve": max(later) / solve, "first_grad_s": s["first_grad"][0]["s"],
            "later_grad_s": max(r["s"] for r in s["later_grad"]),
            "single_solves_s": rec["single_solves_s"], "vmapped_grad_first_s": s["vmapped_grad"][0]["s"],
            "vmapped_grad_second_s": s["vmapped_grad"][1]["s"],
            "vmapped_first_over_singles": s["vmapped_grad"][0]["s"] / rec["single_solves_s"],
            "vmapped_second_over_singles": s["vmapped_grad"][1]["s"] / rec["single_solves_s"],
            "later_call_traces": sum(r["jax_traces"] + r["own_traces"] for r in s["later_call"]),
            "later_grad_own_traces": sum(r["own_traces"] for r in s["later_grad"]),
            "later_grad_compiles": sum(r["jax_compiles"] for r in s["later_grad"])}


def run_case(label: str, cache: Path, args) -> dict:
    env = dict(os.environ, JAXGRASP_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    cmd = [sys.executable, __file__, "--child", "--scenario", args.scenario, "--variant", args.variant,
           "--N", str(args.N), "--batch", str(args.batch)]
    print(f"{label} cache ({cache}):", flush=True)
    t = time.perf_counter()
    p = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    lines = p.stdout.splitlines()
    if p.returncode != 0 or not lines:
        raise SystemExit(f"{label}: child failed (rc {p.returncode})")
    rec = json.loads(lines[-1])
    rec["process_s"] = time.perf_counter() - t
    return rec


def markdown(res: dict) -> str:
    a = res["args"]
    lines = [f"# The differentiable plan from a researcher's code: calls against a solve",
             "",
             f"`python benchmarks/library_calls.py --scenario {a['scenario']} --variant {a['variant']} --N {a['N']} "
             f"--batch {a['batch']}`, {res['date']}, {res['machine']}, commit {res['commit']}. {res['note']}",
             "",
             "Each column is one fresh process; cold: an empty `JAXGRASP_CACHE_DIR`, warm: the cache the cold "
             "run left. The solve: the planner's set-up and solver programs, median of 5 (`timed_solve`).",
             "",
             "| | cold | warm | target (warm) |", "|---|---|---|---|"]
    c, w = res["cold"]["summary"], res["warm"]["summary"]
    rows = [("solve [s]", "solve_s", "{:.3f}", ""),
            ("first plain call [s]", "first_call_s", "{:.2f}", ""),
            ("later plain calls, slowest of 5 [s]", "later_call_max_s", "{:.3f}", ""),
            ("  / solve", "later_call_over_solve", "{:.2f}", "<= 2"),
            ("traces in the later plain calls", "later_call_traces", "{:d}", "0"),
            ("first jax.grad [s]", "first_grad_s", "{:.2f}", "<= 10"),
            ("later jax.grad, slower of 2 [s]", "later_grad_s", "{:.3f}", ""),
            ("compiles in the later grads", "later_grad_compiles", "{:d}", "0"),
            (f"{a['batch']} single solves one after another [s]", "single_solves_s", "{:.2f}", ""),
            (f"jit(vmap(grad)) over {a['batch']} mu, first call [s]", "vmapped_grad_first_s", "{:.2f}", ""),
            ("  / the single solves", "vmapped_first_over_singles", "{:.2f}", "<= 3"),
            ("the same program, second call [s]", "vmapped_grad_second_s", "{:.2f}", ""),
            ("  / the single solves", "vmapped_second_over_singles", "{:.2f}", "")]
    for name, key, fmt, target in rows:
        lines.append(f"| {name} | {fmt.format(c[key])} | {fmt.format(w[key])} | {target} |")
    for label in ("cold", "warm"):
        d = res[label]["dte_dmu"]
        v = res[label]["vmapped_grad_check"]
        lines.append("")
        lines.append(f"{label}: dt_e*/dmu {d['implicit']:.8g} (central difference {d['central_difference']:.8g}); "
                     f"vmapped at mu = {v['mu']:.4g}: {v['vmapped']:.8g} (single grad {v['single']:.8g}); "
                     f"whole process {res[label]['process_s']:.0f} s")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="3D1")
    ap.add_argument("--variant", default="vary")
    ap.add_argument("--N", type=int, default=40)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/library_calls"))
    ap.add_argument("--date", default=datetime.date.today().isoformat())
    ap.add_argument("--note", default="")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args)))
        return
    cache = Path(tempfile.mkdtemp(prefix="library-calls-"))
    try:
        res = {"args": {k: getattr(args, k) for k in ("scenario", "variant", "N", "batch")}, "date": args.date,
               "machine": f"{os.cpu_count()}-core {platform.machine()}", "note": args.note,
               "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                        cwd=ROOT).stdout.strip()}
        for label in ("cold", "warm"):
            rec = run_case(label, cache, args)
            rec["summary"] = summarise(rec)
            res[label] = rec
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    out.with_suffix(".md").write_text(markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()
