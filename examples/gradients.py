"""Gradients through the optimum: d t_e*/d mu and d t_e*/d(control points) by the implicit
function theorem, then the command line's sensitivity table with its degeneracy report.

    python examples/gradients.py
"""

import jax
import jaxgrasp
from jaxgrasp.model import arms
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning import sensitivity as sens
from jaxgrasp.planning import sensitivity_report

scn = arms.resolve_ik(jaxgrasp.load_scenario("3D1")).unlabelled()
opts = OCPOptions("vary", N=20, constraint_points=1)
t_e = lambda s: sens.plan_outputs(s, opts).t_e                       # solve + implicit derivative
print(f"t_e* = {float(t_e(scn)):.4f} s")
print(f"dt_e*/dmu = {float(jax.grad(lambda mu: t_e(scn.replace(mu=mu)))(scn.mu)):.4f} s")
dP = jax.grad(lambda P: t_e(scn.replace(position=P)))(scn.position)
print("dt_e*/d(position control points) [s/m]:\n", dP.round(3))

# what `python -m jaxgrasp.solve 3D1 --variant vary --sensitivity mu,mass,com_offset.0` prints
rec = sensitivity_report.sensitivity_record(scn, opts, ["mu", "mass", "com_offset.0", "path.position.3.2"])
print(sensitivity_report.format_record(rec))
