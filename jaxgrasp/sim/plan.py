"""The plan a rollout executes, read from a plan JSON, a dict or a solver's result.

A plan is the free final time, the node states of the (s, f_p) triple integrator and the
piecewise-constant jerks; :func:`as_plan` checks what it is given, so a rollout never
starts on a malformed plan.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Plan:
    """A plan: free final time, node states of the (s, f_p) triple integrator, jerks."""

    t_e: Float[Array, ""]
    """s, motion time."""
    x: Float[Array, "N1 6"]
    """node states [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot] (N + 1 nodes)."""
    u: Float[Array, "N 2"]
    """piecewise-constant jerks [s''', f_p'''] on the N intervals."""


def as_plan(obj: Any) -> Plan:
    """A :class:`Plan` from a plan JSON path, a dict with the JSON keys, or an object with
    ``t_e``, ``x`` (N + 1, >= 6) and ``u`` (N, 2) attributes (``Solution``, CasADi result)."""
    if isinstance(obj, Plan):
        return obj
    if isinstance(obj, (str, Path)):
        rec = read_plan_json(obj)
        try:
            return as_plan(rec)
        except ValueError as exc:
            raise ValueError(f"{obj}: {exc}") from None
    if isinstance(obj, dict):
        if "x" in obj and "t_e" in obj:
            x = _numbers(obj, "x", 2)
            if x.shape[1] < 6:
                raise ValueError(f"plan: x must have >= 6 columns, got {x.shape}")
            x = x[:, :6]
        else:
            keys = ("s", "f_p", "s_dot", "fp_dot", "s_ddot", "fp_ddot")
            missing = [k for k in ("t", *keys, "u") if k not in obj]
            if missing:
                raise ValueError(f"plan: missing keys {missing}")
            cols = [_numbers(obj, k, 1) for k in keys]
            if len({c.shape for c in cols}) > 1:
                raise ValueError(f"plan: the node series {', '.join(keys)} differ in length "
                                 f"({', '.join(str(c.size) for c in cols)})")
            x = np.stack(cols, -1)
        if "t_e" in obj:
            t_e = float(_numbers(obj, "t_e", 0))
        else:
            t = _numbers(obj, "t", 1)
            if t.size == 0:
                raise ValueError("plan: t is empty")
            t_e = float(t[-1])
        u = _numbers(obj, "u", 2)
    else:
        t_e, x, u = float(np.asarray(obj.t_e)), np.asarray(obj.x, dtype=float)[:, :6], np.asarray(obj.u, dtype=float)
    if u.ndim != 2 or u.shape[1] != 2 or u.shape[0] < 1 or x.shape != (u.shape[0] + 1, 6):
        raise ValueError(f"plan: x must be (N + 1, 6) and u (N, 2) with N >= 1, got {x.shape} and {u.shape}")
    if not (np.isfinite(t_e) and t_e > 0 and np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        raise ValueError(f"plan: non-finite values or t_e <= 0 (t_e = {t_e})")
    return Plan(t_e=jnp.asarray(t_e), x=jnp.asarray(x), u=jnp.asarray(u))


def _numbers(obj: dict, key: str, ndim: int) -> np.ndarray:
    """obj[key] as a float array of ``ndim`` dimensions (numbers only, no strings or bools)."""
    def ok(v, d):
        if d == 0:
            return isinstance(v, (int, float)) and not isinstance(v, bool)
        return isinstance(v, list) and all(ok(e, d - 1) for e in v)

    v = obj[key]
    if not ok(v, ndim) or (ndim == 2 and len({len(r) for r in v}) > 1):
        raise ValueError(f"plan: {key} must be {'a number' if ndim == 0 else f'a {ndim}-D list of numbers'}")
    return np.asarray(v, dtype=float).reshape(-1, 2) if ndim == 2 and not v else np.asarray(v, dtype=float)


def read_plan_json(path: str | Path) -> dict[str, Any]:
    """The plan JSON object at ``path``; a ValueError naming the file when it cannot be read,
    is not valid JSON (e.g. truncated) or is not a JSON object."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        raise ValueError(f"{path}: cannot read the plan: {why}") from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno}); "
                         "is the file truncated?") from None
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: expected a JSON object (a plan of python -m jaxgrasp.solve --json), "
                         f"got {type(obj).__name__}")
    return obj


def plan_mismatches(rec: dict[str, Any], scn) -> list[str]:
    """Why the plan record ``rec`` should not be run on ``scn``: a status other than
    ``converged``, or a scenario name other than ``scn.name`` (both as recorded by
    ``python -m jaxgrasp.solve --json``); empty when it fits."""
    out = []
    status = rec.get("status")
    if status != "converged":
        out.append("the plan records no status" if status is None
                   else f"the plan's status is {status!r}, not 'converged'")
    name = rec.get("scenario")
    if name != scn.name:
        out.append("the plan records no scenario" if name is None
                   else f"the plan was made for scenario {name!r}, not {scn.name!r}")
    return out


def static_plan(f_p: float, duration: float, N: int = 10) -> Plan:
    """A plan that holds the box at the path start with constant f_p for ``duration`` s."""
    x = np.zeros((N + 1, 6))
    x[:, 1] = f_p
    return Plan(t_e=jnp.asarray(float(duration)), x=jnp.asarray(x), u=jnp.zeros((N, 2)))

__all__ = ["Plan", "as_plan", "read_plan_json", "plan_mismatches", "static_plan"]
