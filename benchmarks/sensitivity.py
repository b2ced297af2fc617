"""Cost of the implicit derivative of the optimum against a solve and against finite differences.

    python benchmarks/sensitivity.py [--scenario 3D1] [--variant const] [--N 100] [--points 4]
        [--repeats 3] [--out benchmarks/results/sensitivity]

On one plan (CPU): the median time of the solve (set-up and solver programs, as
``planner.timed_solve`` times it), of one reverse-mode gradient of t_e* with respect to every
numeric scenario field (control points included: one program, one transposed KKT solve), of
the four-figure gradient program of the command line (t_e*, J*, f_p(0), f_p,max, envelope and
degeneracy report), and of one forward-mode derivative (one direction); finite differences
would cost 2 re-solves per parameter (the number of parameters times twice the solve time).
Compile times are reported apart (lower + compile, then a blocked call). Writes
``OUT.json`` and ``OUT.md``. The issue's target: one reverse gradient <= 0.3 x a solve.

    python benchmarks/sensitivity.py --gpu-batch 1024 [--mu 0.3:0.7] [--N 100] [--points 4]
        [--variant vary] [--out benchmarks/results/sensitivity_batch]

times instead one vmapped program of B = 1,024 dt_e*/dmu (the whole differentiable solve:
set-up, solver and implicit derivative, ``jax.vmap(jax.grad(...))`` over B values of mu) on
whatever device JAX finds (an NVIDIA H100 is the issue's target; small B and N run on a CPU
too), with its compile time apart, and checks three entries against the unbatched program
(relative difference, against at least 1e-6 s). The variant defaults to vary there: in const
t_e* of 3D1 does not depend on mu (the joint speeds and jerk set it), so dt_e*/dmu is zero.
Writes ``OUT_<platform>_b<B>.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxgrasp  # noqa: F401  (x64)
from jaxgrasp.model import arms
from jaxgrasp.planning import sensitivity
from jaxgrasp.planning.planner import timed_solve
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import bundled_path, load_scenario


def _time(fn, args, repeats):
    t0 = time.perf_counter()
    exe = jax.jit(fn).lower(*args).compile()
    t_compile = time.perf_counter() - t0
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(exe(*args))
        times.append(time.perf_counter() - t0)
    return out, t_compile, float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="3D1")
    ap.add_argument("--variant", default=None, choices=("const", "vary"),
                    help="default const; vary with --gpu-batch (const's t_e* does not move with mu on 3D1)")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--gpu-batch", type=int, default=0, metavar="B",
                    help="time a vmapped batch of B dt_e*/dmu instead (see the docstring)")
    ap.add_argument("--mu", default="0.3:0.7", help="lo:hi of the batch's mu values (--gpu-batch)")
    args = ap.parse_args(argv)
    if args.gpu_batch:
        args.variant = args.variant or "vary"
        return batch_main(args, argv)
    args.variant = args.variant or "const"
    args.out = args.out or Path("benchmarks/results/sensitivity")
    scn = arms.resolve_ik(load_scenario(bundled_path(args.scenario)))
    opts = OCPOptions(variant=args.variant, N=args.N, constraint_points=args.points)
    sol, t_solve_compile, t_solve = timed_solve(scn, opts, repeats=args.repeats)
    print(f"solve: {t_solve:.3f} s (compile {t_solve_compile:.1f} s), status {sol.status_enum.label}, "
          f"t_e {float(sol.t_e):.6g} s", flush=True)
    scn_u = scn.unlabelled()
    point = sensitivity.plan_point(sol)
    num = sensitivity.numeric(scn_u)
    n_params = int(sum(np.size(v) for v in num.values()))

    def grad_te(scn_, point_):
        return jax.grad(lambda nm: sensitivity.outputs_at(sensitivity.with_numeric(scn_, nm), point_, opts).t_e)(
            sensitivity.numeric(scn_))

    g, c_rev, t_rev = _time(grad_te, (scn_u, point), args.repeats)
    print(f"reverse gradient of t_e over {n_params} parameters: {t_rev:.3f} s (compile {c_rev:.1f} s), "
          f"{t_rev / t_solve:.2f} x the solve", flush=True)

    def jvp_mu(scn_, point_):
        nm = sensitivity.numeric(scn_)
        tan = {f: jnp.zeros_like(v) for f, v in nm.items()}
        tan["mu"] = jnp.ones_like(nm["mu"])
        return jax.jvp(lambda x: sensitivity.outputs_at(sensitivity.with_numeric(scn_, x), point_, opts).t_e,
                       (nm,), (tan,))[1]

    d_mu, c_fwd, t_fwd = _time(jvp_mu, (scn_u, point), args.repeats)
    print(f"forward derivative dt_e/dmu: {t_fwd:.3f} s (compile {c_fwd:.1f} s); {float(d_mu):.6g} "
          f"(reverse {float(g['mu']):.6g})", flush=True)
    prog = sensitivity._gradient_program(opts)
    (_, _, _, deg_arr), c_all, t_all = _time(lambda s, p: prog(s, p, sensitivity.ImplicitConfig()), (scn_u, point),
                                             args.repeats)
    print(f"command-line program (4 gradients + envelope + degeneracy): {t_all:.3f} s (compile {c_all:.1f} s)",
          flush=True)
    deg = sensitivity._degeneracy_record(jax.device_get(deg_arr), sol, sensitivity.ImplicitConfig())
    rec = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": "python benchmarks/sensitivity.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": f"{platform.processor() or platform.machine()}, {jax.devices()[0].platform}",
        "scenario": args.scenario, "variant": args.variant, "N": args.N, "constraint_points": args.points,
        "status": sol.status_enum.label, "t_e": float(sol.t_e), "n_params": n_params,
        "solve_s": t_solve, "solve_compile_s": t_solve_compile,
        "reverse_gradient_s": t_rev, "reverse_gradient_compile_s": c_rev, "reverse_over_solve": t_rev / t_solve,
        "forward_derivative_s": t_fwd, "forward_compile_s": c_fwd,
        "cli_program_s": t_all, "cli_program_compile_s": c_all,
        "finite_differences_s": 2 * n_params * t_solve,
        "kkt_residual": float(deg_arr["kkt_residual"]),
        "degenerate": deg,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(rec, indent=1))
    md = [f"# Implicit sensitivities: cost against a solve ({rec['date']})", "",
          f"`{rec['command']}` on {rec['machine']}; {args.scenario} {args.variant}, N = {args.N}, "
          f"{args.points} constraint points per interval; medians of {args.repeats}.", "",
          "| what | time (s) | compile (s) | x solve |", "|---|---|---|---|",
          f"| solve (set-up + solver) | {t_solve:.3f} | {t_solve_compile:.1f} | 1 |",
          f"| reverse gradient of t_e*, all {n_params} numeric fields | {t_rev:.3f} | {c_rev:.1f} | "
          f"{t_rev / t_solve:.2f} |",
          f"| forward derivative dt_e*/dmu (one direction) | {t_fwd:.3f} | {c_fwd:.1f} | {t_fwd / t_solve:.2f} |",
          f"| CLI program: 4 gradients + envelope + degeneracy | {t_all:.3f} | {c_all:.1f} | "
          f"{t_all / t_solve:.2f} |",
          f"| finite differences (2 re-solves x {n_params}) | {2 * n_params * t_solve:.1f} | | {2 * n_params} |",
          "", f"KKT solve relative residual {rec['kkt_residual']:.1e}; degenerate rows {deg['count']}."]
    args.out.with_suffix(".md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


def batch_main(args, argv) -> None:
    """``--gpu-batch B``: one vmapped program of B dt_e*/dmu, compile and run timed apart."""
    from jaxgrasp.nlp import SolverConfig, Status

    B = args.gpu_batch
    lo, hi = (float(x) for x in args.mu.split(":"))
    scn = arms.resolve_ik(load_scenario(bundled_path(args.scenario))).unlabelled()
    opts = OCPOptions(variant=args.variant, N=args.N, constraint_points=args.points)
    cfg = SolverConfig()
    mus = jnp.linspace(lo, hi, B)

    def t_e_of(mu):
        out = sensitivity.plan_outputs(scn.replace(mu=mu), opts, cfg)
        return out.t_e, out.status

    def batch(m):
        (t_e, status), dmu = jax.vmap(jax.value_and_grad(t_e_of, has_aux=True))(m)
        return t_e, status, dmu

    dev = jax.devices()[0]
    print(f"{B} dt_e*/dmu, mu in [{lo}, {hi}], {args.scenario} {args.variant}, N = {args.N}, "
          f"{args.points} points, on {dev.device_kind} ({dev.platform})", flush=True)
    t0 = time.perf_counter()
    exe = jax.jit(batch).lower(mus).compile()
    t_compile = time.perf_counter() - t0
    print(f"compiled in {t_compile:.1f} s", flush=True)
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        t_e, status, dmu = jax.block_until_ready(exe(mus))
        times.append(time.perf_counter() - t0)
    t_run = float(np.median(times))
    t_e, status, dmu = (np.asarray(x) for x in jax.device_get((t_e, status, dmu)))
    ok = status == int(Status.CONVERGED)
    # a few entries against the single (unbatched) program
    single = jax.jit(jax.grad(lambda x: t_e_of(x)[0]))
    idx = sorted({0, B // 2, B - 1})
    worst = 0.0
    for i in idx:
        ref = float(single(mus[i]))
        if ok[i]:
            worst = max(worst, abs(float(dmu[i]) - ref) / max(abs(ref), 1e-6))
    rec = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": "python benchmarks/sensitivity.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": f"{platform.processor() or platform.machine()}, {dev.platform}, {dev.device_kind}",
        "devices": len(jax.devices()), "scenario": args.scenario, "variant": args.variant, "N": args.N,
        "constraint_points": args.points, "batch": B, "mu": [lo, hi], "compile_s": t_compile, "run_s": t_run,
        "per_derivative_ms": 1e3 * t_run / B, "converged": int(ok.sum()),
        "dte_dmu_range": [float(np.nanmin(dmu[ok])), float(np.nanmax(dmu[ok]))] if ok.any() else None,
        "batched_vs_single_max_rel": worst,
    }
    out = args.out or Path("benchmarks/results/sensitivity_batch")
    out = out.with_name(f"{out.name}_{dev.platform}_b{B}")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(rec, indent=1))
    md = [f"# A vmapped batch of {B} dt_e*/dmu ({rec['date']})", "",
          f"`{rec['command']}` on {rec['machine']}; {args.scenario} {args.variant}, N = {args.N}, "
          f"{args.points} constraint points, mu in [{lo}, {hi}]; median of {args.repeats} runs.", "",
          "| batch | compile (s) | run (s) | per derivative (ms) | converged | batched vs single (max rel.) |",
          "|---|---|---|---|---|---|",
          f"| {B} | {t_compile:.1f} | {t_run:.3f} | {rec['per_derivative_ms']:.2f} | {rec['converged']}/{B} | "
          f"{worst:.1e} |"]
    out.with_suffix(".md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
