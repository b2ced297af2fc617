"""Robustness sweeps: how the optimal plan changes with friction, mass, offsets, limits, paths.

    python -m jaxgrasp.sweep [KEY=VALUE ...] [--out DIR] [--overwrite]

A VALUE is a number (``mu=0.5``), a range ``lo:hi`` (21 points) or ``lo:hi:n``, or a list
``a,b,c``. Several ranged keys form their cartesian product. KEYs:

* numeric scenario fields by dotted name: mu, safety, mass, size.0-2, com_offset.0-1,
  pad_radius, pad_offset, qdot_max (all joints) or qdot_max.0-5, fp_min, fp_max,
  jerk_max.0-1, k1, k2;
* path control points: ``path.position.I.J`` and ``path.euler_xyz.I.J`` (control point I,
  coordinate J of r(s) or theta(s));
* ``scenario=`` bundled names (3D1,3D2,6D1,6D2; default all four) or TOML paths;
* ``paths=random:K`` (K random scenarios of the generator, :mod:`jaxgrasp.generate`, stream
  ``seed=S``, default 2026) or ``paths=FOLDER`` (every ``*.toml`` in it), instead of
  ``scenario=``; a sweep over many paths runs as one batch where it runs batches (paths of
  every shape share the solver program);
* solver options: ``variant=const|vary|both`` (default const), ``formulation=reduced|full``,
  ``N=100``, ``node_only=true|false``, ``solver=jax|casadi`` (default jax: the project's
  solver, one compiled program per problem shape, kept across processes by the compile
  cache; on a CPU the points are solved one after another, on a GPU as vmapped batches
  sharded over every device. ``casadi``: the CasADi + IPOPT reference, one NLP built per
  scenario and re-solved for every point), ``execution=auto|single|batch`` (JAX only:
  ``auto`` picks single solves on a CPU and batches on a GPU), ``bound=yes`` (also the convex
  lower bound at every converged point and the plan's gap to it, (t_e - t_bound) / t_bound
  and likewise for J: in the results, summary.md and, dashed, the t_e plot; one SOCP per
  point, so off by default).

Examples::

    python -m jaxgrasp.sweep mu=0.4:0.6
    python -m jaxgrasp.sweep scenario=3D1,6D2 variant=both mu=0.1:0.6:11 mass=1.5,2.0,2.5
    python -m jaxgrasp.sweep scenario=my_path.toml com_offset.0=-0.03:0.03:7 --out runs/offset
    python -m jaxgrasp.sweep paths=random:64 seed=0 mu=0.5
    python -m jaxgrasp.sweep scenario=3D1 path.position.3.2=0.40:0.50:5
    python -m jaxgrasp.sweep scenario=3D1 mu=0.3:0.7:5 bound=yes

Outputs in ``--out`` (default ``runs/sweep-YYYYmmdd-HHMMSS``): results.csv and results.json
(one row per point: the swept keys, scenario, variant, solver, status, t_e, objective, f_p(0),
f_p,max, f_p,med, max speeds/accelerations, joint-speed ratio and fine-grid violations),
summary.md, and plots of t_e, f_p,max and f_p,med against each swept key. When mu is swept,
the convex bound (:mod:`jaxgrasp.bound`) gives each scenario's minimal mu, below which no
plan exists, whatever range is swept; where the swept range brackets the plans' own
minimum, it is found by bisection on feasibility (to 1e-3, starting at the bound's value).
Both are reported in summary.md; the plans' minimum is marked on the plots.
Infeasible or non-converged points are recorded with their status; the sweep goes on.
Every scenario is loaded and checked before the first solve (exit 2 with the loader's
one-line error), and a DIR that holds another sweep's results is refused unless
``--overwrite`` is given.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import itertools
import json
import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from jaxgrasp import arms
from jaxgrasp.scenario import BUNDLED, Scenario, ScenarioError, bundled_path, load_scenario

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
               "bound")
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
    paths: str | None = None
    """``random:K`` or a folder of scenario files: the sweep's scenarios instead of ``scenarios``."""
    seed: int = 2026
    """Stream of ``paths=random:K`` (:func:`jaxgrasp.generate.random_scenarios`)."""
    variants: tuple[str, ...] = ("const",)
    formulation: str = "reduced"
    N: int = 100
    node_only: bool = False
    solver: str = "jax"
    execution: str = "auto"
    """JAX back end: 'single' (one compiled solve after another), 'batch' (vmapped, sharded
    over the devices) or 'auto' (single on a CPU, where two cores give vmap no parallelism
    and a batch runs as long as its slowest problem; batch on a GPU)."""
    bound: bool = False
    """Also the convex bound of every converged plan's point and the plan's gap to it
    (:func:`jaxgrasp.bound.bound`: one SOCP per point, ~0.1-1 s each, hence off by default)."""
    out: Path | None = None
    overwrite: bool = False
    """Write into an ``out`` folder that already holds a sweep's results (else refused)."""

    @property
    def points(self) -> list[dict[str, float]]:
        keys = list(self.values)
        return [dict(zip(keys, combo)) for combo in itertools.product(*(self.values[k] for k in keys))]


