"""Writing a scenario from poses: fit the clamped B-spline through waypoints and check the IK.

    python examples/path_fit.py
"""

import tempfile
from pathlib import Path

import jaxgrasp
from jaxgrasp.model import arms, path_fit

base = Path(tempfile.mkdtemp())
(base / "waypoints.toml").write_text('''\
name = "my-path"
template = "3D1"
[waypoints]
position = [[0.0, -0.5, 0.45], [0.0, -0.2, 0.70], [0.0, 0.15, 0.75], [0.0, 0.5, 0.60]]
euler_xyz = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.0, 0.0, 0.15], [0.0, 0.0, 0.0]]
times = [0.0, 1.0, 2.2, 3.0]
''')
layout, wp = path_fit.read_waypoints(base / "waypoints.toml")
rep = path_fit.fit(wp)
print("control points (position):\n", rep.position.round(4))
print(rep.summary())

import subprocess, sys  # noqa: E401,E402  (the command does the same and writes the scenario)
done = subprocess.run([sys.executable, "-m", "jaxgrasp.path", "fit", str(base / "waypoints.toml"),
                       "--out", str(base / "my_path.toml")], capture_output=True, text=True)
print(done.stdout.replace(str(base) + "/", "").strip(), done.stderr.replace(str(base) + "/", "").strip())
scn = arms.resolve_ik(jaxgrasp.load_scenario(base / "my_path.toml"))
print(f"scenario {scn.name}: {scn.position.shape[0]} control points, IK branches {scn.ik_branch.tolist()}")
