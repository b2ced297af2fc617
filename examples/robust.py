"""A robust plan: one motion and one f_p(t) that hold the box over a box of intervals in mu,
mass and the COM offset, re-checked at every corner and at seeded random draws.

    python examples/robust.py
"""

import jaxgrasp
from jaxgrasp.model.uncertainty import parse_spec
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning import robust

scn = jaxgrasp.load_scenario("3D1")
spec = parse_spec(["mu=0.40:0.50", "mass=1.82:2.22", "com_offset.0=0.02:0.04"], scn)
opts = OCPOptions("vary")                             # N = 100, 4 constraint points per interval
rp = robust.solve_robust(scn, spec, opts, draws=200)
print(robust.format_report(rp))
nominal = jaxgrasp.plan(scn, "vary")
print(f"price of robustness: t_e {float(nominal.t_e):.4f} s -> {float(rp.solution.t_e):.4f} s, "
      f"J {float(nominal.objective):.4f} -> {float(rp.solution.objective):.4f}")