def _parse_number(key: str, text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise SweepError(f"{key}={text}: {text!r} is not a number") from None
    if not math.isfinite(x):
        raise SweepError(f"{key}={text}: non-finite value")
    return x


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


def parse_args(argv: list[str]) -> SweepConfig:
    """Parse ``KEY=VALUE`` arguments (and ``--out DIR``) into a :class:`SweepConfig`."""
    values: dict[str, tuple[float, ...]] = {}
    opts: dict[str, Any] = {}
    out, overwrite = None, False
    args = list(argv)
    i = 0
    while i < len(args):
        a = args[i]
        if a == "--out":
            if i + 1 >= len(args):
                raise SweepError("--out needs a folder")
            out = Path(args[i + 1])
            i += 2
            continue
        if a.startswith("--out="):
            out = Path(a.split("=", 1)[1])
            i += 1
            continue
        if a == "--overwrite":
            overwrite = True
            i += 1
            continue
        if "=" not in a:
            raise SweepError(f"{a}: expected KEY=VALUE (valid keys: {', '.join(valid_keys())})")
        key, text = a.split("=", 1)
        if key not in valid_keys() and _path_key(key) is None:
            raise SweepError(f"{key}: unknown key (valid keys: {', '.join(valid_keys())})")
        if not text:
            raise SweepError(f"{key}=: empty value")
        if key in OPTION_KEYS:
            opts[key] = text
        else:
            if key in values:
                raise SweepError(f"{key}: given twice")
            vals = parse_values(key, text)
            for v in vals:
                _check_value(key, v)
            values[key] = vals
        i += 1
    cfg = dict(values=values, out=out, overwrite=overwrite)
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
    if "variant" in opts:
        v = opts["variant"]
        if v not in ("const", "vary", "both"):
            raise SweepError(f"variant={v}: expected const, vary or both")
        cfg["variants"] = ("const", "vary") if v == "both" else (v,)
    if "formulation" in opts:
        if opts["formulation"] not in ("reduced", "full"):
            raise SweepError(f"formulation={opts['formulation']}: expected reduced or full")
        cfg["formulation"] = opts["formulation"]
    if "N" in opts:
        try:
            cfg["N"] = int(opts["N"])
        except ValueError:
            raise SweepError(f"N={opts['N']}: expected an integer") from None
        if cfg["N"] < 2:
            raise SweepError(f"N={cfg['N']}: must be >= 2")
    if "node_only" in opts:
        t = opts["node_only"].lower()
        if t not in ("true", "false", "1", "0", "yes", "no"):
            raise SweepError(f"node_only={opts['node_only']}: expected true or false")
        cfg["node_only"] = t in ("true", "1", "yes")
    if "bound" in opts:
        t = opts["bound"].lower()
        if t not in ("true", "false", "1", "0", "yes", "no"):
            raise SweepError(f"bound={opts['bound']}: expected yes or no")
        cfg["bound"] = t in ("true", "1", "yes")
    if "solver" in opts:
        if opts["solver"] not in ("casadi", "jax"):
            raise SweepError(f"solver={opts['solver']}: expected casadi or jax")
        cfg["solver"] = opts["solver"]
    if "execution" in opts:
        if opts["execution"] not in ("auto", "single", "batch"):
            raise SweepError(f"execution={opts['execution']}: expected auto, single or batch")
        cfg["execution"] = opts["execution"]
    conf = SweepConfig(**cfg)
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
        from jaxgrasp.arms import resolve_ik

        scn = resolve_ik(scn)
    return scn


# ---------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------

ROW_METRICS = ("t_e", "objective", "f_p0", "f_p_max", "f_p_mean", "max_speed", "max_accel",
               "max_omega", "max_omega_dot", "max_joint_speed_ratio")


class _Progress:
    def __init__(self, total: int, stream=sys.stderr):
        self.total, self.done, self.bad, self.t0, self.stream = total, 0, 0, time.perf_counter(), stream

    def step(self, ok: bool):
        self.done += 1
        self.bad += 0 if ok else 1
        rate = self.done / max(time.perf_counter() - self.t0, 1e-9)
        width = 30
        fill = int(width * self.done / self.total)
        self.stream.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} points, "
                          f"{self.bad} infeasible/failed, {rate:.2f} solves/s")
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


