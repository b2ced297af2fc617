"""The plan a rollout executes: :class:`jaxgrasp.ocp.plan.Plan`, read from a plan JSON, a
dict or a solver's result.

A rollout needs the motion alone (the free final time, the node states of the (s, f_p)
triple integrator and the piecewise-constant jerks); :func:`as_plan` checks what it is
given and returns that motion as a Plan of JAX arrays, so a rollout never starts on a
malformed plan and every plan of one N shares one compiled rollout.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from jaxgrasp.ocp.plan import MOTION_KEYS, Plan, check_motion


def as_plan(obj: Any) -> Plan:
    """The motion of a :class:`Plan`, a plan JSON path, a dict with the JSON keys (or with
    ``t_e``, ``x`` (N + 1, >= 6) and ``u`` (N, 2)), or an object with ``t_e``, ``x`` and ``u``
    attributes (``Solution``, ``CasadiSolution``): a Plan of t_e, x[:, :6] and u alone."""
    if isinstance(obj, (str, Path)):
        rec = read_plan_json(obj)
        try:
            return as_plan(rec)
        except ValueError as exc:
            raise ValueError(f"{obj}: {exc}") from None
    if isinstance(obj, dict) and "x" in obj and "t_e" in obj:
        t_e, x, u = obj["t_e"], obj["x"], obj["u"]
    elif isinstance(obj, dict):
        plan = Plan.from_json(obj)
        if plan.x is None:
            raise ValueError(f"plan: missing keys {list(MOTION_KEYS)} (a record without motion, "
                             f"status {plan.status!r})")
        t_e, x, u = plan.t_e, plan.x, plan.u
    else:
        t_e, x, u = obj.t_e, obj.x, obj.u
        if x is None:
            raise ValueError(f"plan: no motion (status {getattr(obj, 'status', None)!r})")
    t_e, x, u = float(np.asarray(t_e)), np.asarray(x, dtype=float), np.asarray(u, dtype=float)
    check_motion(t_e, x, u)
    return Plan(t_e=t_e, x=x[:, :6], u=u).motion()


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


def plan_mismatches(rec: dict[str, Any] | Plan, scn) -> list[str]:
    """Why the plan (a :class:`Plan` or its JSON) should not be run on ``scn``: a status other
    than ``converged``, or a scenario name other than ``scn.name`` (both as recorded by
    ``python -m jaxgrasp.solve --json``); empty when it fits."""
    status, name = (rec.status, rec.scenario or None) if isinstance(rec, Plan) else (rec.get("status"), rec.get("scenario"))
    out = []
    if status != "converged":
        out.append("the plan records no status" if status is None
                   else f"the plan's status is {status!r}, not 'converged'")
    if name != scn.name:
        out.append("the plan records no scenario" if name is None
                   else f"the plan was made for scenario {name!r}, not {scn.name!r}")
    return out


def static_plan(f_p: float, duration: float, N: int = 10) -> Plan:
    """A plan that holds the box at the path start with constant f_p for ``duration`` s."""
    x = np.zeros((N + 1, 6))
    x[:, 1] = f_p
    return Plan(t_e=float(duration), x=x, u=np.zeros((N, 2))).motion()


__all__ = ["Plan", "as_plan", "read_plan_json", "plan_mismatches", "static_plan"]
