"""What a sweep varies: the keys it accepts, ``KEY=VALUE`` arguments parsed into the
:class:`SweepConfig` that :func:`jaxgrasp.studies.sweep.run.sweep` takes (so the command line and the
library cannot drift apart), and a point of the sweep applied to a scenario.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
from pathlib import Path
from typing import Any

import numpy as np

from jaxgrasp.model.scenario import BUNDLED, Scenario, ScenarioError
from jaxgrasp.model.uncertainty import finite_number as _finite_number

# numeric scenario fields a sweep may set, with the shape of the field (0 = scalar)
FIELD_SHAPES: dict[str, int] = {
    "mu": 0, "safety": 0, "mass": 0, "size": 3, "com_offset": 2, "pad_radius": 0,
    "pad_offset": 0, "qdot_max": 6, "fp_min": 0, "fp_max": 0, "jerk_max": 2, "k1": 0, "k2": 0,
}
# keys whose change moves the flange targets: the IK branch must be re-resolved
_KINEMATIC = {"size", "com_offset", "pad_offset"}
# simple validity rules, mirroring the scenario loader's
_POSITIVE = {"mu", "mass", "size", "pad_radius", "qdot_max", "jerk_max"}
_NONNEG = {"pad_offset", "fp_min", "fp_max", "k1", "k2"}
OPTION_KEYS = ("scenario", "paths", "seed", "variant", "formulation", "N", "node_only", "solver", "execution",
               "bound", "certify", "solver_options", "chunk")
PATH_FIELDS = ("position", "euler_xyz")
DEFAULT_POINTS = 21


def valid_keys() -> list[str]:
    keys = []
    for f, n in FIELD_SHAPES.items():
        keys.append(f)
        keys += [f"{f}.{i}" for i in range(n)]
    return keys + [f"path.{f}.I.J" for f in PATH_FIELDS] + list(OPTION_KEYS)


def _path_key(key: str) -> tuple[str, int, int] | None:
    """(field, control point, coordinate) of a ``path.FIELD.I.J`` key, else None."""
    parts = key.split(".")
    if len(parts) != 4 or parts[0] != "path" or parts[1] not in PATH_FIELDS:
        return None
    if not (parts[2].isdigit() and parts[3].isdigit()) or int(parts[3]) > 2:
        raise SweepError(f"{key}: expected path.{parts[1]}.I.J with I a control point and J in 0, 1, 2")
    return parts[1], int(parts[2]), int(parts[3])


class SweepError(ValueError):
    """A malformed sweep specification (one line, with the valid keys)."""


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """What to sweep and how; the command line fills exactly this."""

    values: dict[str, tuple[float, ...]]
    """Swept numeric keys (dotted names) and their values; cartesian product."""
    scenarios: tuple[str, ...] = BUNDLED
    """Bundled names or TOML paths of the base scenarios."""
    paths: str | None = None
    """``random:K`` or a folder of scenario files: the sweep's scenarios instead of ``scenarios``."""
    seed: int = 2026
    """Stream of ``paths=random:K`` (:func:`jaxgrasp.model.generate.random_scenarios`)."""
    variants: tuple[str, ...] = ("const",)
    """f_p variants solved at every point: 'const' and/or 'vary'."""
    formulation: str = "reduced"
    """'reduced' (q from the IK) or 'full' (q integrated)."""
    N: int = 100
    """Intervals of the transcription."""
    node_only: bool = False
    """Constrain the nodes only (else 4 constraint points per interval)."""
    solver: str = "jax"
    """'jax' (the project's solver) or 'casadi' (the IPOPT reference)."""
    execution: str = "auto"
    """JAX back end: 'single' (one compiled solve after another), 'batch' (vmapped, sharded
    over the devices) or 'auto' (single on a CPU, where two cores give vmap no parallelism
    and a batch runs as long as its slowest problem; batch on a GPU)."""
    solver_options: str = ""
    """JAX solver settings, ``name=value,...`` (:meth:`jaxgrasp.nlp.SolverConfig.from_overrides`),
    on top of the back end's own (e.g. ``model_passes=1`` for batches)."""
    bound: bool = False
    """Also the convex bound of every converged plan's point and the plan's gap to it
    (:func:`jaxgrasp.bound.bound`: one SOCP per point, ~0.1-1 s each, hence off by default)."""
    certify: bool = True
    """Certify every converged plan (:mod:`jaxgrasp.ocp.certify`: the rows' ``certified`` and
    ``cert_margin_<family>`` columns; ~0.05-0.1 s a plan on a CPU core, benchmarks/certify.py);
    ``certify=no`` leaves them out of a large sweep."""
    out: Path | None = None
    """Output folder (default runs/sweep-YYYYmmdd-HHMMSS)."""
    overwrite: bool = False
    """Write into an ``out`` folder that already holds a sweep's results (else refused)."""
    resume: bool = False
    """Continue the sweep whose chunks ``out`` holds: solve only the cases it lacks (the
    folder's manifest must define the same sweep)."""
    chunk: int | None = None
    """Cases per chunk, the unit written to ``out/chunks`` as it is solved (default: a batch
    back end's call width, else :data:`jaxgrasp.studies.sweep.run.CHUNK_CASES`)."""

    @property
    def points(self) -> list[dict[str, float]]:
        """The cartesian product of the swept values, one dict per point."""
        keys = list(self.values)
        return [dict(zip(keys, combo)) for combo in itertools.product(*(self.values[k] for k in keys))]


