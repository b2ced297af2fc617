"""Gradients through the optimum: d t_e*/d mu and d t_e*/d(control points) by the implicit
function theorem, and the command line's sensitivity record with its degeneracy report.

    python examples/gradients.py
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import jaxgrasp
from jaxgrasp.model import arms
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning import sensitivity as sens

scn = arms.resolve_ik(jaxgrasp.load_scenario("3D1")).unlabelled()
opts = OCPOptions("vary", N=20, constraint_points=1)
t_e = lambda s: sens.plan_outputs(s, opts).t_e                       # solve + implicit derivative
print(f"t_e* = {float(t_e(scn)):.4f} s")
print(f"dt_e*/dmu = {float(jax.grad(lambda mu: t_e(scn.replace(mu=mu)))(scn.mu)):.4f} s")
dP = jax.grad(lambda P: t_e(scn.replace(position=P)))(scn.position)
print("dt_e*/d(position control points) [s/m]:\n", jax.numpy.round(dP, 3))
mus = jax.numpy.linspace(0.4, 0.6, 4)                                 # a batch: one vmapped program
print("dt_e*/dmu at mu =", mus, ":", jax.jit(jax.vmap(jax.grad(lambda mu: t_e(scn.replace(mu=mu)))))(mus))

out = Path(tempfile.mkdtemp()) / "plan.json"
subprocess.run([sys.executable, "-m", "jaxgrasp.solve", "3D1", "--variant", "vary", "--N", "20", "--node-only",
                "--sensitivity", "mu,mass", "--json", str(out)], check=True, capture_output=True)
rec = json.loads(out.read_text())["sensitivity"]
print("JSON 'sensitivity' keys:", ", ".join(rec))
print(json.dumps(rec, indent=1, default=str)[:1200])
