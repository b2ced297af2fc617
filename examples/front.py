"""The Pareto front of travel time against the squeeze-force cap.

    python examples/front.py
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

out = Path(tempfile.mkdtemp())
cmd = [sys.executable, "-m", "jaxgrasp.front", "3D1", "--fp-max", "23:50:4", "--N", "20", "--node-only",
       "--json", str(out / "front.json"), "--plot", str(out / "front.png")]
print("$ python -m jaxgrasp.front", " ".join(cmd[3:9]), "--json front.json --plot front.png")
done = subprocess.run(cmd, capture_output=True, text=True)
print(done.stdout.replace(str(out) + "/", "").strip())
assert done.returncode == 0, done.stderr
rows = json.loads((out / "front.json").read_text())
print("JSON keys:", ", ".join(rows) if isinstance(rows, dict) else f"{len(rows)} rows")
