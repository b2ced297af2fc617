"""The JAX sweep: vmapped and sharded over 4 (emulated) CPU devices equals one device.

XLA exposes 4 host devices only when told before JAX starts, so the sweep runs in a
subprocess with ``--xla_force_host_platform_device_count=4``. There every device solves one
of the 4 points (a batch of 1: the per-point solve), and the same sweep on one device
solves them as one vmapped batch of 4; both must agree to solver tolerance. One point is
infeasible by the static certificate, and must be reported as such by both.
"""

import pytest
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

pytestmark = pytest.mark.slow

SCRIPT = textwrap.dedent("""
    import json, sys
    import jaxgrasp, jax
    from jaxgrasp.studies.sweep.run import parse_args, sweep
    assert len(jax.devices()) == 4, jax.devices()
    out = {}
    for tag, devs in (("four", jax.devices()), ("one", jax.devices()[:1])):
        cfg = parse_args(["scenario=3D1", "mu=0.15,0.3,0.45,0.6", "mass=2.022", "N=10",
                          "node_only=true", "solver=jax", "--out", sys.argv[1] + "/" + tag])
        out[tag] = sweep(cfg, progress=False, devices=devs)["rows"]
    print("ROWS" + json.dumps(out, default=float))
""")


def test_sharded_sweep_equals_single_device(tmp_path):
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
    env["JAX_PLATFORMS"] = "cpu"
    p = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], env=env, capture_output=True,
                       text=True, timeout=1500, cwd=Path(__file__).resolve().parents[1])
    assert p.returncode == 0, p.stderr[-3000:]
    rows = json.loads(p.stdout.split("ROWS", 1)[1])
    four, one = rows["four"], rows["one"]
    assert [r["mu"] for r in four] == [0.15, 0.3, 0.45, 0.6]
    assert [r["status"] for r in four] == [r["status"] for r in one]
    assert four[0]["status"] == "infeasible"
    conv = [(a, b) for a, b in zip(four[1:], one[1:]) if a["status"] == "converged"]
    assert len(conv) >= 2, [(r["mu"], r["status"], r.get("message")) for r in four]
    for a, b in conv:
        for k in ("t_e", "objective", "f_p0", "f_p_max", "max_joint_speed_ratio"):
            assert np.isclose(a[k], b[k], rtol=1e-6, atol=1e-9), (k, a[k], b[k])
    for tag in ("four", "one"):
        assert (tmp_path / tag / "results.csv").exists()
