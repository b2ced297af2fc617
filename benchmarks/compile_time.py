"""Cold trace and compile time of the planner's programs, in this process's CPU seconds and
wall seconds (CPU seconds are the steadier figure on a shared machine).

    JAXGRASP_CACHE_DIR= python benchmarks/compile_time.py [--scenarios 3D1,6D2] [--variant const]
        [--N 100] [--points 4] [--xla-opt-level K] [--out benchmarks/results/compile_time.json]

Run it with the compile cache off (``JAXGRASP_CACHE_DIR=`` empty), in a fresh process: for
the first scenario it compiles the set-up program of its path shape and the solver program;
for each further scenario of another shape, the set-up program only (the reduced form's
solver program does not depend on the path's shape). Before the set-up/solver split (commit
92cc64f) each path shape compiled one monolithic program (its time is in
``benchmarks/results/compile_time.md``).

``--xla-opt-level K`` compiles both programs with XLA's ``xla_backend_optimization_level=K``
(default: XLA's own, 2 on CPU) and times three runs of each compiled program (median), so
that a cheaper compile is weighed against a slower solve.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from jaxgrasp.model import arms# noqa: E402
from jaxgrasp.planning import planner
from jaxgrasp.planning import compiled
from jaxgrasp.ocp import problem
from jaxgrasp.model.scenario import load_scenario  # noqa: E402


def _timed(fn, args, opt_level: int | None = None) -> tuple[object, dict]:
    c0, w0 = time.process_time(), time.perf_counter()
    lowered = fn.lower(*args)
    c1, w1 = time.process_time(), time.perf_counter()
    ex = lowered.compile(None if opt_level is None else {"xla_backend_optimization_level": opt_level})
    c2, w2 = time.process_time(), time.perf_counter()
    runs = []
    for _ in range(3):
        r0 = time.perf_counter()
        jax.block_until_ready(ex(*args))
        runs.append(time.perf_counter() - r0)
    return ex, dict(trace_cpu_s=c1 - c0, trace_wall_s=w1 - w0, compile_cpu_s=c2 - c1, compile_wall_s=w2 - w1,
                    run_s=sorted(runs)[1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", default="3D1,6D2")
    ap.add_argument("--variant", default="const")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--xla-opt-level", type=int, default=None, help="xla_backend_optimization_level of both programs")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/compile_time.json"))
    a = ap.parse_args(argv)
    if os.environ.get("JAXGRASP_CACHE_DIR", None) != "":
        raise SystemExit("run with JAXGRASP_CACHE_DIR= (empty): a cold compile needs the cache off")
    opts = problem.OCPOptions(variant=a.variant, N=a.N, constraint_points=a.points)
    cfg = planner.SolverConfig()
    rows = []
    core_done = False
    for name in a.scenarios.split(","):
        scn = arms.resolve_ik(load_scenario(name)).unlabelled()
        setup, t = _timed(compiled.setup_fn(compiled.setup_options(opts), False), (scn,), a.xla_opt_level)
        rows.append(dict(scenario=name, control_points=scn.n_ctrl, program="setup", **t))
        print(json.dumps(rows[-1]), flush=True)
        if not core_done:
            w0, p0, prm, cert = setup(scn)
            args = (w0, p0, problem.solver_params(prm, opts), cert, cfg)
            _, t = _timed(compiled.core_fn(opts, compiled.cfg_key(cfg), False), args, a.xla_opt_level)
            rows.append(dict(scenario=name, control_points=scn.n_ctrl, program="solver", **t))
            print(json.dumps(rows[-1]), flush=True)
            core_done = True
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                                             "load_avg": os.getloadavg(), "jax": jax.__version__},
                                 "options": dict(variant=a.variant, N=a.N, points=a.points, xla_opt_level=a.xla_opt_level), "rows": rows},
                                indent=1))
    print("written", a.out)


if __name__ == "__main__":
    main()
