"""Where a batched Newton step's time goes, on whatever device JAX finds (CPU here, GPU there).

    python benchmarks/newton_step_profile.py [--scenario 3D1] [--variant const] [--N 100]
        [--points 4] [--batch 4096] [--mu 0.3:0.7] [--linear-solver cyclic] [--repeat 5]
        [--out FILE.json]

A batch of B problems differing in mu (as ``solver_throughput.py``'s mu batch) is set up and
brought to the first inner problem of its PBM phase; then each piece of one inner Newton
step (:mod:`jaxgrasp.nlp.newton`) is jit-compiled vmapped over the batch and timed alone:

- ``derivatives``: ``model_at`` (the stage derivatives and L_A at a point);
- ``system``: the Newton system's assembly at the zero step (``newton_system``);
- ``factor_solve``: one shifted factorisation and solve of that system (``solve_free``);
- ``segment_search``: the model along the segment to that step;
- ``inner_step``: one whole Newton step (first solve, segment search, active-set passes,
  trial derivatives, trust-region update);
- ``inner_step_one_pass``: the same with ``SolverConfig.model_passes = 1`` (no second pass);
- ``outer_finish``: the outer update after an inner solve (KKT evaluation, multipliers);
- ``factor_solve_unrolled`` and ``inner_step_unrolled`` (``--linear-solver cyclic``): the same
  with ``linear_solver="cyclic-unrolled"`` (the cyclic reduction's blocks factorised by
  :mod:`jaxgrasp.nlp.smallchol`'s unrolled Cholesky and triangular solves instead of the
  library's batched calls).

Compile and run are timed separately (ahead-of-time compile, then the median of ``--repeat``
calls; ``constraints_eval.time_fn``).
The first inner problem is computed once and passed in, so each piece's time is its own.
The sum of the pieces against ``inner_step`` says what the step's loops (factorisation
retries, passes, a cond that vmap turns into both branches) add.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jaxgrasp  # noqa: F401  (float64)
import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp.model import arms
from jaxgrasp.planning import batch, planner
from jaxgrasp.planning import compiled
from jaxgrasp.nlp import newton, outer
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import bundled_path, load_scenario

from constraints_eval import time_fn
from solver_throughput import machine


_SP_FIELDS = ("data", "params", "mult", "rho", "pbm", "w_ref", "p_ref", "prox", "free_w", "free_p", "tol")


def pieces(opts: OCPOptions, cfg: planner.SolverConfig):
    """``start`` (set-up outputs -> the first inner problem's arrays and state) and the
    jitted, vmapped pieces over its output."""
    cfg, nlp, fixed, data = compiled.solver_inputs(opts, cfg)

    def start(w0, p0, prm):
        pr, st = outer.init(nlp, w0, p0, fixed, data, prm, cfg, None, None, False)
        sp = outer.subproblem(pr, st)
        return {k: getattr(sp, k) for k in _SP_FIELDS}, st, outer.inner_start(pr, st)

    def sub(arrays):
        return newton.Subproblem(nlp=nlp, cfg=cfg, **arrays)

    def zero(inner):
        return newton.Step(jnp.zeros_like(inner.w), jnp.zeros_like(inner.p))

    def derivatives(arrays, st, inner):
        return newton.model_at(sub(arrays), inner.w + 1e-6, inner.p)

    def system(arrays, st, inner):
        return newton.newton_system(sub(arrays), inner.derivs, inner.w, inner.p, zero(inner))

    def factor_solve(arrays, st, inner):
        sp = sub(arrays)
        sys0 = newton.newton_system(sp, inner.derivs, inner.w, inner.p, zero(inner))
        return newton.solve_free(sp, sys0, jnp.asarray(1e-6))

    def segment(arrays, st, inner):
        sp = sub(arrays)
        sys0 = newton.newton_system(sp, inner.derivs, inner.w, inner.p, zero(inner))
        d, _ = newton.solve_free(sp, sys0, jnp.asarray(1e-6))
        return newton.segment_search(sp, inner.derivs, inner.w, inner.p, jnp.asarray(1e-6), zero(inner), d)

    def step(arrays, st, inner):
        return newton.inner_step(sub(arrays), inner)

    def step_one_pass(arrays, st, inner):
        sp = newton.Subproblem(nlp=nlp, cfg=dataclasses.replace(cfg, model_passes=1), **arrays)
        return newton.inner_step(sp, inner)

    def finish(arrays, st, inner):
        pr = outer.OuterProblem(nlp, arrays["data"], arrays["params"], cfg, arrays["free_w"], arrays["free_p"],
                                st, st)
        return outer.finish(pr, st, inner)

    fns = dict(derivatives=derivatives, system=system, factor_solve=factor_solve,
               segment_search=segment, inner_step=step, inner_step_one_pass=step_one_pass, outer_finish=finish)
    fns = {k: jax.jit(jax.vmap(f)) for k, f in fns.items()}
    if cfg.linear_solver == "cyclic":
        _, unrolled = pieces(opts, dataclasses.replace(cfg, linear_solver="cyclic-unrolled"))
        fns.update(factor_solve_unrolled=unrolled["factor_solve"], inner_step_unrolled=unrolled["inner_step"])
    return jax.jit(jax.vmap(start)), fns


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="3D1")
    ap.add_argument("--variant", default="const")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--mu", default="0.3:0.7")
    ap.add_argument("--linear-solver", choices=("sequential", "cyclic"), default="cyclic")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/newton_step_profile.json"))
    a = ap.parse_args(argv)
    lo, hi = (float(v) for v in a.mu.split(":"))
    opts = OCPOptions(variant=a.variant, N=a.N, constraint_points=a.points)
    cfg = planner.SolverConfig(linear_solver=a.linear_solver)
    scn = arms.resolve_ik(load_scenario(bundled_path(a.scenario)))
    scns = batch.broadcast_scenario(scn, a.batch, mu=np.linspace(lo, hi, a.batch))
    w0, p0, prm, _, _ = compiled.core_args(scns.unlabelled(), opts, cfg, True)
    start, fns = pieces(opts, cfg)
    args = jax.block_until_ready(start(w0, p0, prm))
    rows = {}
    for name, fn in fns.items():
        t = time_fn(fn, args, a.repeat)
        r = dict(compile_s=t["compile_s"], run_s=t["run_median_s"], run_min_s=t["run_min_s"],
                 per_problem_us=1e6 * t["run_median_s"] / a.batch)
        rows[name] = r
        print(json.dumps({"piece": name, **r}), flush=True)
        # after every piece: a run stopped by a time limit keeps what it measured
        out = dict(machine=machine(), scenario=a.scenario, variant=a.variant, N=a.N, points=a.points,
                   batch=a.batch, linear_solver=a.linear_solver, repeat=a.repeat, pieces=rows)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(out, indent=1))
    print("written", a.out)


if __name__ == "__main__":
    main()