def _opts(cfg: SweepConfig, variant: str):
    from jaxgrasp.problem import OCPOptions

    return OCPOptions(variant=variant, formulation=cfg.formulation, N=cfg.N,
                      constraint_points=1 if cfg.node_only else 4)


def _record(ver) -> dict[str, Any]:
    """A row's metrics and fine-grid violations from the plan's Verification."""
    out = {k: ver.metrics[k] for k in ROW_METRICS}
    out.update({f"viol_{k}": v for k, v in ver.violations.items()})
    return out


class _CasadiBackend:
    def __init__(self, cfg: SweepConfig):
        from jaxgrasp import casadi_ref

        self.ref, self.cfg, self.built = casadi_ref, cfg, {}

    def solve(self, scn, variant):
        opts = _opts(self.cfg, variant)
        args = (variant, opts.formulation, opts.N, opts.constraint_points)
        key = (scn.source, variant)
        if key not in self.built:
            self.built[key] = self.ref.build_casadi_ocp(scn, *args)
        try:
            sol = self.ref.solve_casadi(scn, *args, built=self.built[key])
        except ValueError:  # the built NLP does not fit this point (e.g. another IK branch)
            self.built[key] = self.ref.build_casadi_ocp(scn, *args)
            sol = self.ref.solve_casadi(scn, *args, built=self.built[key])
        return sol.status, sol.message, sol.t_e, sol.x, sol.u, sol.objective, sol.iterations, sol.solve_time_s

    def solve_many(self, scns, variant, on_result=None):
        out = []
        for s in scns:
            out.append(self.solve(s, variant))
            if on_result is not None:
                on_result(out[-1][0] == "converged")
        return out


class _JaxSingleBackend:
    """The compiled JAX solver, single problems, one per CPU core at a time (the CPU's fastest way: on two
    cores vmap gains no parallelism and a batch waits on its slowest problem;
    ``benchmarks/results/solver_vs_casadi.md``: a 64-mu batch at 1.1-1.6x IPOPT looped
    against ~4-5x for single solves)."""

    width = 1

    def __init__(self, cfg: SweepConfig):
        self.cfg = cfg

    def solve_many(self, scns, variant, on_result=None):
        import jax

        from jaxgrasp import planner

        from jaxgrasp.certificate import static_certificate

        opts = _opts(self.cfg, variant)
        out: list[Any] = [None] * len(scns)
        todo = []
        for i, scn in enumerate(scns):
            t0 = time.perf_counter()
            cert = static_certificate(scn, opts.eps)
            if cert.infeasible:  # no plan exists: nothing to compile or solve
                out[i] = ("infeasible", cert.reason, float("nan"), None, None, float("nan"), 0,
                          time.perf_counter() - t0)
                if on_result is not None:
                    on_result(False)
            else:
                todo.append(i)

        def row(j, sol, dt):
            st = sol.status_enum
            out[todo[j]] = (st.label, st.message, sol.t_e, sol.x, sol.u, sol.objective, int(sol.inner_iterations), dt)
            if on_result is not None:
                on_result(st.label == "converged")

        # one solve per core at a time (planner.solve_each)
        planner.solve_each([scns[i] for i in todo], opts, on_result=row)
        return out


