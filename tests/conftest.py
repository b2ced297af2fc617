"""Strict test environment: float64 everywhere (jaxgrasp enables x64 on import); every
function and dataclass of jaxgrasp type-checked at call time, jaxtyping shapes included
(jaxtyping's import hook with beartype, installed before jaxgrasp is first imported);
warnings raised from jaxgrasp are errors (``filterwarnings`` in pyproject.toml). Also the
scenarios, plan records and hand-built plans several test modules share."""

import functools
import os
import subprocess
import sys
import threading
from pathlib import Path

import dataclasses
import inspect

# The suite compiles with XLA's backend (LLVM) optimisation level 0: the same HLO, machine code
# built ~40 % faster in CPU time and run ~2x slower, results equal to rounding; compiling is
# most of the suite's time (benchmarks/results/compile_time.md). Subprocesses inherit it; set
# the level in XLA_FLAGS yourself to test another.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest

# -- the type checks ---------------------------------------------------------------------
# JAX rebuilds a registered dataclass through its __init__ with whatever leaves a
# transformation carries: None and ints of an in_axes spec (tree_map(lambda _: None, scn)),
# numpy copies after device_get, ShapeDtypeStructs. A node whose data leaves are all JAX
# arrays (tracers included) is checked like any call; one holding such placeholders, whose
# check fails, is built unchecked. Every function stays checked.
_PYTREE_DATACLASSES: set = set()
_register_dataclass = jax.tree_util.register_dataclass


def _register_and_note(nodetype, *args, **kwargs):
    _PYTREE_DATACLASSES.add(nodetype)
    return _register_dataclass(nodetype, *args, **kwargs)


def _placeholder_tolerant(cls):
    checked = cls.__init__
    unchecked = checked.__wrapped__
    signature = inspect.signature(unchecked)
    data = [f.name for f in dataclasses.fields(cls) if not f.metadata.get("static", False)]

    @functools.wraps(unchecked)
    def __init__(self, *args, **kwargs):
        try:
            checked(self, *args, **kwargs)
        except jaxtyping.TypeCheckError:
            bound = signature.bind(self, *args, **kwargs).arguments
            leaves = jax.tree_util.tree_leaves([bound[k] for k in data if k in bound])
            if leaves and all(isinstance(x, jax.Array) for x in leaves):
                raise
            unchecked(self, *args, **kwargs)

    cls.__init__ = __init__


def _own_validation_first(cls):
    """A dataclass that validates its fields (``__post_init__``) keeps its ValueError and its
    message for a value it rejects; a mismatch it accepts still fails the check."""
    checked = cls.__init__
    unchecked = checked.__wrapped__

    @functools.wraps(unchecked)
    def __init__(self, *args, **kwargs):
        try:
            checked(self, *args, **kwargs)
        except jaxtyping.TypeCheckError as err:
            unchecked(self, *args, **kwargs)
            raise err

    cls.__init__ = __init__


_jaxtyped = jaxtyping.jaxtyped


def _jaxtyped_for_pytrees(fn=None, *, typechecker):
    if fn is None:
        return functools.partial(_jaxtyped_for_pytrees, typechecker=typechecker)
    out = _jaxtyped(fn, typechecker=typechecker)
    if inspect.isclass(fn) and dataclasses.is_dataclass(fn) and hasattr(fn.__init__, "__wrapped__"):
        if fn in _PYTREE_DATACLASSES:
            _placeholder_tolerant(fn)
        elif "__post_init__" in vars(fn):
            _own_validation_first(fn)
    return out


if "jaxgrasp" in sys.modules:  # imported before this file (a plugin?): the checks would miss it
    raise RuntimeError("jaxgrasp was imported before tests/conftest.py installed the type checks")
jax.tree_util.register_dataclass = _register_and_note
jaxtyping.jaxtyped = _jaxtyped_for_pytrees   # what the import hook's decorator calls
# (the hook itself is jaxtyping's pytest option, ``--jaxtyping-packages`` in pyproject.toml,
# installed before this file is loaded)

import jaxgrasp  # noqa: E402  (enables x64)

# CPython 3.11 keeps one AST-conversion depth counter per interpreter (python/cpython#106905):
# two threads importing hooked modules at once (the hook compiles them from an AST) fail with
# "AST constructor recursion depth mismatch", and the sweep, the campaign and the planner's
# compile-ahead run code on spare threads. Every module is imported here, on the main thread,
# so no import compiles later.
_pkgutil = __import__("pkgutil")
for _m in _pkgutil.walk_packages(jaxgrasp.__path__, "jaxgrasp."):
    if not _m.name.endswith("__main__"):
        __import__(_m.name)

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "experiments" / "scenarios"
SHARED = ROOT.parent / "shared"


