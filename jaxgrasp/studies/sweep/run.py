"""Robustness sweeps: how the optimal plan changes with friction, mass, offsets, limits, paths.

    python -m jaxgrasp.sweep [KEY=VALUE ...] [--out DIR] [--overwrite | --resume]
        [--distributed | --coordinator HOST:PORT --num-processes P --process-id I]

A VALUE is a number (``mu=0.5``), a range ``lo:hi`` (21 points) or ``lo:hi:n``, or a list
``a,b,c``. Several ranged keys form their cartesian product. KEYs:

* numeric scenario fields by dotted name: mu, safety, mass, size.0-2, com_offset.0-1,
  pad_radius, pad_offset, qdot_max (all joints) or qdot_max.0-5, fp_min, fp_max,
  jerk_max.0-1, k1, k2;
* path control points: ``path.position.I.J`` and ``path.euler_xyz.I.J`` (control point I,
  coordinate J of r(s) or theta(s));
* ``scenario=`` bundled names (3D1,3D2,6D1,6D2; default all four) or TOML paths;
* ``paths=random:K`` (K random scenarios of the generator, :mod:`jaxgrasp.model.generate`, stream
  ``seed=S``, default 2026) or ``paths=FOLDER`` (every ``*.toml`` in it), instead of
  ``scenario=``; a sweep over many paths runs as one batch where it runs batches (paths of
  every shape share the solver program);
* solver options: ``variant=const|vary|both`` (default const), ``formulation=reduced|full``,
  ``N=100``, ``node_only=true|false``, ``solver=jax|casadi`` (default jax: the project's
  solver, one compiled program per problem shape, kept across processes by the compile
  cache; on a CPU the points are solved one after another, on a GPU as vmapped batches
  sharded over every device. ``casadi``: the CasADi + IPOPT reference, one NLP built per
  scenario and re-solved for every point), ``execution=auto|single|batch`` (JAX only:
  ``auto`` picks single solves on a CPU and batches on a GPU: there of up to 4,096 problems
  through a queue of half as many slots, with the cyclic reduction of unrolled blocks;
  on a CPU's batches one active-set pass per Newton step), ``solver_options=`` (JAX
  only: ``name=value,...`` of :class:`jaxgrasp.nlp.SolverConfig`, e.g.
  ``solver_options=model_passes=1``), ``bound=yes`` (also the convex
  lower bound at every converged point and the plan's gap to it, (t_e - t_bound) / t_bound
  and likewise for J: in the results, summary.md and, dashed, the t_e plot; one SOCP per
  point, so off by default), ``chunk=K`` (cases per chunk written as solved; default the
  batch width, else 64).

Examples::

    python -m jaxgrasp.sweep mu=0.4:0.6
    python -m jaxgrasp.sweep scenario=3D1,6D2 variant=both mu=0.1:0.6:11 mass=1.5,2.0,2.5
    python -m jaxgrasp.sweep scenario=my_path.toml com_offset.0=-0.03:0.03:7 --out runs/offset
    python -m jaxgrasp.sweep paths=random:64 seed=0 mu=0.5
    python -m jaxgrasp.sweep scenario=3D1 path.position.3.2=0.40:0.50:5
    python -m jaxgrasp.sweep scenario=3D1 mu=0.3:0.7:5 bound=yes

Outputs in ``--out`` (default ``runs/sweep-YYYYmmdd-HHMMSS``): results.csv and results.json
(one row per point: the swept keys, scenario, variant, solver, status, t_e, objective, f_p(0),
f_p,max, f_p,med, max speeds/accelerations, joint-speed ratio, fine-grid violations and the
certificate's margins over the whole motion, ``certified`` and ``cert_margin_<family>``;
results.json's ``solver``: the back end's settings in force; its ``timings``: the seconds of
the imports, the programs' load or compile, the certificates and bounds, the solves, the
fine-grid checks and the reports), summary.md (one row per point; over 50 points the quantiles
of t_e, f_p and the objective per path and variant, and the points that failed), and plots of
t_e, f_p,max and f_p,med against each swept key. When mu is swept, the convex bound
(:mod:`jaxgrasp.bound`) gives each scenario's minimal mu, below which no plan exists,
whatever range is swept; where the swept range brackets the plans' own
minimum, it is found by bisection on feasibility (to 1e-3, starting at the bound's value).
Both are reported in summary.md; the plans' minimum is marked on the plots.
Infeasible or non-converged points are recorded with their status; the sweep goes on.
Every scenario is loaded and checked before the first solve (exit 2 with the loader's
one-line error), and a DIR that holds another sweep's results is refused unless
``--overwrite`` is given.

Crash-safe: the rows are written as they are solved, ``chunks/NNNNNNNN.json`` of DIR (whole
or absent: a temporary file renamed; checksummed), beside ``manifest.json`` (the sweep's
definition and its hash) and ``processes/`` (each process's host, pid, devices, chunks and
timings); the result files are assembled from the chunks at the end.
``--resume`` continues a killed sweep in DIR: only the cases no whole chunk holds are
solved (a chunk cut short or damaged is solved again); a DIR of another sweep's definition is
refused, naming the difference.

Several processes (several GPUs, several hosts): ``--distributed`` starts JAX's distributed
runtime with the cluster it detects (SLURM, Open MPI), or ``--coordinator HOST:PORT
--num-processes P --process-id I`` gives it explicitly (process 0 on HOST). Each process runs
the same command with the same ``--out`` (a folder all of them reach) and solves its share of
the chunks on its own devices; process 0 writes the results, naming every process in
results.json's ``processes``. A process that dies ends the run; ``--resume`` then solves its
share again.
"""


