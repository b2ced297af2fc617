"""Strict test environment: float64 everywhere (jaxgrasp enables x64 on import); the
scenarios and plan records several test modules share."""

import functools
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import jaxgrasp  # noqa: F401  (enables x64)

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "experiments" / "scenarios"
SHARED = ROOT.parent / "shared"


@pytest.fixture(scope="session")
def scenario_dir() -> Path:
    return SCENARIOS


def pytest_configure(config):
    assert jax.config.jax_enable_x64


@functools.lru_cache(maxsize=None)
def resolved(name: str):
    """The bundled scenario ``name`` with its IK branches chosen (loaded once per session)."""
    from jaxgrasp import arms
    from jaxgrasp.scenario import bundled_path, load_scenario

    return arms.resolve_ik(load_scenario(bundled_path(name)))


@pytest.fixture(scope="session")
def scn_3d1():
    return resolved("3D1")


@pytest.fixture(scope="session")
def scn_6d1():
    return resolved("6D1")


def plan_json(x, t_e):
    """The node keys of ``python -m jaxgrasp.solve --json`` for states x (N+1, 6), zero jerks."""
    N = x.shape[0] - 1
    keys = ("s", "f_p", "s_dot", "fp_dot", "s_ddot", "fp_ddot")
    rec = {k: x[:, i].tolist() for i, k in enumerate(keys)}
    return {"scenario": "3D1", "status": "converged", "t": np.linspace(0, t_e, N + 1).tolist(),
            **rec, "u": np.zeros((N, 2)).tolist()}


def run_without(modules: tuple[str, ...], code: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter in which importing each of ``modules`` fails."""
    shim = "".join(f"import sys; sys.modules[{m!r}] = None\n" for m in modules)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-c", shim + code], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=300)