class _JaxBackend:
    """The vmapped JAX solver, sharded over ``devices`` (default: every local device).

    Every call is padded to one fixed width (a multiple of the device count, at most
    ``chunk``), so a whole sweep — its grid and its minimal-mu search — runs on one
    compilation per problem shape.
    """

    def __init__(self, cfg: SweepConfig, chunk: int = 256, devices=None, n_points: int | None = None):
        import jax

        self.cfg = cfg
        self.devices = tuple(jax.devices() if devices is None else devices)
        nd = len(self.devices)
        want = max(1, min(chunk, n_points if n_points is not None else chunk))
        self.width = -(-want // nd) * nd            # want rounded up to a multiple of nd

    def solve_many(self, scns, variant, on_result=None):
        from jaxgrasp import planner

        opts = _opts(self.cfg, variant)
        out = []
        for i in range(0, len(scns), self.width):
            part = list(scns[i:i + self.width])
            n_real = len(part)
            part += [part[-1]] * (self.width - n_real)
            t0 = time.perf_counter()
            sols = planner.solve_ocp_many(part, opts, devices=self.devices)   # any mix of path shapes
            dt = (time.perf_counter() - t0) / n_real
            for one in sols[:n_real]:
                st = one.status_enum
                out.append((st.label, one.message, one.t_e, one.x, one.u, one.objective,
                            int(one.inner_iterations), dt))
                if on_result is not None:
                    on_result(st.label == "converged")
        return out


def execution_mode(cfg: SweepConfig, devices=None) -> str:
    """'single' or 'batch': the JAX back end's execution for this sweep on these devices."""
    if cfg.execution != "auto":
        return cfg.execution
    import jax

    devs = tuple(jax.devices() if devices is None else devices)
    return "single" if all(d.platform == "cpu" for d in devs) and len(devs) == 1 else "batch"


def _backend(cfg: SweepConfig, devices=None, n_points: int | None = None):
    if cfg.solver == "casadi":
        return _CasadiBackend(cfg)
    if execution_mode(cfg, devices) == "single":
        return _JaxSingleBackend(cfg)
    return _JaxBackend(cfg, devices=devices, n_points=n_points)


def min_feasible_mu(backend, scn: Scenario, variant: str, lo: float, hi: float, tol: float = 1e-3) -> float | None:
    """Smallest feasible mu between an infeasible ``lo`` and a feasible ``hi``, to ``tol``.

    Bisection for a one-at-a-time backend; a backend with a batch ``width`` k > 1 tests k
    evenly spaced values per round (k-section: the bracket shrinks k + 1 times per round).
    """
    k = max(1, int(getattr(backend, "width", 1)))

    def feasible(mus):
        res = backend.solve_many([scn.replace(mu=float(m)) for m in mus], variant)
        return [r[0] == "converged" for r in res]

    if not feasible([hi])[0]:
        return None
    if feasible([lo])[0]:
        return lo
    while hi - lo > tol:
        print(f"jaxgrasp.sweep: minimal mu of {scn.name} ({variant}) in [{lo:.4f}, {hi:.4f}]", file=sys.stderr,
              flush=True)
        mids = [lo + (hi - lo) * (i + 1) / (k + 1) for i in range(k)]
        ok = feasible(mids)
        first = next((i for i, f in enumerate(ok) if f), None)
        # feasibility is monotone in mu: the bracket is [last infeasible, first feasible]
        if first is None:
            lo = mids[-1]
        else:
            hi = mids[first]
            lo = mids[first - 1] if first > 0 else lo
    return hi


def _verify_converged(scns, results, opts) -> list:
    """Fine-grid Verification of every converged result (None for the others), vmapped."""
    from jaxgrasp.verify import verify_batch

    idx = [i for i, r in enumerate(results) if r[0] == "converged"]
    out: list = [None] * len(results)
    if not idx:
        return out
    vers = verify_batch([scns[i] for i in idx], opts, np.array([float(results[i][2]) for i in idx]),
                        np.stack([np.asarray(results[i][3]) for i in idx]),
                        np.stack([np.asarray(results[i][4]) for i in idx]),
                        np.array([float(results[i][5]) for i in idx]))
    for i, v in zip(idx, vers):
        out[i] = v
    return out


def load_bases(cfg: SweepConfig) -> dict[str, Scenario]:
    """The sweep's scenarios by name: ``cfg.paths`` (random or a folder) or ``cfg.scenarios``.
    Raises ScenarioError (file, key, value) or SweepError before anything is solved."""
    if cfg.paths is None:
        return {name: arms.resolve_ik(load_scenario(bundled_path(name))) for name in cfg.scenarios}
    kind, sep, k = cfg.paths.partition(":")
    if sep:
        from jaxgrasp.generate import random_scenarios

        scns = random_scenarios(int(k), cfg.seed)
    else:
        files = sorted(Path(cfg.paths).glob("*.toml"))
        if not files:
            raise SweepError(f"paths={cfg.paths}: no .toml scenario files in the folder")
        scns = [arms.resolve_ik(load_scenario(f)) for f in files]
    bases: dict[str, Scenario] = {}
    for scn in scns:
        name = scn.name if scn.name not in bases else Path(scn.source).stem
        bases[name] = scn if name == scn.name else dataclasses.replace(scn, name=name)
    return bases


def sweep(cfg: SweepConfig, progress: bool = True, devices=None, bases: dict[str, Scenario] | None = None
          ) -> dict[str, Any]:
    """Run the sweep; returns {"rows": [...], "min_mu": {...}, "out": folder}.

    ``devices``: the JAX devices a ``solver=jax`` sweep is sharded over (default: all local
    devices — the CPU here, every GPU of a GPU machine). ``bases``: the scenarios, when the
    caller has loaded them already (:func:`load_bases`). Each variant's points of every
    scenario go to the back end at once (one batch, or one chunked stream of batches).
    """
    check_output_folder(cfg)
    bases = load_bases(cfg) if bases is None else bases
    out = cfg.out or Path("runs") / datetime.datetime.now().strftime("sweep-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    points = cfg.points
    backend = _backend(cfg, devices=devices, n_points=len(points) * len(bases))
    prog = _Progress(len(points) * len(bases) * len(cfg.variants)) if progress else None
    rows, min_mu, min_mu_bound = [], {}, {}
    # on a spare thread while the first solve compiles the solver program: the convex
    # bound's minimal mu of every path and the fine-grid check's programs
    spare = ThreadPoolExecutor(1)
    bound_mu = {name: spare.submit(_bound_min_mu, base) for name, base in bases.items()} \
        if "mu" in cfg.values and len(cfg.values) == 1 else {}
    from jaxgrasp import verify

    for variant in cfg.variants:
        spare.submit(verify.warm_up, list(bases.values()), _opts(cfg, variant))
    for variant in cfg.variants:
        cases = []      # (base name, point, scenario or the ScenarioError of an invalid point)
        for name, base in bases.items():
            for pt in points:
                try:
                    cases.append((name, pt, apply_point(base, pt)))
                except ScenarioError as exc:
                    cases.append((name, pt, exc))
        ok_scns = [c[2] for c in cases if isinstance(c[2], Scenario)]
        step = prog.step if prog else None
        results = backend.solve_many(ok_scns, variant, on_result=step) if ok_scns else []
        checks = iter(_verify_converged(ok_scns, results, _opts(cfg, variant)))
        results = iter(results)
        for name, pt, s in cases:
            row = {"scenario": name, "variant": variant, "solver": cfg.solver, **pt}
            if not isinstance(s, Scenario):
                row.update(status="invalid", message=str(s))
            else:
                status, message, t_e, x, u, obj, iters, t_solve = next(results)
                ver = next(checks)
                row.update(status=status, message=message, iterations=iters, solve_time_s=t_solve)
                if ver is not None:
                    row.update(_record(ver))
                    if cfg.bound:
                        row.update(_bound_gap(s, variant, t_e, obj))
            rows.append(row)
            if prog and row["status"] == "invalid":
                prog.step(False)
        if "mu" in cfg.values and len(cfg.values) == 1:
            for name, base in bases.items():
                if name not in min_mu_bound:
                    min_mu_bound[name] = bound_mu[name].result()
                mine = [r for r in rows if r["scenario"] == name and r["variant"] == variant]
                feas = [r["mu"] for r in mine if r["status"] == "converged"]
                infeas = [r["mu"] for r in mine if r["status"] != "converged" and r["mu"] < min(feas, default=-1)]
                if feas and infeas:
                    # no plan exists below the bound's minimum: the bisection starts there
                    lo, hi = max(max(infeas), min_mu_bound[name] or 0.0), min(feas)
                    min_mu[f"{name}/{variant}"] = min_feasible_mu(backend, base, variant, min(lo, hi), hi)
                elif feas:
                    min_mu[f"{name}/{variant}"] = None
    spare.shutdown(wait=True)
    order = {name: i for i, name in enumerate(bases)}
    rows.sort(key=lambda r: order[r["scenario"]])      # by scenario, then variant (a stable sort)
    _write(out, cfg, rows, min_mu, min_mu_bound)
    return {"rows": rows, "min_mu": min_mu, "min_mu_bound": min_mu_bound, "out": out}


def _bound_gap(scn: Scenario, variant: str, t_e, objective) -> dict[str, float]:
    """The convex bound at a plan's point and the plan's relative gaps to it (``bound=yes``)."""
    from jaxgrasp import bound

    try:
        g = bound.gap_record(bound.bound(scn, variant), float(t_e), float(objective))
    except ValueError as exc:          # e.g. a pose the bound's grid cannot reach
        print(f"jaxgrasp.sweep: {scn.name}: no convex bound ({exc})", file=sys.stderr)
        return {"t_e_bound": math.nan, "objective_bound": math.nan, "gap_t_e": math.nan, "gap_objective": math.nan}
    return {"t_e_bound": g["t_e"], "objective_bound": g["objective"], "gap_t_e": g["gap_t_e"],
            "gap_objective": g["gap_objective"]}


def _bound_min_mu(base: Scenario) -> float | None:
    """The convex bound's minimal mu (:func:`jaxgrasp.bound.sweep_min_mu`): no plan exists
    below it at any speed, whatever range is swept; None when the bound cannot say."""
    from jaxgrasp import bound

    try:
        return bound.sweep_min_mu(base, tol=1e-4)["min_mu_bound"]
    except ValueError as exc:          # e.g. a pose the bound's grid cannot reach
        print(f"jaxgrasp.sweep: {base.name}: no convex bound on mu ({exc})", file=sys.stderr)
        return None


RESULT_FILES = ("results.json", "results.csv", "summary.md")


def check_output_folder(cfg: SweepConfig) -> None:
    """SweepError when ``cfg.out`` is a file, or a folder holding a sweep's results and
    ``cfg.overwrite`` is not set: a sweep never overwrites another one silently."""
    out = cfg.out
    if out is None or not out.exists():
        return
    if not out.is_dir():
        raise SweepError(f"--out {out}: exists and is not a folder")
    held = [f for f in RESULT_FILES if (out / f).exists()]
    if held and not cfg.overwrite:
        raise SweepError(f"--out {out}: holds another sweep's results ({', '.join(held)}); "
                         "choose another folder or pass --overwrite")


def _write(out: Path, cfg: SweepConfig, rows: list[dict], min_mu: dict, min_mu_bound: dict | None = None):
    min_mu_bound = min_mu_bound or {}
    keys = list(cfg.values)
    cols = ["scenario", "variant", *keys, "solver", "status"] + list(ROW_METRICS)
    extra = sorted({k for r in rows for k in r if k not in cols and k != "message"})
    cols += extra + ["message"]
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in cols})
    from jaxgrasp.provenance import provenance

    (out / "results.json").write_text(json.dumps({"config": {**dataclasses.asdict(cfg), "out": str(out)},
                                                  "jaxgrasp": provenance(),
                                                  "rows": rows, "min_mu": min_mu, "min_mu_bound": min_mu_bound},
                                                 indent=1, default=str))
    lines = [f"# Sweep over {', '.join(keys)}", "", f"solver {cfg.solver}, formulation {cfg.formulation}, N = {cfg.N}, "
             f"{'node-only' if cfg.node_only else '4 constraint points per interval'}", ""]
    for scn in dict.fromkeys(r["scenario"] for r in rows):
        for variant in cfg.variants:
            mine = [r for r in rows if r["scenario"] == scn and r["variant"] == variant]
            lines += [f"## {scn} ({variant})", ""]
            if min_mu_bound.get(scn) is not None:
                lines += [f"minimal mu of the convex bound (SOCP, any speed): {min_mu_bound[scn]:.4f} "
                          "(no plan exists below it)", ""]
            if f"{scn}/{variant}" in min_mu:
                m = min_mu[f"{scn}/{variant}"]
                lines += [f"minimal feasible mu of the plans (bisection to 1e-3): {m:.4f}" if m is not None
                          else "minimal feasible mu of the plans: not bracketed (every swept mu feasible)", ""]
            gap = ["t_e_bound", "gap_t_e", "objective_bound", "gap_objective"] if cfg.bound else []
            heads = ["t_e bound [s]", "t_e gap", "J bound", "J gap"] if cfg.bound else []
            lines.append("| " + " | ".join(keys + ["status", "t_e [s]", "f_p(0) [N]", "f_p,max [N]", "f_p,med [N]"]
                                           + heads) + " |")
            lines.append("|" + "---|" * (len(keys) + 5 + len(heads)))
            for r in mine:
                def f(k):
                    v = r.get(k)
                    if isinstance(v, (int, float)) and k.startswith("gap_"):
                        return f"{100 * v:+.2f} %"
                    return f"{v:.4g}" if isinstance(v, (int, float)) else "-"
                lines.append("| " + " | ".join([f(k) for k in keys] + [r["status"]] + [f(k) for k in ("t_e", "f_p0", "f_p_max", "f_p_mean")]
                                               + [f(k) for k in gap]) + " |")
            lines.append("")
    (out / "summary.md").write_text("\n".join(lines))
    _plots(out, cfg, rows, min_mu)


