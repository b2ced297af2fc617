"""A small sweep over the friction coefficient, then its summary.

    python examples/sweep.py
"""

import subprocess
import sys
import tempfile
from pathlib import Path

out = Path(tempfile.mkdtemp()) / "mu"
cmd = [sys.executable, "-m", "jaxgrasp.sweep", "scenario=3D1", "mu=0.3:0.6:4", "variant=both", "N=20",
       "--out", str(out)]
print("$ python -m jaxgrasp.sweep", " ".join(cmd[3:-2]), "--out runs/mu")
done = subprocess.run(cmd, capture_output=True, text=True)
print(done.stdout.replace(str(out), "runs/mu").strip())
assert done.returncode == 0, done.stderr
print("files:", ", ".join(sorted(p.name for p in out.iterdir())))
print((out / "summary.md").read_text().replace(str(out), "runs/mu").strip())