@pytest.fixture(scope="session")
def scenario_dir() -> Path:
    return SCENARIOS


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """After each test file, the worker drops its compiled programs: a worker that keeps the
    whole suite's (~15,000 executables, ~3 memory mappings each) reaches vm.max_map_count
    and dies in LLVM with "Cannot allocate memory" (:func:`jaxgrasp.runtime.programs.release_compiled`)."""
    yield
    from jaxgrasp.runtime import programs

    programs.release_compiled()


def pytest_configure(config):
    assert jax.config.jax_enable_x64
    from jaxgrasp.ocp import problem

    # the import hook wrapped the package's functions (jaxtyping's checker around each)
    assert getattr(problem.propagate, "__wrapped__", None) is not None, "jaxtyping checks are not active"


@functools.lru_cache(maxsize=None)
def resolved(name: str):
    """The bundled scenario ``name`` with its IK branches chosen (loaded once per session)."""
    from jaxgrasp.model import arms
    from jaxgrasp.model.scenario import bundled_path, load_scenario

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


# ---------------------------------------------------------------------------------------
# Hand-built plans (numpy, independent of jaxgrasp.ocp.problem.propagate)
# ---------------------------------------------------------------------------------------


def cubic_nodes(x0, u, h: float) -> np.ndarray:
    """Node states (N+1, 6) of the (s, f_p) triple integrator [s, f_p, s', f_p', s'', f_p'']
    from x0 (6,) under piecewise-constant jerks u (N, 2) on intervals of length h."""
    xs = [np.asarray(x0, dtype=float)]
    for uk in np.asarray(u, dtype=float):
        p, v, a = xs[-1][0:2], xs[-1][2:4], xs[-1][4:6]
        xs.append(np.concatenate([p + h * v + h**2 / 2 * a + h**3 / 6 * uk, v + h * a + h**2 / 2 * uk, a + h * uk]))
    return np.stack(xs)


def cubic_sample(x, u, t_e: float, t) -> np.ndarray:
    """States (len(t), 6) at the times t of the plan with node states x and jerks u."""
    x, u, t = np.asarray(x, dtype=float), np.asarray(u, dtype=float), np.asarray(t, dtype=float)
    N = u.shape[0]
    h = t_e / N
    k = np.clip(np.floor(t / h).astype(int), 0, N - 1)
    d = (t - k * h)[:, None]
    p, v, a, j = x[k, 0:2], x[k, 2:4], x[k, 4:6], u[k]
    return np.concatenate([p + d * v + d**2 / 2 * a + d**3 / 6 * j, v + d * a + d**2 / 2 * j, a + d * j], -1)


def rest_to_rest(N: int, t_e: float, fp: float = 20.0, dfp: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A plan in physical time, (x (N+1, 6), u (N, 2)): s from 0 to 1 and f_p from fp to
    fp + dfp, both rest to rest, under the jerk pattern +c on the first quarter of the
    intervals, -c on the middle half, +c on the last quarter (a symmetric jerk: the
    acceleration is odd about t_e/2, so velocity and acceleration end at zero)."""
    if N % 4:
        raise ValueError(f"N = {N}: must be a multiple of 4")
    pattern = np.concatenate([np.ones(N // 4), -np.ones(N // 2), np.ones(N // 4)])
    h = t_e / N
    unit = cubic_nodes(np.zeros(6), np.stack([pattern, pattern], -1), h)[-1, 0]
    u = np.stack([pattern / unit, pattern * dfp / unit], -1)
    return cubic_nodes(np.array([0.0, fp, 0.0, 0.0, 0.0, 0.0]), u, h), u


def ik_speeds_fd(scn, x, u, t_e: float, t, dt: float = 1e-5) -> np.ndarray:
    """Joint speeds (len(t), 12), left arm first, by central differences in time of the IK
    path q(s(t)) (the joint angles themselves, not the q'(s) route of the planner)."""
    t = np.asarray(t, dtype=float)
    q = [np.concatenate(joint_path(scn, jnp.asarray(cubic_sample(x, u, t_e, t + d)[:, 0])), -1)
         for d in (dt, -dt)]
    return (q[0] - q[1]) / (2 * dt)


def joint_path(scn, s):
    """:func:`jaxgrasp.model.arms.joint_path`, jitted (one trace per scenario shape and batch)."""
    return _jitted("joint_path")(scn, s)


@functools.lru_cache(maxsize=None)
def _jitted(name: str):
    from jaxgrasp.model import arms

    return jax.jit(getattr(arms, name))
