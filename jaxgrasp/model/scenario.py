"""Scenarios: TOML files (docs/scenario-format.md) loaded and validated into a frozen pytree.

Every numeric field is a float64 ``jax.Array`` leaf, so a batch of scenarios that differ in
``mu``, ``mass``, ``com_offset``, ... vmaps through one compilation. Fields that fix shapes
or loop bounds (``degree``, the number of control points) and labels are static metadata.

Validation happens here, before anything is traced: a missing or unknown key, a wrong
shape, a non-finite number or an out-of-range value raises one :class:`ScenarioError`
whose message names the file, the key and the value.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

GRAVITY = 9.81
"""Magnitude of gravity, m/s^2; F_0 has g = [0, 0, -GRAVITY]."""


class ScenarioError(ValueError):
    """A malformed or infeasible scenario; the message names file, key and value."""

    def __init__(self, source: str, key: str, value: Any, reason: str):
        self.source, self.key, self.value, self.reason = source, key, value, reason
        super().__init__(f"{source}: {key} = {_short(value)}: {reason}")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Scenario:
    """One planning problem: object, contacts, robots, limits, cost weights and path.

    Array fields are float64 leaves (traceable, vmappable); fields marked static are
    compile-time metadata.
    """

    mass: jax.Array
    """() kg, object mass m_b."""
    size: jax.Array
    """(3,) m, box extents [a, b, c] along x_b, y_b, z_b; the grasp width w_b = a."""
    com_offset: jax.Array
    """(2,) m, [e_x, e_y]: COM misalignment in F_l (eq. 16)."""
    mu: jax.Array
    """() raw static friction coefficient."""
    safety: jax.Array
    """() safety factor, mu* = safety * mu is used in the constraints."""
    pad_radius: jax.Array
    """() m, radius R of the circular contact discs."""
    pad_offset: jax.Array
    """() m, flange to contact surface along the tool z axis."""
    qdot_max: jax.Array
    """(6,) rad/s, joint-speed limit of each joint (same for both arms)."""
    left_base_xyz: jax.Array
    """(3,) m, left robot base position in F_0."""
    left_base_rpy: jax.Array
    """(3,) rad, left base orientation, R = Rz(yaw) Ry(pitch) Rx(roll)."""
    right_base_xyz: jax.Array
    """(3,) m, right robot base position in F_0."""
    right_base_rpy: jax.Array
    """(3,) rad, right base orientation."""
    fp_min: jax.Array
    """() N, lower bound of the internal force f_p."""
    fp_max: jax.Array
    """() N, upper bound of f_p."""
    jerk_max: jax.Array
    """(2,) [s^-3, N s^-3], bounds on |u| = |[jerk of s, jerk of f_p]|."""
    k1: jax.Array
    """() weight of f_p in the running cost 1 + k1 f_p + k2 u'u."""
    k2: jax.Array
    """() weight of u'u."""
    position: jax.Array
    """(n, 3) m, B-spline control points p_j of the COM position r(s) in F_0."""
    euler_xyz: jax.Array
    """(n, 3) rad, B-spline control points o_j of the XYZ Euler angles theta(s)."""
    q0_left: jax.Array
    """(6,) rad, IK seed of the left arm at s = 0 (zeros when ``has_seeds`` is False)."""
    q0_right: jax.Array
    """(6,) rad, IK seed of the right arm at s = 0."""
    ik_branch: jax.Array
    """(2,) int32, closed-form IK branch followed along the path by [left, right] (zeros
    until :func:`jaxgrasp.model.arms.resolve_ik` chooses them)."""
    ik_wrap: jax.Array
    """(2, 6) rad, multiples of 2 pi added to the IK angles so q(0) lies nearest the seed."""
    name: str = dataclasses.field(default="scenario", metadata=dict(static=True))
    """Label of the scenario (static)."""
    source: str = dataclasses.field(default="<memory>", metadata=dict(static=True))
    """File the scenario came from, used in error messages (static)."""
    degree: int = dataclasses.field(default=4, metadata=dict(static=True))
    """B-spline degree d >= 3 (static)."""
    has_seeds: bool = dataclasses.field(default=False, metadata=dict(static=True))
    """Whether ``[ik]`` gave seeds (static)."""
    ik_resolved: bool = dataclasses.field(default=False, metadata=dict(static=True))
    """Whether ``ik_branch`` and ``ik_wrap`` were chosen and the path checked
    (:func:`jaxgrasp.model.arms.resolve_ik`; static, so the joint path refuses a scenario
    without them before tracing)."""

    # -- derived quantities -------------------------------------------------------------
    @property
    def n_ctrl(self) -> int:
        """Number of B-spline control points (static: from the array shape)."""
        return self.position.shape[-2]

    @property
    def mu_star(self) -> jax.Array:
        """Friction coefficient used in the constraints, mu* = safety * mu."""
        return self.safety * self.mu

    @property
    def torsion_coeff(self) -> jax.Array:
        """c = (2/3) mu* R: |t_N| <= c |f_N| (eq. 15)."""
        return (2.0 / 3.0) * self.mu_star * self.pad_radius

    @property
    def width(self) -> jax.Array:
        """Grasp width w_b = a (pads on the faces normal to x_b)."""
        return self.size[..., 0]

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with some fields changed (numeric values converted to float64)."""
        conv = {}
        for key, value in changes.items():
            if key in _STATIC or key == "ik_branch":
                conv[key] = value
            else:
                conv[key] = jnp.asarray(value, dtype=jnp.float64)
        return dataclasses.replace(self, **conv)

    def shape_key(self) -> tuple:
        """(tree structure, leaf shapes): scenarios with equal keys stack into one batch."""
        leaves, tree = jax.tree_util.tree_flatten(self)
        return str(tree), tuple(np.shape(x) for x in leaves)

    def unlabelled(self) -> "Scenario":
        """The scenario without its labels (name, source: static fields), so that problems
        that differ only in numeric values share one compiled program."""
        if self.name == "" and self.source == "":
            return self
        return dataclasses.replace(self, name="", source="")


_STATIC = {"name", "source", "degree", "has_seeds", "ik_resolved"}

NUMERIC_FIELDS: tuple[str, ...] = tuple(
    f.name
    for f in dataclasses.fields(Scenario)
    if f.name not in _STATIC and f.name not in ("ik_branch", "ik_wrap")
)
"""Numeric fields a sweep may vary (dotted names like ``com_offset.0`` index into them)."""


# ---------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------

_SCHEMA: dict[str, dict[str, str]] = {
    "object": {"mass": "req", "size": "req", "com_offset": "req"},
    "contact": {"mu": "req", "safety": "req", "pad_radius": "req"},
    "robots": {
        "model": "req",
        "pad_offset": "req",
        "qdot_max": "req",
        "left_base": "req",
        "right_base": "req",
    },
    "limits": {"fp_min": "req", "fp_max": "req", "jerk_max": "req"},
    "cost": {"k1": "req", "k2": "req"},
    "path": {"degree": "req", "position": "req", "euler_xyz": "req"},
    "ik": {"q0_left": "opt", "q0_right": "opt"},
}
_OPTIONAL_TABLES = {"ik"}


class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, value: Any, reason: str) -> ScenarioError:
        return ScenarioError(self.source, key, value, reason)

    def array(self, key: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
        bad = _non_number(value, len(shape))
        if bad is not None:
            where, item = bad
            raise self.fail(key, value, f"expected numbers of shape {_shape_text(shape)}"
                            + (f" ({key}{where} = {_short(item)} is not a number)" if where else ""))
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(key, value, f"expected numbers of shape {_shape_text(shape)}") from None
        if arr.dtype == object or arr.ndim != len(shape) or any(
            want is not None and have != want for have, want in zip(arr.shape, shape)
        ):
            raise self.fail(
                key, value, f"expected shape {_shape_text(shape)}, got {_shape_text(arr.shape)}"
            )
        if not np.all(np.isfinite(arr)):
            raise self.fail(key, value, "non-finite number")
        return arr

    def scalar(self, key: str, value: Any, *, lo: float | None = None, lo_open: bool = False,
               hi: float | None = None, hi_open: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, value, "expected a number")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(key, value, "non-finite number")
        if lo is not None and (x < lo or (lo_open and x == lo)):
            raise self.fail(key, value, f"must be {'>' if lo_open else '>='} {lo:g}")
        if hi is not None and (x > hi or (hi_open and x == hi)):
            raise self.fail(key, value, f"must be {'<' if hi_open else '<='} {hi:g}")
        return x


def _non_number(value: Any, depth: int, where: str = "") -> tuple[str, Any] | None:
    """(index text, item) of the first entry of a nested list that is not a number (strings
    and booleans are not numbers, as for scalar fields), or None; ``depth`` is the nesting
    a field of that shape has."""
    if depth == 0:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        return None if ok else (where, value)
    if not isinstance(value, list):
        return (where, value)
    for i, item in enumerate(value):
        bad = _non_number(item, depth - 1, f"{where}[{i}]")
        if bad is not None:
            return bad
    return None


def _shape_text(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("n" if s is None else str(s) for s in shape) + (",)" if len(shape) == 1 else ")")


def load_scenario(path: str | Path) -> Scenario:
    """Read, validate and build a :class:`Scenario` from a TOML file or a bundled name.

    ``path`` is a file path or the name of a bundled scenario (``"3D1"``, see
    :func:`bundled_path`); an existing file wins over a bundled name. Loading is validation
    only (nothing is traced or compiled): the IK branch of each arm is chosen, and the path
    checked for reachability, singularities and branch switches, by the separate step
    :func:`jaxgrasp.model.arms.resolve_ik` (the planner and the command lines call it).
    """
    path = bundled_path(path)
    source = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(source, "<file>", str(path), f"cannot read: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "<toml>", str(exc), "not valid TOML") from None
    return scenario_from_dict(data, source=source)


def _tables(rd: _Reader, data: Any) -> dict[str, dict[str, Any]]:
    """The scenario's tables, every key known and every required key present."""
    if not isinstance(data, dict):
        raise rd.fail("<root>", data, "expected a table")
    for key in data:
        if key != "name" and key not in _SCHEMA:
            raise rd.fail(key, data[key], f"unknown table (valid: name, {', '.join(_SCHEMA)})")
    if "name" not in data:
        raise rd.fail("name", None, "missing key")
    if not isinstance(data["name"], str) or not data["name"]:
        raise rd.fail("name", data["name"], "expected a non-empty string")
    tables: dict[str, dict[str, Any]] = {}
    for table, keys in _SCHEMA.items():
        if table not in data:
            if table in _OPTIONAL_TABLES:
                tables[table] = {}
                continue
            raise rd.fail(f"[{table}]", None, "missing table")
        tab = data[table]
        if not isinstance(tab, dict):
            raise rd.fail(table, tab, "expected a table")
        for key in tab:
            if key not in keys:
                raise rd.fail(f"{table}.{key}", tab[key], f"unknown key (valid: {', '.join(keys)})")
        for key, need in keys.items():
            if need == "req" and key not in tab:
                raise rd.fail(f"{table}.{key}", None, "missing key")
        tables[table] = tab
    return tables


