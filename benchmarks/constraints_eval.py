"""Benchmark: evaluate the path-constraint set of every bundled scenario on 1,000 samples.

For each scenario the motion law is a rest-to-rest septic smoothstep s(tau) over a duration
T (``--duration``, default 3 s), sampled at ``--samples`` points, with a constant prestress
f_p. Timed functions (the scenario is a traced argument, as in a solver or a sweep):

* ``no_slip``        friction.no_slip_constraints -> (N, 10)
* ``required_fp``    friction.required_fp -> (N,)
* ``no_slip_jac``    per-sample Jacobian of the 10 rows wrt (s, s_dot, s_ddot, f_p) -> (N, 10, 4)
* ``joint_speeds``   arms.joint_speeds_path -> (N, 12)   (if jaxgrasp.model.arms exists)
* ``all``            no-slip rows and |q_dot| - qdot_max rows, concatenated -> (N, 22)

Compilation (``jax.jit(f).lower(...).compile()``) and execution (median of repeated calls,
each ``block_until_ready``) are timed separately. Prints a table and writes
``benchmarks/results/constraints_eval.json``.

    python benchmarks/constraints_eval.py [--samples 1000] [--repeats 50]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp

import jaxgrasp  # noqa: F401  (float64)
from jaxgrasp.model import friction
from jaxgrasp.model.scenario import BUNDLED, bundled_path, load_scenario

try:
    from jaxgrasp.model import arms
except ImportError:  # the arm model is optional for this benchmark
    arms = None

OUT = Path(__file__).resolve().parent / "results" / "constraints_eval.json"


def motion_law(n: int, duration: float):
    """Septic smoothstep s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7, tau = t / T."""
    tau = jnp.linspace(0.0, 1.0, n)
    s = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
    ds = 140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6
    dds = 420 * tau**2 - 1680 * tau**3 + 2100 * tau**4 - 840 * tau**5
    return s, ds / duration, dds / duration**2


def time_fn(fn, args, repeats: int) -> dict:
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = compiled(*args)
    jax.block_until_ready(out)  # warm-up
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    shape = [list(x.shape) for x in jax.tree_util.tree_leaves(out)]
    return dict(compile_s=compile_s, run_median_s=statistics.median(runs), run_min_s=min(runs),
                repeats=repeats, out_shape=shape[0] if len(shape) == 1 else shape)


def functions():
    def no_slip(scn, s, sd, sdd, fp):
        return friction.no_slip_constraints(scn, s, sd, sdd, fp)

    def required_fp(scn, s, sd, sdd, fp):
        return friction.required_fp(scn, s, sd, sdd)

    def no_slip_jac(scn, s, sd, sdd, fp):
        one = lambda x: friction.no_slip_constraints(scn, x[0], x[1], x[2], x[3])  # noqa: E731
        return jax.vmap(jax.jacfwd(one))(jnp.stack([s, sd, sdd, fp], -1))

    fns = dict(no_slip=no_slip, required_fp=required_fp, no_slip_jac=no_slip_jac)
    if arms is not None:
        def joint_speeds(scn, s, sd, sdd, fp):
            return arms.joint_speeds_path(scn, s, sd)

        def all_rows(scn, s, sd, sdd, fp):
            qd = arms.joint_speeds_path(scn, s, sd)
            qmax = jnp.concatenate([scn.qdot_max, scn.qdot_max])
            return jnp.concatenate([friction.no_slip_constraints(scn, s, sd, sdd, fp),
                                    jnp.abs(qd) - qmax], -1)

        fns.update(joint_speeds=joint_speeds, all=all_rows)
    return fns


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--duration", type=float, default=3.0, help="s, duration of the motion law")
    ap.add_argument("--fp", type=float, default=30.0, help="N, constant prestress")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()

    s, sd, sdd = motion_law(args.samples, args.duration)
    fp = jnp.full_like(s, args.fp)
    fns = functions()
    rows = []
    for name in BUNDLED:
        scn = load_scenario(bundled_path(name))
        scn = scn if arms is None else arms.resolve_ik(scn)
        for fname, fn in fns.items():
            r = time_fn(fn, (scn, s, sd, sdd, fp), args.repeats)
            rows.append(dict(scenario=name, function=fname, **r))
            print(f"{name:4s} {fname:13s} compile {r['compile_s']*1e3:9.1f} ms   "
                  f"run median {r['run_median_s']*1e6:9.1f} us  min {r['run_min_s']*1e6:9.1f} us  "
                  f"out {r['out_shape']}", flush=True)
        # sanity numbers for the record
        g = jax.jit(fns["no_slip"])(scn, s, sd, sdd, fp)
        req = jax.jit(fns["required_fp"])(scn, s, sd, sdd, fp)
        rows[-1]["check"] = dict(max_no_slip_row=float(g[:, :8].max()),
                                 max_required_fp=float(req.max()))

    meta = dict(jax=jax.__version__, backend=jax.default_backend(),
                devices=[str(d) for d in jax.devices()], cpu_count=os.cpu_count(),
                loadavg=os.getloadavg(), python=platform.python_version(),
                samples=args.samples, duration_s=args.duration, f_p=args.fp,
                arms=arms is not None)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(meta=meta, results=rows), indent=1))

    print()
    print(f"{'scenario':8s} {'function':13s} {'compile ms':>11s} {'median us':>11s} {'min us':>9s}")
    for r in rows:
        print(f"{r['scenario']:8s} {r['function']:13s} {r['compile_s']*1e3:11.1f} "
              f"{r['run_median_s']*1e6:11.1f} {r['run_min_s']*1e6:9.1f}")
    print(f"\nloadavg {meta['loadavg']}, backend {meta['backend']}, wrote {args.out}")


if __name__ == "__main__":
    main()