def _plots(out: Path, cfg: SweepConfig, rows: list[dict], min_mu: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for key in cfg.values:
        fig, ax = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
        for scn in dict.fromkeys(r["scenario"] for r in rows):
            for variant in cfg.variants:
                mine = [r for r in rows if r["scenario"] == scn and r["variant"] == variant]
                xs = np.array([r[key] for r in mine])
                ok = np.array([r["status"] == "converged" for r in mine])
                te = np.array([r.get("t_e", np.nan) if r["status"] == "converged" else np.nan for r in mine], float)
                fmax = np.array([r.get("f_p_max", np.nan) if r["status"] == "converged" else np.nan for r in mine], float)
                fmed = np.array([r.get("f_p_mean", np.nan) if r["status"] == "converged" else np.nan for r in mine], float)
                lab = f"{scn} {variant}"
                (l,) = ax[0].plot(xs, te, "o-", label=lab)
                if cfg.bound:
                    tb = np.array([r.get("t_e_bound", np.nan) for r in mine], float)
                    ax[0].plot(xs, tb, "--", color=l.get_color(), lw=1, label=f"{lab} convex bound")
                ax[0].plot(xs[~ok], np.full((~ok).sum(), np.nanmin(te) if np.any(ok) else 0.0), "x",
                           color=l.get_color())
                ax[1].plot(xs, fmax, "o-", color=l.get_color(), label=f"{lab} f_p,max")
                ax[1].plot(xs, fmed, "s--", color=l.get_color(), label=f"{lab} f_p,med")
                m = min_mu.get(f"{scn}/{variant}")
                if key == "mu" and m is not None:
                    for a in ax:
                        a.axvline(m, color=l.get_color(), ls=":", lw=1)
        ax[0].set(xlabel=key, ylabel="t_e [s]", title="final time (x: infeasible / failed; dotted: minimal mu"
                  + ("; dashed: the convex lower bound)" if cfg.bound else ")"))
        ax[1].set(xlabel=key, ylabel="N", title="internal force")
        ax[0].legend(fontsize=7)
        ax[1].legend(fontsize=6, ncol=2)
        fig.savefig(out / f"sweep_{key.replace('.', '_')}.png", dpi=110)
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__)
        return 0
    import logging

    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    try:
        cfg = parse_args(argv)
        check_output_folder(cfg)
        bases = load_bases(cfg)     # every scenario loads (and reaches its path) before any solve
    except (SweepError, ScenarioError) as exc:
        print(f"jaxgrasp.sweep: {exc}", file=sys.stderr)
        return 2
    from jaxgrasp.extras import MissingExtra

    try:
        res = sweep(cfg, bases=bases)
    except MissingExtra as exc:     # solver=casadi without the [reference] extra
        print(f"jaxgrasp.sweep: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:          # an output folder or file that cannot be written
        print(f"jaxgrasp.sweep: {exc.filename}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
    n_ok = sum(r["status"] == "converged" for r in res["rows"])
    print(f"{n_ok}/{len(res['rows'])} points converged; results in {res['out']}/")
    for name, m in res["min_mu_bound"].items():
        if m is not None:
            print(f"{name}: no plan exists below mu = {m:.4f} (convex bound)")
    for k, m in res["min_mu"].items():
        print(f"minimal feasible mu for {k}: {m:.4f}" if m is not None else f"{k}: every swept mu feasible")
    return 0


if __name__ == "__main__":
    sys.exit(main())