def _object_and_contact(rd: _Reader, ob: dict, co: dict) -> dict[str, Any]:
    mass = rd.scalar("object.mass", ob["mass"], lo=0.0, lo_open=True)
    size = rd.array("object.size", ob["size"], (3,))
    if np.any(size <= 0):
        raise rd.fail("object.size", ob["size"], "every extent must be > 0")
    com_offset = rd.array("object.com_offset", ob["com_offset"], (2,))
    mu = rd.scalar("contact.mu", co["mu"], lo=0.0, lo_open=True)
    safety = rd.scalar("contact.safety", co["safety"], lo=0.0, lo_open=True, hi=1.0)
    pad_radius = rd.scalar("contact.pad_radius", co["pad_radius"], lo=0.0, lo_open=True)
    if float(np.hypot(*com_offset)) >= 0.5 * float(min(size[1], size[2])):
        raise rd.fail("object.com_offset", ob["com_offset"],
                      "the contact centre must lie on the box face (|offset| < half the face)")
    return dict(mass=mass, size=size, com_offset=com_offset, mu=mu, safety=safety, pad_radius=pad_radius)


def _robots(rd: _Reader, ro: dict) -> dict[str, Any]:
    if ro["model"] != "ur10e":
        raise rd.fail("robots.model", ro["model"], 'only "ur10e" is supported')
    pad_offset = rd.scalar("robots.pad_offset", ro["pad_offset"], lo=0.0)
    qd = ro["qdot_max"]
    if isinstance(qd, list):
        qdot_max = rd.array("robots.qdot_max", qd, (6,))
    else:
        qdot_max = np.full(6, rd.scalar("robots.qdot_max", qd))
    if np.any(qdot_max <= 0):
        raise rd.fail("robots.qdot_max", qd, "must be > 0")
    bases = {}
    for side in ("left_base", "right_base"):
        base = ro[side]
        if not isinstance(base, dict):
            raise rd.fail(f"robots.{side}", base, "expected a table { xyz = [..], rpy = [..] }")
        for key in base:
            if key not in ("xyz", "rpy"):
                raise rd.fail(f"robots.{side}.{key}", base[key], "unknown key (valid: xyz, rpy)")
        for key in ("xyz", "rpy"):
            if key not in base:
                raise rd.fail(f"robots.{side}.{key}", None, "missing key")
            bases[f"{side}_{key}"] = rd.array(f"robots.{side}.{key}", base[key], (3,))
    return dict(pad_offset=pad_offset, qdot_max=qdot_max, **bases)


