"""Paths from poses: the clamped B-spline of the scenario format fitted through waypoint poses.

    python -m jaxgrasp.path fit WAYPOINTS.toml --out SCENARIO.toml [--no-check]

A researcher has poses (COM position and XYZ Euler angles), not control points. The fit is a
linear least-squares problem in the control points of r(s) and theta(s) (uniform clamped knots
of docs/model.md, eq. 18) at the waypoints' path parameters s_i: the first and last control
points are the end poses exactly (a clamped spline passes through them), given end tangents
fix the second and second-to-last control points, and the interior ones minimise the squared
distance to the interior waypoints. With as many control points as waypoints (plus one per
given tangent) the spline interpolates them; with more, the poses leave directions free, and of
the best fits the one whose control polygon bends least is taken.

The waypoint file (TOML, SI units)::

    name = "my-path"
    template = "3D1"          # scenario giving every table but [path] (bundled name, or a file
                              # relative to this one); tables given here override its keys
    [waypoints]
    position = [[x, y, z], ...]      # (K, 3) m, K >= 2
    euler_xyz = [[ax, ay, az], ...]  # (K, 3) rad (default: zeros)
    degree = 4                       # default 4
    n_ctrl = 10                      # default: K plus one per given tangent (at least degree + 1)
    s = [0.0, ..., 1.0]              # path parameter of each pose, or
    times = [0.0, ..., 3.5]          # s, times of the poses (normalised to s), or
    parametrisation = "chord"        # "chord" (default), "uniform" or "greville" (n_ctrl = K)
    tangent_start = { position = [..], euler_xyz = [..] }   # optional d/ds at s = 0 (m, rad)
    tangent_end = { position = [..] }                       # optional d/ds at s = 1

The command writes the scenario, prints the fit error at the waypoints and runs the IK check
(:func:`jaxgrasp.model.arms.resolve_ik`: reach, singularity, branch switches). Exit 0 fitted and
reachable, 1 fitted but refused by the IK check (the file is written all the same), 2 bad input.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from jaxgrasp.model import bspline
from jaxgrasp.model.scenario import ScenarioError, bundled_path, load_scenario, scenario_from_dict

ANGLE_LENGTH = 0.2
"""m/rad: a rotation counts as this much travel in the chord-length parametrisation (about
the box's half-diagonal: the distance its corners move per radian)."""
RANK_TOL = 1e-10
"""Singular values of the fit's matrix below this fraction of the largest count as zero: the
directions the poses do not fix, chosen by the least bending of the control polygon."""
WAYPOINT_KEYS = ("position", "euler_xyz", "degree", "n_ctrl", "s", "times", "parametrisation",
                 "tangent_start", "tangent_end")
PARAMETRISATIONS = ("chord", "uniform", "greville")


@dataclasses.dataclass(frozen=True)
class Waypoints:
    """Poses to fit and how (numpy; validated by :func:`read_waypoints` or :func:`waypoints`)."""

    position: np.ndarray
    """(K, 3) m, COM positions in F_0."""
    euler_xyz: np.ndarray
    """(K, 3) rad, XYZ Euler angles."""
    s: np.ndarray
    """(K,) path parameter of each pose, 0 = s_0 < ... < s_K-1 = 1."""
    degree: int
    """Spline degree d >= 3."""
    n_ctrl: int
    """Control points n > d."""
    tangent_start: dict[str, np.ndarray]
    """d/ds at s = 0 given for "position" (m) and/or "euler_xyz" (rad)."""
    tangent_end: dict[str, np.ndarray]
    """d/ds at s = 1, the same keys."""


@dataclasses.dataclass(frozen=True)
class FitReport:
    """Control points of the fit and its error at the waypoints."""

    position: np.ndarray
    """(n, 3) m, control points of r(s)."""
    euler_xyz: np.ndarray
    """(n, 3) rad, control points of theta(s)."""
    s: np.ndarray
    """(K,) the waypoints' path parameters."""
    position_error: np.ndarray
    """(K,) m, |r(s_i) - position_i|."""
    euler_error: np.ndarray
    """(K,) rad, max_j |theta_j(s_i) - euler_i,j|."""

    def summary(self) -> str:
        i = int(np.argmax(self.position_error))
        j = int(np.argmax(self.euler_error))
        rms = float(np.sqrt(np.mean(self.position_error ** 2)))
        return (f"fit error at {self.s.size} waypoints: position max {self.position_error[i]:.3e} m "
                f"(waypoint {i}), rms {rms:.3e} m; Euler angles max {self.euler_error[j]:.3e} rad (waypoint {j})")


def _fail(source: str, key: str, value: Any, reason: str) -> ScenarioError:
    return ScenarioError(source, key, value, reason)


def _array(source: str, key: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _fail(source, key, value, f"expected numbers of shape {shape}") from None
    if arr.ndim != len(shape) or any(w is not None and h != w for h, w in zip(arr.shape, shape)):
        raise _fail(source, key, value, f"expected shape {tuple('K' if w is None else w for w in shape)}, "
                                        f"got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise _fail(source, key, value, "non-finite number")
    return arr


def chord_parameters(position: np.ndarray, euler_xyz: np.ndarray) -> np.ndarray:
    """s_i by accumulated chord length of [r, ANGLE_LENGTH theta] (uniform if all poses coincide)."""
    d = np.linalg.norm(np.diff(np.concatenate([position, ANGLE_LENGTH * euler_xyz], 1), axis=0), axis=1)
    total = d.sum()
    if total <= 0.0:
        return np.linspace(0.0, 1.0, position.shape[0])
    return np.concatenate([[0.0], np.cumsum(d) / total])


def greville(n_ctrl: int, degree: int) -> np.ndarray:
    """Greville abscissae of the clamped uniform knots: s values at which interpolation of
    n_ctrl waypoints is always well posed (Schoenberg-Whitney)."""
    t = bspline.clamped_knots(n_ctrl, degree)
    return np.array([t[j + 1:j + degree + 1].mean() for j in range(n_ctrl)])


def waypoints(position: Any, euler_xyz: Any = None, *, s: Any = None, times: Any = None, degree: Any = 4,
              n_ctrl: Any = None, parametrisation: Any = "chord", tangent_start: Any = None,
              tangent_end: Any = None, source: str = "<memory>") -> Waypoints:
    """Validated :class:`Waypoints`; errors (:class:`~jaxgrasp.model.scenario.ScenarioError`) name the
    source, the key (``waypoints.<key>``) and the value (the arguments are a file's raw values,
    hence ``Any``: this is where they are checked)."""
    key = lambda k: f"waypoints.{k}"  # noqa: E731
    pos = _array(source, key("position"), position, (None, 3))
    K = pos.shape[0]
    if K < 2:
        raise _fail(source, key("position"), position, "need at least 2 poses (start and end)")
    eul = np.zeros_like(pos) if euler_xyz is None else _array(source, key("euler_xyz"), euler_xyz, (K, 3))
    if isinstance(degree, bool) or not isinstance(degree, int) or degree < 3:
        raise _fail(source, key("degree"), degree, "expected an integer >= 3")
    tans = {}
    for side, tan in (("tangent_start", tangent_start), ("tangent_end", tangent_end)):
        tan = {} if tan is None else tan
        if not isinstance(tan, dict):
            raise _fail(source, key(side), tan, "expected a table { position = [..], euler_xyz = [..] }")
        for k in tan:
            if k not in ("position", "euler_xyz"):
                raise _fail(source, f"{key(side)}.{k}", tan[k], "unknown key (valid: position, euler_xyz)")
        tans[side] = {k: _array(source, f"{key(side)}.{k}", v, (3,)) for k, v in tan.items()}
    extra = int(bool(tans["tangent_start"])) + int(bool(tans["tangent_end"]))
    n = max(K + extra, degree + 1) if n_ctrl is None else n_ctrl
    if isinstance(n, bool) or not isinstance(n, int) or n <= degree:
        raise _fail(source, key("n_ctrl"), n_ctrl, f"expected an integer > degree = {degree}")
    if s is not None and times is not None:
        raise _fail(source, key("times"), times, "give s or times, not both")
    if parametrisation not in PARAMETRISATIONS:
        raise _fail(source, key("parametrisation"), parametrisation, f"expected one of {', '.join(PARAMETRISATIONS)}")
    if times is not None:
        t = _array(source, key("times"), times, (K,))
        if not np.all(np.diff(t) > 0):
            raise _fail(source, key("times"), times, "must be strictly increasing")
        sv = (t - t[0]) / (t[-1] - t[0])
    elif s is not None:
        sv = _array(source, key("s"), s, (K,))
        if sv[0] != 0.0 or sv[-1] != 1.0 or not np.all(np.diff(sv) > 0):
            raise _fail(source, key("s"), s, "must increase strictly from 0 to 1")
    elif parametrisation == "greville":
        if n != K:
            raise _fail(source, key("parametrisation"), parametrisation,
                        f"greville needs n_ctrl = number of poses ({K}), got {n}")
        sv = greville(n, degree)
    elif parametrisation == "uniform":
        sv = np.linspace(0.0, 1.0, K)
    else:
        sv = chord_parameters(pos, eul)
    return Waypoints(pos, eul, sv, degree, n, tans["tangent_start"], tans["tangent_end"])


def _fit_one(wp: Waypoints, values: np.ndarray, field: str, source: str) -> np.ndarray:
    n, d = wp.n_ctrl, wp.degree
    B = np.asarray(bspline.basis(wp.s, n, d, nderiv=1))
    A = B[:, 0, :]
    ctrl = np.full((n, 3), np.nan)
    ctrl[0], ctrl[-1] = values[0], values[-1]
    fixed = [0, n - 1]
    ends = np.asarray(bspline.basis(np.array([0.0, 1.0]), n, d, nderiv=1))[:, 1, :]
    if field in wp.tangent_start:
        # r'(0) = b0 C_0 + b1 C_1 (only the first two bases have a slope at s = 0)
        ctrl[1] = (wp.tangent_start[field] - ends[0, 0] * ctrl[0]) / ends[0, 1]
        fixed.append(1)
    if field in wp.tangent_end:
        ctrl[-2] = (wp.tangent_end[field] - ends[1, -1] * ctrl[-1]) / ends[1, -2]
        fixed.append(n - 2)
    if len(set(fixed)) != len(fixed):
        raise _fail(source, "waypoints.n_ctrl", n, "too few control points for the end poses and tangents")
    free = [j for j in range(n) if j not in fixed]
    rows = np.arange(1, wp.s.size - 1)
    if free:
        Af = A[np.ix_(rows, free)]
        rhs = values[rows] - A[np.ix_(rows, fixed)] @ ctrl[fixed]
        sol, null = _least_squares(Af, rhs)
        if null.shape[1]:
            # more free control points than the poses fix: of the best fits, the one whose control
            # polygon bends least (second differences), i.e. no arbitrary wiggle
            D = np.diff(np.eye(n), 2, axis=0)
            base = np.where(np.isnan(ctrl), 0.0, ctrl)
            base[free] = sol
            y = np.linalg.lstsq(D[:, free] @ null, -(D @ base), rcond=None)[0]
            sol = sol + null @ y
        ctrl[free] = sol
    return ctrl


def _least_squares(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the minimum-norm least-squares solution of A x = b, a basis of A's null space) by SVD,
    singular values below RANK_TOL of the largest counting as zero."""
    U, sv, Vt = np.linalg.svd(A, full_matrices=True)
    r = int(np.sum(sv > RANK_TOL * (sv[0] if sv.size else 0.0)))
    x = Vt[:r].T @ ((U[:, :r].T @ b) / sv[:r, None])
    return x, Vt[r:].T


def fit(wp: Waypoints, source: str = "<memory>") -> FitReport:
    """Control points of r(s) and theta(s) through ``wp`` and the fit error at every pose."""
    P = _fit_one(wp, wp.position, "position", source)
    O = _fit_one(wp, wp.euler_xyz, "euler_xyz", source)
    r = np.asarray(bspline.evaluate(P, wp.s, wp.degree, nderiv=0))[:, 0, :]
    th = np.asarray(bspline.evaluate(O, wp.s, wp.degree, nderiv=0))[:, 0, :]
    return FitReport(P, O, wp.s, np.linalg.norm(r - wp.position, axis=1), np.max(np.abs(th - wp.euler_xyz), axis=1))


def read_waypoints(path: str | Path) -> tuple[dict[str, Any], Waypoints]:
    """(the scenario's TOML layout without its path, the waypoints) of a waypoint file."""
    path = Path(path)
    source = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ScenarioError(source, "<file>", source, f"cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "<toml>", str(exc), "not valid TOML") from None
    if "waypoints" not in data or not isinstance(data["waypoints"], dict):
        raise _fail(source, "[waypoints]", data.get("waypoints"), "missing table")
    if "path" in data:
        raise _fail(source, "[path]", data["path"], "a waypoint file gives [waypoints], the fit writes [path]")
    wtab = data.pop("waypoints")
    for k in wtab:
        if k not in WAYPOINT_KEYS:
            raise _fail(source, f"waypoints.{k}", wtab[k], f"unknown key (valid: {', '.join(WAYPOINT_KEYS)})")
    if "position" not in wtab:
        raise _fail(source, "waypoints.position", None, "missing key")
    layout: dict[str, Any] = {}
    template = data.pop("template", None)
    if template is not None:
        if not isinstance(template, str):
            raise _fail(source, "template", template, "expected a bundled scenario name or a file")
        local = path.parent / template
        try:
            base = load_scenario(local if local.is_file() else bundled_path(template))
        except ScenarioError as exc:
            raise _fail(source, "template", template, f"cannot be loaded ({exc})") from None
        from jaxgrasp.model.generate import scenario_dict

        layout = scenario_dict(base)
        layout.pop("path")
    for k, v in data.items():
        if isinstance(v, dict) and isinstance(layout.get(k), dict):
            layout[k] = {**layout[k], **v}
        else:
            layout[k] = v
    wp = waypoints(wtab["position"], wtab.get("euler_xyz"), s=wtab.get("s"), times=wtab.get("times"),
                   degree=wtab.get("degree", 4), n_ctrl=wtab.get("n_ctrl"),
                   parametrisation=wtab.get("parametrisation", "chord"), tangent_start=wtab.get("tangent_start"),
                   tangent_end=wtab.get("tangent_end"), source=source)
    return layout, wp


def fit_file(path: str | Path):
    """(the fitted :class:`~jaxgrasp.model.scenario.Scenario`, its :class:`FitReport`) of a waypoint
    file; the scenario is validated as a loaded one is (every table but [path] must be there)."""
    layout, wp = read_waypoints(path)
    rep = fit(wp, str(path))
    layout["path"] = {"degree": wp.degree, "position": rep.position.tolist(), "euler_xyz": rep.euler_xyz.tolist()}
    return scenario_from_dict(layout, source=str(path)), rep




__all__ = ["ANGLE_LENGTH", "FitReport", "Waypoints", "chord_parameters", "fit", "fit_file", "greville",
           "read_waypoints", "waypoints"]
