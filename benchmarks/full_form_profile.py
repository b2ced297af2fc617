"""Where the full form's Newton step goes: the node and link stage derivatives, timed apart.

    python benchmarks/full_form_profile.py [--scenario 3D1] [--variant const]

Full formulation, N = 100, node-only constraints (the paper's placement), at the solver's
starting point; each piece jitted alone, compile and run timed separately (mean of 20 runs).
Writes ``benchmarks/results/full_form_profile.json``. Absolute times are this machine's; the
split between the pieces is the point. ``node_all`` and ``link_all`` are the two halves of
:func:`jaxgrasp.nlp.stages.derivatives` (``node_derivatives``, ``link_derivatives``), timed apart.
"""
import argparse, json, platform, subprocess, time
from pathlib import Path
import jax, jax.numpy as jnp
from jaxgrasp import load_scenario
from jaxgrasp.planning import planner
from jaxgrasp.planning import compiled
from jaxgrasp.model import arms
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.nlp import newton, stages, outer
from jaxgrasp.nlp.newton import Subproblem

ap = argparse.ArgumentParser()
ap.add_argument("--scenario", default="3D1")
ap.add_argument("--variant", default="const")
args = ap.parse_args()
opts = OCPOptions(variant=args.variant, N=100, constraint_points=1, formulation="full")
rows = {}
cfg0 = planner.SolverConfig()
scn = arms.ensure_ik(load_scenario(args.scenario)).unlabelled()
w0, p0, prm, cert, cfg = compiled.core_args(scn, opts, cfg0, False)
cfg, nlp, fixed, data = compiled.solver_inputs(opts, cfg)
pr, st = outer.init(nlp, w0, p0, fixed, data, prm, cfg, None, None, False)
print("second_order", cfg.second_order, "n", nlp.n, "m_in", nlp.m_in, "l_eq", nlp.l_eq, flush=True)
so = cfg.second_order is not False
n, N = nlp.n, nlp.N
w, p, mult, rho = st.w, st.p, st.mult, st.rho

def timeit(label, f, *a, k=20):
    t0 = time.perf_counter(); f = jax.jit(f); jax.block_until_ready(f(*a)); tc = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(k): jax.block_until_ready(f(*a))
    ms = 1e3 * (time.perf_counter() - t0) / k
    rows[label] = {"run_ms": ms, "compile_s": tc}
    print(f"{label:28s} {ms:8.2f} ms   (compile {tc:.1f} s)", flush=True)

def node_all(w, p):
    return stages.node_derivatives(nlp, w, p, data, prm, mult, rho, st.pbm, so)

def link_all(w, p):
    return stages.link_derivatives(nlp, w, p, data, prm, mult, rho, st.pbm, so)

def link_values(w, p):
    return jax.vmap(lambda a, b, d: nlp.link_fn(a, b, p, d, prm))(w[:-1], w[1:], stages.tail(data))

timeit("link values only", link_values, w, p)
timeit("node derivatives", node_all, w, p)
timeit("link derivatives", link_all, w, p)
sp = Subproblem(nlp, data, prm, cfg, st.mult, st.rho, st.pbm, st.w, st.p, st.prox, pr.free_w, pr.free_p, st.inner_tol)
timeit("model_at (all derivatives)", lambda w, p: newton.model_at(sp, w, p), w, p)

commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
out = Path(__file__).resolve().parent / "results" / "full_form_profile.json"
out.write_text(json.dumps({"scenario": args.scenario, "variant": args.variant, "N": 100, "points": 1,
                           "second_order": bool(so), "n": n, "m_in": nlp.m_in, "l_eq": nlp.l_eq,
                           "commit": commit, "machine": platform.processor() or platform.machine(),
                           "date": time.strftime("%Y-%m-%d"), "pieces": rows}, indent=1))
print("wrote", out)
