"""Seeded random scenarios: perturbed bundled paths and new 3D / 6D paths within reach.

``random_scenarios(n, seed)`` draws ``n`` scenarios, scenario ``i`` from its own stream
``numpy.random.default_rng([seed, i])`` (so scenario i does not depend on n). Kinds:

* ``perturbed``: a bundled path (``PERTURB_BASES`` in turn: 3D2 and 6D2, whose shape the
  new paths share, so the whole suite runs on one compiled program per variant) with its
  interior control points moved by N(0, ``POS_SIGMA``) and, for the 6D paths, their Euler
  angles by N(0, ``EULER_SIGMA``); same number of control points as the original.
* ``new3d``: a new path of ``N_CTRL`` control points (degree ``DEGREE``, the shape of 3D2
  and 6D2), fixed orientation (Euler angles zero): a random walk of steps
  ``STEP_RANGE`` long inside the box ``BOX`` between the two arms.
* ``new6d``: the same with random Euler angles at the interior control points
  (``EULER_RANGE`` per axis), zero at both ends.
* ``mixed`` (default): scenario i has kind ``KINDS[i % 3]``.

Every scenario also gets a random mass, mu, COM offset and pad offset (``*_RANGE``); the
rest (box, pads, bases, limits, cost) is that of the bundled scenarios. A drawn path is
accepted only if :func:`jaxgrasp.model.arms.resolve_ik` accepts it (reachable, non-singular,
no branch switch, joints within limits) and its smallest sigma_min(J) along the path is
at least ``SIGMA_MARGIN`` (well inside the resolver's threshold, so a path is not
dominated by one near-singular joint speed); otherwise it is redrawn, at most
``MAX_TRIES`` times. The chosen branches' start angles are stored as IK seeds
(``has_seeds``), so the CasADi reference follows the same branches and the scenarios have
the static metadata of the bundled ones.

Split: :func:`split_half` puts even indices in the tuning half and odd ones in the report
half; the solver's defaults may be chosen on the tuning half only.

``write_scenario(scn, path)`` writes a scenario as a TOML file that
:func:`jaxgrasp.model.scenario.load_scenario` reads back to the same numbers;
``python -m jaxgrasp.generate --n 24 --seed 2026 --out DIR`` writes a whole set.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from jaxgrasp.model import arms
from jaxgrasp.model.scenario import Scenario, ScenarioError, bundled_path, load_scenario, scenario_from_dict

KINDS = ("perturbed", "new3d", "new6d")
"""Kinds of ``mixed``, in the order scenario i cycles through them."""

PERTURB_BASES = ("3D2", "6D2")
"""Bundled paths a ``perturbed`` scenario starts from (scenario i: ``PERTURB_BASES[(i // 3) % 2]``)."""

DEGREE = 4
N_CTRL = 8
"""Control points of a new path: the shape of 3D2 and 6D2, so they share one compiled program."""

BOX = ((-0.15, 0.15), (-0.5, 0.5), (0.4, 0.95))
"""m, (lo, hi) of x, y, z of a new path's control points: the bundled paths' span."""

STEP_RANGE = (0.15, 0.45)
"""m, length of each step of the random walk between consecutive control points."""

EULER_RANGE = (0.7, 0.15, 0.35)
"""rad, a new 6D path's interior Euler angles [x, y, z] are uniform in +-these."""

POS_SIGMA = 0.02
"""m, standard deviation of a perturbed path's control-point displacement."""

EULER_SIGMA = 0.05
"""rad, standard deviation of a perturbed 6D path's Euler-angle change."""

MASS_RANGE = (1.6, 2.4)
"""kg."""
MU_RANGE = (0.4, 0.7)
COM_RANGE = (0.04, 0.02)
"""m, e_x and e_y are uniform in +-these (the face is 0.122 x 0.23 m)."""
PAD_OFFSET_RANGE = (0.02, 0.04)
"""m."""

SIGMA_MARGIN = 0.05
"""m/rad, smallest sigma_min(J) along an accepted path (the resolver's threshold is 0.01)."""

MAX_TRIES = 200
"""Draws of a path before :func:`random_scenario` gives up."""

DEFAULT_SEED = 2026
"""Seed of the held-out suite of ``benchmarks/solver_suite.py``."""


def split_half(i: int) -> str:
    """``"tuning"`` for even scenario indices, ``"report"`` for odd ones."""
    return "tuning" if i % 2 == 0 else "report"


@functools.lru_cache(maxsize=None)
def _template(name: str) -> Scenario:
    return load_scenario(bundled_path(name))


def _walk(rng: np.random.Generator, n: int) -> np.ndarray:
    """n control points: a random walk of STEP_RANGE steps kept inside BOX."""
    lo = np.array([b[0] for b in BOX])
    hi = np.array([b[1] for b in BOX])
    pts = [rng.uniform(lo, hi)]
    for _ in range(1000 * n):
        d = rng.normal(size=3)
        d *= rng.uniform(*STEP_RANGE) / np.linalg.norm(d)
        nxt = pts[-1] + d
        if np.all(nxt >= lo) and np.all(nxt <= hi):
            pts.append(nxt)
            if len(pts) == n:
                return np.array(pts)
    raise RuntimeError("random walk stuck in BOX")  # not reached for steps shorter than BOX


def _draw_path(rng: np.random.Generator, kind: str, i: int) -> tuple[np.ndarray, np.ndarray, str]:
    """(position, euler_xyz, base name) of one draw."""
    if kind == "perturbed":
        base = PERTURB_BASES[(i // len(KINDS)) % len(PERTURB_BASES)]
        t = _template(base)
        pos = np.array(t.position)
        eul = np.array(t.euler_xyz)
        pos[1:-1] += rng.normal(scale=POS_SIGMA, size=pos[1:-1].shape)
        if np.any(eul != 0.0):
            eul[1:-1] += rng.normal(scale=EULER_SIGMA, size=eul[1:-1].shape)
        return pos, eul, base
    if kind not in ("new3d", "new6d"):
        raise ValueError(f"kind = {kind!r}: expected one of {', '.join(KINDS)} or mixed")
    pos = _walk(rng, N_CTRL)
    eul = np.zeros((N_CTRL, 3))
    if kind == "new6d":
        eul[1:-1] = rng.uniform(-1.0, 1.0, size=(N_CTRL - 2, 3)) * np.asarray(EULER_RANGE)
    return pos, eul, "3D2"


def _scenario_dict(template: Scenario, name: str, pos, eul, mass, mu, com, pad_offset) -> dict:
    t = template
    lst = lambda a: np.asarray(a, dtype=float).tolist()  # noqa: E731
    return {
        "name": name,
        "object": {"mass": float(mass), "size": lst(t.size), "com_offset": lst(com)},
        "contact": {"mu": float(mu), "safety": float(t.safety), "pad_radius": float(t.pad_radius)},
        "robots": {"model": "ur10e", "pad_offset": float(pad_offset), "qdot_max": lst(t.qdot_max),
                   "left_base": {"xyz": lst(t.left_base_xyz), "rpy": lst(t.left_base_rpy)},
                   "right_base": {"xyz": lst(t.right_base_xyz), "rpy": lst(t.right_base_rpy)}},
        "limits": {"fp_min": float(t.fp_min), "fp_max": float(t.fp_max), "jerk_max": lst(t.jerk_max)},
        "cost": {"k1": float(t.k1), "k2": float(t.k2)},
        "path": {"degree": int(t.degree), "position": lst(pos), "euler_xyz": lst(eul)},
    }


def _seeded(scn: Scenario, data: dict, rep: dict) -> Scenario:
    """The scenario again with the resolved branches' start angles as IK seeds."""
    data = dict(data, ik={"q0_left": rep["q_left"][0].tolist(), "q0_right": rep["q_right"][0].tolist()})
    return arms.resolve_ik(scenario_from_dict(data, source=scn.source))


def random_scenario(seed: int, i: int, kind: str = "mixed") -> Scenario:
    """Scenario ``i`` of the stream ``seed`` (see the module docstring)."""
    if kind == "mixed":
        kind = KINDS[i % len(KINDS)]
    rng = np.random.default_rng([seed, i])
    name = f"gen{seed}_{i:03d}_{kind}"
    last = None
    for _ in range(MAX_TRIES):
        pos, eul, base = _draw_path(rng, kind, i)
        mass = rng.uniform(*MASS_RANGE)
        mu = rng.uniform(*MU_RANGE)
        com = rng.uniform(-1.0, 1.0, size=2) * np.asarray(COM_RANGE)
        pad = rng.uniform(*PAD_OFFSET_RANGE)
        data = _scenario_dict(_template(base), name, pos, eul, mass, mu, com, pad)
        try:
            scn = arms.resolve_ik(scenario_from_dict(data, source=f"<generated {name}>"))
        except ScenarioError as exc:
            last = str(exc)
            continue
        rep = arms.path_report(scn)
        smin = min(rep["sigma_min_left"].min(), rep["sigma_min_right"].min())
        if smin < SIGMA_MARGIN:
            last = f"sigma_min {smin:.3g} < {SIGMA_MARGIN:g}"
            continue
        return _seeded(scn, data, rep)
    raise RuntimeError(f"random_scenario(seed={seed}, i={i}, kind={kind}): no valid path in "
                       f"{MAX_TRIES} draws (last: {last})")


def random_scenarios(n: int, seed: int = DEFAULT_SEED, kind: str = "mixed") -> list[Scenario]:
    """Scenarios 0..n-1 of the stream ``seed``."""
    return [random_scenario(seed, i, kind) for i in range(n)]


def scenario_dict(scn: Scenario) -> dict:
    """The TOML layout of a scenario (inverse of :func:`jaxgrasp.model.scenario.scenario_from_dict`)."""
    lst = lambda a: np.asarray(a, dtype=float).tolist()  # noqa: E731
    data = {
        "name": scn.name,
        "object": {"mass": float(scn.mass), "size": lst(scn.size), "com_offset": lst(scn.com_offset)},
        "contact": {"mu": float(scn.mu), "safety": float(scn.safety), "pad_radius": float(scn.pad_radius)},
        "robots": {"model": "ur10e", "pad_offset": float(scn.pad_offset), "qdot_max": lst(scn.qdot_max),
                   "left_base": {"xyz": lst(scn.left_base_xyz), "rpy": lst(scn.left_base_rpy)},
                   "right_base": {"xyz": lst(scn.right_base_xyz), "rpy": lst(scn.right_base_rpy)}},
        "limits": {"fp_min": float(scn.fp_min), "fp_max": float(scn.fp_max), "jerk_max": lst(scn.jerk_max)},
        "cost": {"k1": float(scn.k1), "k2": float(scn.k2)},
        "path": {"degree": int(scn.degree), "position": lst(scn.position), "euler_xyz": lst(scn.euler_xyz)},
    }
    if scn.has_seeds:
        data["ik"] = {"q0_left": lst(scn.q0_left), "q0_right": lst(scn.q0_right)}
    return data


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list):
        if v and isinstance(v[0], list):
            return "[\n" + "".join(f"  {_toml_value(x)},\n" for x in v) + "]"
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def scenario_toml(scn: Scenario) -> str:
    """TOML text of a scenario (floats written with repr: they read back exactly)."""
    data = scenario_dict(scn)
    out = [f"name = {_toml_value(data.pop('name'))}"]
    for table, keys in data.items():
        out.append(f"\n[{table}]")
        out += [f"{k} = {_toml_value(v)}" for k, v in keys.items()]
    return "\n".join(out) + "\n"


def write_scenario(scn: Scenario, path: str | Path) -> Path:
    """Write ``scn`` to ``path`` as TOML (folders created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(scenario_toml(scn))
    return path


def canonical(scn: Scenario) -> Scenario:
    """Same numbers with neutral labels: scenarios of one shape then share a compiled solver."""
    return dataclasses.replace(scn, name="scenario", source="<memory>")


__all__ = ["KINDS", "DEFAULT_SEED", "split_half", "random_scenario", "random_scenarios",
           "scenario_dict", "scenario_toml", "write_scenario", "canonical"]
