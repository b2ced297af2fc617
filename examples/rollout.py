"""Rollouts: plan 3D1 (N = 100), then run the plan in the simulated cell (C MuJoCo) at the planned
friction and at a lower one. Needs the [sim] extra.

    python examples/rollout.py
"""

import subprocess
import sys
import tempfile
from pathlib import Path

tmp = Path(tempfile.mkdtemp())
subprocess.run([sys.executable, "-m", "jaxgrasp.solve", "3D1", "--json", str(tmp / "plan.json")],
               check=True, capture_output=True)   # N = 100: a rollout needs a plan that passed its check
for mu in ("0.5", "0.2"):
    cmd = [sys.executable, "-m", "jaxgrasp.rollout", "3D1", "--plan", str(tmp / "plan.json"), "--mu-true", mu]
    print("$ python -m jaxgrasp.rollout 3D1 --plan plan.json --mu-true", mu)
    done = subprocess.run(cmd, capture_output=True, text=True)
    print(done.stdout.replace(str(tmp) + "/", "").strip("\n"))
    print("exit code", done.returncode)
