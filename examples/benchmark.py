"""Timing one plan the way the benchmarks do: compilation apart from the median solve.

    python examples/benchmark.py
"""

import jaxgrasp
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning import planner

scn = jaxgrasp.load_scenario("6D1")
for variant in ("const", "vary"):
    sol, compile_s, median_s = planner.timed_solve(scn, OCPOptions(variant, N=20, constraint_points=1))
    print(f"6D1 {variant}: t_e = {float(sol.t_e):.4f} s, compile (or cache load) {compile_s:.2f} s"
          f", median solve {1e3 * median_s:.1f} ms")
print(jaxgrasp.provenance())
