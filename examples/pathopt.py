"""Path optimisation: move the interior control points to lower t_e* (two L-BFGS steps).

    python examples/pathopt.py
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

out = Path(tempfile.mkdtemp()) / "pathopt-3D1"
cmd = [sys.executable, "-m", "jaxgrasp.pathopt", "3D1", "--steps", "2", "--N", "20", "--points", "1", "--out", str(out)]
print("$ python -m jaxgrasp.pathopt", " ".join(cmd[3:-1]), "--out runs/pathopt-3D1")
done = subprocess.run(cmd, capture_output=True, text=True)
print(done.stdout.replace(str(out), "runs/pathopt-3D1").strip())
assert done.returncode == 0, done.stderr
print("files:", ", ".join(sorted(p.name for p in out.iterdir())))
hist = json.loads((out / "history.json").read_text())
print("history.json keys:", ", ".join(hist))