from __future__ import annotations

import dataclasses
import datetime
import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from jaxgrasp.model import arms
from jaxgrasp.runtime.cluster import SINGLE, Cluster
from jaxgrasp.ocp.plan import Plan
from jaxgrasp.model.scenario import Scenario, ScenarioError, bundled_path, load_scenario
from jaxgrasp.studies.sweep.backends import execution_mode, make_backend, min_feasible_mu, sweep_options
from jaxgrasp.studies.sweep.report import RESULT_FILES, ROW_METRICS, check_output_folder, write_results
from jaxgrasp.studies.sweep import store
from jaxgrasp.studies.sweep.timings import SweepClock
from jaxgrasp.studies.sweep.grammar import (DEFAULT_POINTS, FIELD_SHAPES, OPTION_KEYS, PATH_FIELDS, SweepConfig, SweepError,
                                 apply_point, parse_args, parse_values, valid_keys)


class _Progress:
    """A bar over the sweep's points on stderr, with the count that did not converge; redrawn
    at most every ``interval`` seconds (a 4,096-point batch reports its points at once), and
    on a stream that is no terminal (a log) one line at most every ``log_interval``."""

    def __init__(self, total: int, stream=sys.stderr, interval: float = 0.25, log_interval: float = 10.0,
                 clock=time.perf_counter):
        self.total, self.done, self.bad, self.stream, self.clock = total, 0, 0, stream, clock
        self.t0 = self.last = clock()
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.interval = interval if self.tty else log_interval
        self.drawn = 0

    def step(self, ok: bool):
        self.done += 1
        self.bad += 0 if ok else 1
        now = self.clock()
        if self.done < self.total and now - self.last < self.interval:
            return
        self.last = now
        rate = self.done / max(now - self.t0, 1e-9)
        width = 30
        fill = int(width * self.done / self.total)
        bar = (f"[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} points, "
               f"{self.bad} infeasible/failed, {rate:.2f} solves/s")
        self.stream.write(("\r" + bar if self.tty else bar + "\n") + ("\n" if self.tty and self.done == self.total else ""))
        self.stream.flush()
        self.drawn += 1


def _record(plan: Plan) -> dict[str, Any]:
    """A row's metrics, fine-grid violations and certificate from a checked plan: ``certified``
    and ``cert_margin_<family>``, what the certified bound leaves to each family's limit over
    the whole motion (negative: the certified violation; N, or a fraction of qdot_max)."""
    out = {k: plan.metrics[k] for k in ROW_METRICS}
    out.update({f"viol_{k}": v for k, v in plan.violations.items()})
    cert = (plan.details or {}).get("certificate")
    if isinstance(cert, dict) and cert.get("kind") == "feasibility":
        out["certified"] = bool(cert["certified"])
        out.update({f"cert_margin_{k}": f["margin"] for k, f in cert["families"].items()})
    return out


def _verify_converged(scns, results: list[Plan], opts, certify: bool = True) -> list:
    """Fine-grid Verification of every converged plan (None for the others), vmapped, with
    its certificate (``certify``)."""
    from jaxgrasp.ocp.verify import verify_batch

    idx = [i for i, r in enumerate(results) if r.converged]
    out: list = [None] * len(results)
    if not idx:
        return out
    vers = verify_batch([scns[i] for i in idx], opts, np.array([float(results[i].t_e) for i in idx]),
                        np.stack([np.asarray(results[i].x) for i in idx]),
                        np.stack([np.asarray(results[i].u) for i in idx]),
                        np.array([float(results[i].objective) for i in idx]), certify=certify)
    for i, v in zip(idx, vers):
        out[i] = v
    return out


