"""The convex lower bound on t_e* and J*, where its constraints bind, and the minimal mu.

    python examples/bound.py
"""

import jaxgrasp
from jaxgrasp import bound

scn = jaxgrasp.load_scenario("3D1")
res = bound.bound(scn, "const")                 # SOCP on 500 cosine-spaced nodes (clarabel)
print(f"status {res.status}: t_e >= {res.t_e:.4f} s, J >= {res.objective:.4f} ({res.n_solves} SOCPs, "
      f"{res.solve_time_s:.2f} s)")
for name, ranges in res.binding.items():        # where each constraint binds on the least-time profile
    first = ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in ranges[:3]) + (", ..." if len(ranges) > 3 else "")
    print(f"  {name:14s} {len(ranges):2d} ranges of s, {sum(b - a for a, b in ranges):.3f} in all: {first}")
mu_min, took = bound.min_mu(scn)                # bisection on the feasibility SOCP
print(f"no motion on this path holds the box below mu = {mu_min:.4f} (scenario mu = {float(scn.mu)})")
low = bound.bound(scn.replace(mu=0.9 * mu_min), "const", objective=False)
print(f"at mu = {0.9 * mu_min:.4f}: {low.status}: {low.message}")