def finite_number(text: str, where: str, error: type[Exception] = SweepError) -> float:
    """``float(text)``, or ``error`` naming ``where`` when the text is not a finite number."""
    return _finite_number(text, where, error)


def _parse_number(key: str, text: str) -> float:
    return finite_number(text, f"{key}={text}")


def parse_values(key: str, text: str) -> tuple[float, ...]:
    """``lo:hi`` (21 points), ``lo:hi:n``, ``a,b,c`` or a single number."""
    if ":" in text:
        parts = text.split(":")
        if len(parts) not in (2, 3) or any(not p for p in parts):
            raise SweepError(f"{key}={text}: a range is lo:hi or lo:hi:n")
        lo, hi = _parse_number(key, parts[0]), _parse_number(key, parts[1])
        n = DEFAULT_POINTS
        if len(parts) == 3:
            try:
                n = int(parts[2])
            except ValueError:
                raise SweepError(f"{key}={text}: the number of points {parts[2]!r} is not an integer") from None
            if n < 1:
                raise SweepError(f"{key}={text}: the number of points must be >= 1")
        if hi < lo:
            raise SweepError(f"{key}={text}: empty range (hi < lo)")
        return tuple(float(v) for v in np.linspace(lo, hi, n))
    vals = tuple(_parse_number(key, t) for t in text.split(","))
    if not vals:
        raise SweepError(f"{key}={text}: no values")
    return vals


def _check_value(key: str, v: float):
    field = key.split(".")[0]
    if field in _POSITIVE and v <= 0:
        raise SweepError(f"{key}={v:g}: must be > 0")
    if field in _NONNEG and v < 0:
        raise SweepError(f"{key}={v:g}: must be >= 0")
    if field == "safety" and not (0 < v <= 1):
        raise SweepError(f"{key}={v:g}: must be in (0, 1]")


class _Parser(argparse.ArgumentParser):
    """argparse whose usage errors raise :class:`SweepError` (for library callers)."""

    def error(self, message: str):
        raise SweepError(message)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The sweep's arguments on ``ap``: ``KEY=VALUE`` tokens, ``--out DIR``, ``--overwrite``, ``--resume``."""
    ap.add_argument("pairs", nargs="*", metavar="KEY=VALUE", help="a swept key or an option (keys below)")
    ap.add_argument("--out", type=Path, metavar="DIR",
                    help="output folder (default runs/sweep-YYYYmmdd-HHMMSS)")
    ap.add_argument("--overwrite", action="store_true",
                    help="write into a folder that holds another sweep's results")
    ap.add_argument("--resume", action="store_true",
                    help="continue the (killed) sweep whose chunks --out DIR holds: solve only the cases it lacks")