_LOADED = {"s": 0.0}
"""The seconds of the last :func:`load_bases` (a caller's, before :func:`sweep`: its timings)."""


def load_bases(cfg: SweepConfig) -> dict[str, Scenario]:
    """The sweep's scenarios by name: ``cfg.paths`` (random or a folder) or ``cfg.scenarios``.
    Raises ScenarioError (file, key, value) or SweepError before anything is solved."""
    t0 = time.perf_counter()
    try:
        return _load_bases(cfg)
    finally:
        _LOADED["s"] = time.perf_counter() - t0


def _load_bases(cfg: SweepConfig) -> dict[str, Scenario]:
    if cfg.paths is None:
        return {name: arms.resolve_ik(load_scenario(bundled_path(name))) for name in cfg.scenarios}
    kind, sep, k = cfg.paths.partition(":")
    if sep:
        from jaxgrasp.model.generate import random_scenarios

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


CHUNK_CASES = 64
"""Cases per chunk of a back end that solves one problem at a time (CasADi, single JAX solves):
a killed sweep loses at most this many solves per process; a batch back end's chunk is its
call width."""


def sweep(cfg: SweepConfig, progress: bool = True, devices=None, bases: dict[str, Scenario] | None = None,
          cluster: Cluster = SINGLE) -> dict[str, Any]:
    """Run the sweep; returns {"rows": [...], "min_mu": {...}, "out": folder, "timings": {...}}.

    ``devices``: the JAX devices a ``solver=jax`` sweep is sharded over (default: this
    process's devices: the CPU here, every GPU of a GPU machine). ``bases``: the scenarios, when the
    caller has loaded them already (:func:`load_bases`). The cases go to the back end in chunks
    (one batch each, or one chunked stream of batches), each written to ``out/chunks`` as it is
    solved (:mod:`jaxgrasp.studies.sweep.store`); ``cfg.resume`` solves only the cases missing there.
    ``cluster``: this process's place among several (:func:`jaxgrasp.runtime.cluster.initialize`):
    each solves its share of the chunks; process 0 then gathers the rows and writes the results
    (the other processes return no rows).
    """
    clock = SweepClock(loaded_before_s=_LOADED["s"] if bases is not None else 0.0)
    if cluster.num_processes > 1 and cfg.out is None:
        raise SweepError("several processes: give the folder they share (--out DIR)")
    if bases is None:
        with clock.span("load_scenarios_s"):
            bases = load_bases(cfg)
    out = cfg.out or Path("runs") / datetime.datetime.now().strftime("sweep-%Y%m%d-%H%M%S")
    if cfg.solver == "jax" and devices is None:
        import jax

        devices = jax.local_devices()
    manifest, todo = _share_work(out, cfg, bases, cluster)
    backend = make_backend(cfg, devices=devices, n_points=len(cfg.points) * len(bases))
    size = cfg.chunk or (backend.width if getattr(backend, "width", 1) > 1 else CHUNK_CASES)
    cases = store.case_order(cfg, bases)
    mine = _my_chunks(todo, cases, size, cluster)
    mu_only = "mu" in cfg.values and len(cfg.values) == 1
    # on a spare thread while the first solve compiles the solver program: the convex
    # bound's minimal mu of every path and the fine-grid check's programs
    spare = ThreadPoolExecutor(1)
    bound_mu = {name: spare.submit(_timed, clock, "certificates_bounds_s", _bound_min_mu, base)
                for name, base in bases.items()} if mu_only and cluster.lead else {}
    from jaxgrasp.ocp import verify

    for variant in dict.fromkeys(cases[c[0]][0] for c in mine):
        spare.submit(_timed, clock, "fine_grid_check_s", verify.warm_up, list(bases.values()),
                     sweep_options(cfg, variant))
    try:
        _solve_share(out, cfg, backend, bases, manifest, [[(i, *cases[i]) for i in c] for c in mine], cluster,
                     clock, len(todo), progress)
    except BaseException as exc:
        cluster.arrive("solved", error=f"{type(exc).__name__}: {exc}")
        raise
    cluster.arrive("solved")
    res: dict[str, Any] = {"rows": [], "min_mu": {}, "min_mu_bound": {}, "out": out}
    if cluster.lead:
        try:
            failed = cluster.wait_all("solved")
            if failed:
                raise SweepError("; ".join(f"process {i} failed ({' '.join(e.split())[:300]})" for i, e in failed.items())
                                 + f": the chunks written are kept in {out}, run it again with --resume")
            res.update(_gather(out, cfg, backend, bases, manifest, bound_mu, clock))
        except BaseException as exc:
            cluster.send("gathered", {"error": str(exc)})
            raise
        cluster.send("gathered", {})
    else:
        msg = cluster.receive("gathered")
        if "error" in msg:
            raise SweepError(f"process 0: {msg['error']}")
    spare.shutdown(wait=True)
    return {**res, "timings": clock.record()}