def _limits_and_cost(rd: _Reader, li: dict, cs: dict) -> dict[str, Any]:
    fp_min = rd.scalar("limits.fp_min", li["fp_min"], lo=0.0)
    fp_max = rd.scalar("limits.fp_max", li["fp_max"], lo=0.0)
    if fp_min >= fp_max:
        raise rd.fail("limits.fp_min", li["fp_min"], f"must be < limits.fp_max = {fp_max:g}")
    jerk_max = rd.array("limits.jerk_max", li["jerk_max"], (2,))
    if np.any(jerk_max <= 0):
        raise rd.fail("limits.jerk_max", li["jerk_max"], "must be > 0")
    k1 = rd.scalar("cost.k1", cs["k1"], lo=0.0)
    k2 = rd.scalar("cost.k2", cs["k2"], lo=0.0)
    return dict(fp_min=fp_min, fp_max=fp_max, jerk_max=jerk_max, k1=k1, k2=k2)


def _path(rd: _Reader, pa: dict) -> tuple[int, Any, Any]:
    degree = pa["degree"]
    if isinstance(degree, bool) or not isinstance(degree, int):
        raise rd.fail("path.degree", degree, "expected an integer")
    if degree < 3:
        raise rd.fail("path.degree", degree, "must be >= 3")
    position = rd.array("path.position", pa["position"], (None, 3))
    euler = rd.array("path.euler_xyz", pa["euler_xyz"], (None, 3))
    n = position.shape[0]
    if euler.shape[0] != n:
        raise rd.fail("path.euler_xyz", f"{euler.shape[0]} rows",
                      f"must have as many rows as path.position ({n})")
    if n <= degree:
        raise rd.fail("path.degree", degree,
                      f"needs more control points than the degree (path.position has {n})")
    if np.ptp(position, axis=0).max() == 0.0 and np.ptp(euler, axis=0).max() == 0.0:
        raise rd.fail("path.position", pa["position"],
                      "all control points equal and path.euler_xyz constant: the box does not move")
    return degree, position, euler


