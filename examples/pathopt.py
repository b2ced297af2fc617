"""Path optimisation: move the interior control points of 3D1 to lower t_e* (two L-BFGS steps
on the implicit gradients), then draw the path before and after.

    python examples/pathopt.py
"""

import tempfile
from pathlib import Path

import numpy as np

import jaxgrasp
from jaxgrasp.model import arms
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.studies.pathopt import PathOptConfig, optimise, plot

scn = arms.resolve_ik(jaxgrasp.load_scenario("3D1"))
opts = OCPOptions("const", N=20, constraint_points=1)
res = optimise(scn, opts, PathOptConfig(steps=2))          # prints one line per solve
print(f"t_e* {res.t_e_start:.5f} s -> {res.t_e_best:.5f} s; stopped: {res.stop}")
moved = np.abs(np.asarray(res.scenario.position) - np.asarray(scn.position)).max(axis=1)
print("largest move of each position control point [mm]:", (1e3 * moved).round(1))
print("history keys:", ", ".join(res.history[0]))
plot(scn, res.scenario, res.history, Path(tempfile.mkdtemp()) / "path.png")