def _share_work(out: Path, cfg: SweepConfig, bases: dict[str, Scenario], cluster: Cluster) -> tuple[dict, list[int]]:
    """(manifest, the case indices still to solve): the lead process prepares the folder
    (:func:`store.prepare`) and finds what is missing, then tells the others."""
    if not cluster.lead:
        msg = cluster.receive("work")
        if "error" in msg:
            raise SweepError(f"process 0: {msg['error']}")
        if msg["manifest"]["hash"] != store.definition_hash(cfg, bases):
            raise SweepError(f"process {cluster.process_id}: its sweep is not process 0's (the same arguments "
                             "and scenario files on every process)")
        return msg["manifest"], store.from_ranges(msg["todo"])
    try:
        check_output_folder(cfg)
        out.mkdir(parents=True, exist_ok=True)
        manifest = store.prepare(out, cfg, bases)
        todo = store.missing(out, manifest)
    except (SweepError, OSError) as exc:
        cluster.send("work", {"error": str(exc)})
        raise
    cluster.send("work", {"manifest": manifest, "todo": store.as_ranges(todo)})
    if len(todo) < manifest["cases"]:
        print(f"jaxgrasp.studies.sweep: {out}: {manifest['cases'] - len(todo)} of {manifest['cases']} cases done "
              f"already; solving the other {len(todo)}", file=sys.stderr)
    return manifest, todo