def parse_args(argv: list[str], ap: argparse.ArgumentParser | None = None) -> SweepConfig:
    """Parse ``KEY=VALUE`` arguments, ``--out DIR`` and ``--overwrite`` (in any order) into a
    :class:`SweepConfig`; ``ap`` is a parser with :func:`add_arguments` (default: one whose
    usage errors raise :class:`SweepError`)."""
    if ap is None:
        ap = _Parser(prog="sweep", add_help=False)
        add_arguments(ap)
    return from_namespace(ap.parse_intermixed_args(argv))


def from_namespace(a: argparse.Namespace) -> SweepConfig:
    """The :class:`SweepConfig` of a namespace parsed with :func:`add_arguments`'s arguments."""
    if a.resume and a.overwrite:
        raise SweepError("--resume and --overwrite: choose one")
    if a.resume and a.out is None:
        raise SweepError("--resume: give the folder of the sweep to continue (--out DIR)")
    return parse_pairs(a.pairs, out=a.out, overwrite=a.overwrite, resume=a.resume)


def _split_pairs(pairs: list[str]) -> tuple[dict[str, tuple[float, ...]], dict[str, str]]:
    """(swept values by key, option texts by key) of ``KEY=VALUE`` tokens."""
    values: dict[str, tuple[float, ...]] = {}
    opts: dict[str, str] = {}
    for a in pairs:
        if "=" not in a:
            raise SweepError(f"{a}: expected KEY=VALUE (valid keys: {', '.join(valid_keys())})")
        key, text = a.split("=", 1)
        if key not in valid_keys() and _path_key(key) is None:
            raise SweepError(f"{key}: unknown key (valid keys: {', '.join(valid_keys())})")
        if not text:
            raise SweepError(f"{key}=: empty value")
        if key in OPTION_KEYS:
            opts[key] = text
            continue
        if key in values:
            raise SweepError(f"{key}: given twice")
        vals = parse_values(key, text)
        for v in vals:
            _check_value(key, v)
        values[key] = vals
    return values, opts


def _yes_no(key: str, text: str, expected: str) -> bool:
    t = text.lower()
    if t not in ("true", "false", "1", "0", "yes", "no"):
        raise SweepError(f"{key}={text}: expected {expected}")
    return t in ("true", "1", "yes")


def _choice(opts: dict[str, str], key: str, choices: tuple[str, ...], expected: str) -> str:
    if opts[key] not in choices:
        raise SweepError(f"{key}={opts[key]}: expected {expected}")
    return opts[key]


def _scenario_options(opts: dict[str, str]) -> dict[str, Any]:
    """The SweepConfig fields of ``scenario=``, ``paths=`` and ``seed=``."""
    cfg: dict[str, Any] = {}
    if "scenario" in opts:
        cfg["scenarios"] = tuple(s for s in opts["scenario"].split(",") if s)
        if not cfg["scenarios"]:
            raise SweepError("scenario=: no scenario given")
    if "paths" in opts:
        if "scenario" in opts:
            raise SweepError("paths= and scenario= both given: choose one")
        kind, sep, k = opts["paths"].partition(":")
        if sep and (kind != "random" or not k.isdigit() or int(k) < 1):
            raise SweepError(f"paths={opts['paths']}: expected random:K (K >= 1) or a folder of scenario files")
        if not sep and not Path(opts["paths"]).is_dir():
            raise SweepError(f"paths={opts['paths']}: not a folder (expected random:K or a folder of .toml files)")
        cfg["paths"] = opts["paths"]
    if "seed" in opts:
        if not opts["seed"].isdigit():
            raise SweepError(f"seed={opts['seed']}: expected a non-negative integer")
        cfg["seed"] = int(opts["seed"])
    return cfg


