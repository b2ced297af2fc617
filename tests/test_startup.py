"""A warm process compiles nothing: the second ``python -m jaxgrasp.solve`` of a bundled plan
takes every program from the stores (exported programs and JAX's persistent compilation
cache). Counted by the package's counters (``JAXGRASP_COMPILE_STATS``,
:mod:`jaxgrasp.runtime.counters`), never timed; the wall times are in
``benchmarks/end_to_end.py``."""

import pytest
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _solve(cache: Path, stats: Path, *args: str) -> dict:
    env = dict(os.environ, JAXGRASP_CACHE_DIR=str(cache), JAXGRASP_COMPILE_STATS=str(stats))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    p = subprocess.run([sys.executable, "-m", "jaxgrasp.solve", "3D1", "--N", "20", *args], env=env,
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert p.returncode in (0, 1), p.stderr[-3000:]     # 1: a plan that fails its check still ran
    assert "t_e" in p.stdout, p.stdout[-2000:]
    return json.loads(stats.read_text())


@pytest.mark.slow
def test_a_second_process_compiles_nothing(tmp_path):
    cache = tmp_path / "cache"
    first = _solve(cache, tmp_path / "first.json")
    # the counters see the cold process's compilations (they can fail) ...
    assert first["compiled"], first
    assert first["exported"] >= 2, first          # set-up and solver programs at least
    second = _solve(cache, tmp_path / "second.json")
    # ... and none in the warm one: every executable from the compilation cache, every
    # jaxgrasp program from the store of exported programs (no trace)
    assert second["compiled"] == [], second["compiled"]
    assert second["exported"] == 0, second
    # the same programs, but the IK grid's: the branch choice is recalled, not recomputed
    made = [name for name, how in first["programs"] if how == "exported"]
    assert sorted(name for name, _ in second["programs"]) == sorted(n for n in made if n != "grid_targets"), \
        (first, second)
    assert {how for _, how in second["programs"]} == {"loaded"}, second
    assert first["recalled"] == 0 and second["recalled"] == 1, (first, second)
    assert second["cache_hits"] >= len(first["compiled"]) - 5, (first, second)