def _my_chunks(todo: list[int], cases: list[tuple[str, str, int]], size: int, cluster: Cluster) -> list[list[int]]:
    """This process's chunks of the cases to solve: each variant's cases cut into chunks of
    ``size`` (smaller where the processes would otherwise go without), dealt round the processes."""
    groups: dict[str, list[int]] = {}
    for i in todo:
        groups.setdefault(cases[i][0], []).append(i)
    chunks = []
    for idx in groups.values():
        k = max(1, min(size, -(-len(idx) // cluster.num_processes)))
        chunks += [idx[j:j + k] for j in range(0, len(idx), k)]
    return chunks[cluster.process_id::cluster.num_processes]


def _solve_share(out: Path, cfg: SweepConfig, backend, bases, manifest: dict, chunks: list[list[tuple]],
                 cluster: Cluster, clock: SweepClock, n_todo: int, progress: bool) -> None:
    """Solve this process's chunks, each written to the folder as soon as it is solved, and
    this process's record (host, devices, chunks, timings) beside them."""
    from jaxgrasp.runtime.provenance import provenance

    started = datetime.datetime.now(datetime.UTC)
    me = cluster.describe()
    name = f"{started:%Y%m%dT%H%M%S%f}-p{cluster.process_id:04d}-{me['pid']}"
    record = {"record": name, **me, "started": started.isoformat(), "jaxgrasp": provenance(), "solver": backend.describe(),
              "cases_to_solve": n_todo, "chunks": [], "status": "running"}
    store.write_process(out, name, record)
    prog = _Progress(sum(len(c) for c in chunks)) if progress and chunks else None
    for chunk in chunks:
        rows = _solve_cases(cfg, backend, bases, [c[1:] for c in chunk], prog, clock)
        path = store.write_chunk(out, manifest, [c[0] for c in chunk], rows,
                                 {"process": name, "process_id": cluster.process_id})
        record["chunks"].append(path.name)
        store.write_process(out, name, record)      # a killed process's record names its chunks too
    record.update(status="done", finished=datetime.datetime.now(datetime.UTC).isoformat(),
                  timings=clock.record())
    store.write_process(out, name, record)


def _gather(out: Path, cfg: SweepConfig, backend, bases, manifest: dict, bound_mu: dict, clock: SweepClock) -> dict:
    """The lead's part once every process is done: the rows of every chunk in results order,
    the minimal-mu search and the result files."""
    rows, n = store.read_rows(out, manifest, store.row_order(cfg, bases))
    if len(rows) != n:
        raise SweepError(f"{out}: {n - len(rows)} of {n} cases missing after every process finished "
                         "(run it again with --resume)")
    min_mu, min_mu_bound = {}, {}
    if bound_mu:
        for variant in cfg.variants:
            for name, base in bases.items():
                if name not in min_mu_bound:
                    min_mu_bound[name] = bound_mu[name].result()
                with clock.span("min_mu_search_s"):
                    _min_mu(backend, name, base, variant, rows, min_mu, min_mu_bound[name])
    clock.add("certificates_bounds_s", getattr(backend, "certificates_s", 0.0))

    def timings(reports_s):
        clock.add("reports_s", reports_s)
        return clock.record()

    write_results(out, cfg, rows, min_mu, min_mu_bound, backend.describe(), timings=timings,
                  processes=store.processes(out))
    return {"rows": rows, "min_mu": min_mu, "min_mu_bound": min_mu_bound}


def _timed(clock: SweepClock, key: str, fn, *args):
    """``fn(*args)``, its wall seconds added to the clock's ``key`` (a spare thread's work)."""
    with clock.span(key):
        return fn(*args)


def _solve_cases(cfg: SweepConfig, backend, bases: dict[str, Scenario], cases: list[tuple[str, str, int]], prog,
                 clock: SweepClock) -> list[dict]:
    """The rows of one chunk's cases (variant, scenario name, point index; one variant):
    solved, then checked on the fine grid."""
    variant = cases[0][0]
    points = cfg.points
    built = []      # (base name, point, scenario or the ScenarioError of an invalid point)
    for _, name, p in cases:
        try:
            built.append((name, points[p], apply_point(bases[name], points[p])))
        except ScenarioError as exc:
            built.append((name, points[p], exc))
    ok_scns = [c[2] for c in built if isinstance(c[2], Scenario)]
    step = prog.step if prog else None
    with clock.span("solve_s"):
        results = backend.solve_many(ok_scns, variant, on_result=step) if ok_scns else []
    with clock.span("fine_grid_check_s"):
        checks = iter(_verify_converged(ok_scns, results, sweep_options(cfg, variant), cfg.certify))
    results = iter(results)
    rows = []
    for name, pt, s in built:
        row = {"scenario": name, "variant": variant, "solver": cfg.solver, **pt}
        if not isinstance(s, Scenario):
            row.update(status="invalid", message=str(s))
        else:
            plan, ver = next(results), next(checks)
            if ver is not None:
                plan = plan.with_verification(ver)
            row.update(status=plan.status, message=plan.message, iterations=plan.iterations,
                       solve_time_s=plan.solve_time_s)
            if plan.metrics is not None:
                row.update(_record(plan))
                if cfg.bound:
                    with clock.span("certificates_bounds_s"):
                        row.update(_bound_gap(s, variant, plan.t_e, plan.objective))
        rows.append(row)
        if prog and row["status"] == "invalid":
            prog.step(False)
    return rows


def _min_mu(backend, name: str, base: Scenario, variant: str, rows: list[dict], min_mu: dict,
            bound_mu: float | None) -> None:
    """The plans' minimal mu of one path and variant into ``min_mu``, where the grid brackets it."""
    mine = [r for r in rows if r["scenario"] == name and r["variant"] == variant]
    feas = [r["mu"] for r in mine if r["status"] == "converged"]
    infeas = [r["mu"] for r in mine if r["status"] != "converged" and r["mu"] < min(feas, default=-1)]
    if feas and infeas:
        # no plan exists below the bound's minimum: the bisection starts there
        lo, hi = max(max(infeas), bound_mu or 0.0), min(feas)
        min_mu[f"{name}/{variant}"] = min_feasible_mu(backend, base, variant, min(lo, hi), hi)
    elif feas:
        min_mu[f"{name}/{variant}"] = None


def _bound_gap(scn: Scenario, variant: str, t_e, objective) -> dict[str, float]:
    """The convex bound at a plan's point and the plan's relative gaps to it (``bound=yes``)."""
    from jaxgrasp import bound

    try:
        g = bound.gap_record(bound.bound(scn, variant), float(t_e), float(objective))
    except ValueError as exc:          # e.g. a pose the bound's grid cannot reach
        print(f"jaxgrasp.studies.sweep.run: {scn.name}: no convex bound ({exc})", file=sys.stderr)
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
        print(f"jaxgrasp.studies.sweep.run: {base.name}: no convex bound on mu ({exc})", file=sys.stderr)
        return None




__all__ = ["DEFAULT_POINTS", "FIELD_SHAPES", "OPTION_KEYS", "PATH_FIELDS", "RESULT_FILES", "ROW_METRICS",
           "SweepConfig", "SweepError", "apply_point", "check_output_folder", "execution_mode", "load_bases",
           "min_feasible_mu", "parse_args", "parse_values", "sweep", "valid_keys"]