def _solver_options(opts: dict[str, str]) -> dict[str, Any]:
    """The SweepConfig fields of the solver options (variant=, N=, solver=, ...)."""
    cfg: dict[str, Any] = {}
    if "variant" in opts:
        v = _choice(opts, "variant", ("const", "vary", "both"), "const, vary or both")
        cfg["variants"] = ("const", "vary") if v == "both" else (v,)
    if "formulation" in opts:
        cfg["formulation"] = _choice(opts, "formulation", ("reduced", "full"), "reduced or full")
    if "N" in opts:
        try:
            cfg["N"] = int(opts["N"])
        except ValueError:
            raise SweepError(f"N={opts['N']}: expected an integer") from None
        if cfg["N"] < 2:
            raise SweepError(f"N={cfg['N']}: must be >= 2")
    if "node_only" in opts:
        cfg["node_only"] = _yes_no("node_only", opts["node_only"], "true or false")
    if "bound" in opts:
        cfg["bound"] = _yes_no("bound", opts["bound"], "yes or no")
    if "certify" in opts:
        cfg["certify"] = _yes_no("certify", opts["certify"], "yes or no")
    if "solver" in opts:
        cfg["solver"] = _choice(opts, "solver", ("casadi", "jax"), "casadi or jax")
    if "execution" in opts:
        cfg["execution"] = _choice(opts, "execution", ("auto", "single", "batch"), "auto, single or batch")
    if "solver_options" in opts:
        if cfg.get("solver") == "casadi":
            raise SweepError("solver_options= sets the JAX solver; it does not apply with solver=casadi")
        from jaxgrasp.nlp.config import SolverConfig

        try:
            SolverConfig.from_overrides(opts["solver_options"])
        except ValueError as e:
            raise SweepError(f"solver_options={opts['solver_options']}: {e}") from None
        cfg["solver_options"] = opts["solver_options"]
    return cfg


def _chunk_option(opts: dict[str, str]) -> dict[str, Any]:
    if "chunk" not in opts:
        return {}
    if not opts["chunk"].isdigit() or int(opts["chunk"]) < 1:
        raise SweepError(f"chunk={opts['chunk']}: expected a positive integer (cases per chunk)")
    return {"chunk": int(opts["chunk"])}


def parse_pairs(pairs: list[str], out: Path | None = None, overwrite: bool = False, resume: bool = False
                ) -> SweepConfig:
    """The :class:`SweepConfig` of ``KEY=VALUE`` tokens (:class:`SweepError`, one line, for a
    malformed one), writing to ``out``."""
    values, opts = _split_pairs(pairs)
    conf = SweepConfig(values=values, out=out, overwrite=overwrite, resume=resume, **_scenario_options(opts),
                       **_solver_options(opts), **_chunk_option(opts))
    if not conf.points:
        raise SweepError("the sweep is empty")
    return conf


# ---------------------------------------------------------------------------------------
# Applying a point to a scenario
# ---------------------------------------------------------------------------------------


def apply_point(base: Scenario, point: dict[str, float]) -> Scenario:
    """The scenario with the point's values set (dotted names index into vector fields)."""
    changes: dict[str, np.ndarray] = {}
    kinematic = False
    for key, v in point.items():
        pk = _path_key(key)
        if pk is not None:
            field, i, j = pk
            if i >= base.n_ctrl:
                raise ScenarioError(base.source, key, v, f"control point {i} out of range "
                                    f"(the path has {base.n_ctrl} control points)")
            arr = changes.get(field, np.array(getattr(base, field), dtype=float)).copy()
            arr[i, j] = v
            changes[field] = arr
            kinematic = True
            continue
        field, _, idx = key.partition(".")
        kinematic |= field in _KINEMATIC
        arr = changes.get(field, np.array(getattr(base, field), dtype=float)).copy()
        if idx:
            arr[int(idx)] = v
        else:
            arr[...] = v
        changes[field] = arr
    scn = base.replace(**changes)
    if float(scn.fp_min) >= float(scn.fp_max):
        raise ScenarioError(base.source, "limits.fp_min", float(scn.fp_min),
                            f"must be < limits.fp_max = {float(scn.fp_max):g}")
    if kinematic:
        from jaxgrasp.model.arms import resolve_ik

        scn = resolve_ik(scn)
    return scn