def _seeds(rd: _Reader, ik: dict) -> tuple[bool, Any, Any]:
    has_left, has_right = "q0_left" in ik, "q0_right" in ik
    if has_left != has_right:
        missing = "ik.q0_right" if has_left else "ik.q0_left"
        raise rd.fail(missing, None, "missing key (give both seeds or none)")
    q0_left = rd.array("ik.q0_left", ik["q0_left"], (6,)) if has_left else np.zeros(6)
    q0_right = rd.array("ik.q0_right", ik["q0_right"], (6,)) if has_right else np.zeros(6)
    return has_left, q0_left, q0_right


def scenario_from_dict(data: dict[str, Any], *, source: str = "<memory>") -> Scenario:
    """Validate a parsed TOML mapping (same layout as the file) into a :class:`Scenario`
    (IK branches not chosen yet: :func:`jaxgrasp.model.arms.resolve_ik`)."""
    rd = _Reader(source)
    tables = _tables(rd, data)
    ob, co, ro, li, cs, pa, ik = (tables[t] for t in _SCHEMA)
    num = {**_object_and_contact(rd, ob, co), **_robots(rd, ro), **_limits_and_cost(rd, li, cs)}
    degree, position, euler = _path(rd, pa)
    has_seeds, q0_left, q0_right = _seeds(rd, ik)
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    return Scenario(
        **{k: f(v) for k, v in num.items()},
        position=f(position), euler_xyz=f(euler), q0_left=f(q0_left), q0_right=f(q0_right),
        ik_branch=jnp.zeros(2, dtype=jnp.int32), ik_wrap=jnp.zeros((2, 6), dtype=jnp.float64),
        name=data["name"], source=source, degree=degree, has_seeds=has_seeds,
    )


BUNDLED_DIR = Path(__file__).resolve().parent.parent / "scenarios"
"""Folder of the four campaign scenarios, package data so that an installed copy has them
(``experiments/scenarios/`` holds byte-identical copies for browsing)."""

BUNDLED = ("3D1", "3D2", "6D1", "6D2")
"""Names of the bundled scenarios (the paper's four paths)."""


def bundled_path(name: str | Path) -> Path:
    """Path of a bundled scenario by name (``"3D1"``), or the argument itself if it is a path.

    An existing file (or anything ending in ``.toml`` or holding a folder separator) is a
    path and is returned unchanged; a bare name that is not a file must be bundled, else
    :class:`ScenarioError` lists the bundled names.
    """
    p = Path(name)
    if p.suffix == ".toml" or p.exists() or len(p.parts) != 1:
        return p
    q = BUNDLED_DIR / f"{p.name}.toml"
    if not q.is_file():
        raise ScenarioError(str(q), "scenario", str(name),
                            f"no such bundled scenario (bundled: {', '.join(BUNDLED)})")
    return q
