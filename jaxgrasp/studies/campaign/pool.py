"""The campaign's process pool: one worker per usable core for the rollouts and the IPOPT
re-solves, fed the longest job first, and the wall-time record of the campaign's phases.

While the main process plans and draws, one core stays its own (the pool runs one job fewer),
so the JAX plans keep their pace; then every core takes jobs (``benchmarks/end_to_end.py``
reads the phases). Priorities (``nice``) would do the same on a quiet machine, but on a shared
one they starve the workers behind everyone else's processes.
"""

from __future__ import annotations

import concurrent.futures as cf
import heapq
import itertools
import multiprocessing
import os
import time
from typing import Any, Callable

def usable_cores() -> int:
    """The cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def init_worker() -> None:
    """A worker's start: XLA's Eigen kernels on one thread (one worker per core), and the
    imports the jobs need, so the first job does not pay for them."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " --xla_cpu_multi_thread_eigen=false").strip()
    import jaxgrasp.ocp.plan  # noqa: F401
    try:
        import jaxgrasp.sim  # noqa: F401
    except ImportError:         # no [sim] extra: the rollouts report the error themselves
        pass


def timed(fn: Callable[..., dict[str, Any]], *args) -> dict[str, Any]:
    """``fn(*args)`` with its start and end (epoch seconds), wall and CPU seconds added; an
    exception comes back as ``{"error": ...}`` (one failed job is reported, not fatal)."""
    t0, w0, c0 = time.time(), time.perf_counter(), time.process_time()
    try:
        out = fn(*args)
    except Exception as exc:  # noqa: BLE001
        out = {"error": f"{type(exc).__name__}: {exc}"}
    out.update(start=t0, end=time.time(), wall_s=time.perf_counter() - w0, cpu_s=time.process_time() - c0)
    return out


class JobPool:
    """At most one job per worker in flight, ``reserve`` fewer until :meth:`release` (the main
    process's core); the waiting job of the highest priority goes next (a job started late on
    its own core ends the campaign late: the longest go first)."""

    def __init__(self, workers: int, reserve: int = 1):
        self.workers = workers
        self.limit = max(1, workers - reserve)
        self.pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                           initializer=init_worker)
        self.waiting: list[tuple[float, int, Any, Callable, tuple]] = []
        self.running: dict[cf.Future, Any] = {}
        self.order = itertools.count()

    def add(self, key, priority: float, fn: Callable, *args) -> None:
        heapq.heappush(self.waiting, (-priority, next(self.order), key, fn, args))
        self._fill()

    def release(self) -> None:
        """Every worker takes jobs from now on (the main process has no more work of its own)."""
        self.limit = self.workers
        self._fill()

    def _fill(self) -> None:
        while self.waiting and len(self.running) < self.limit:
            _, _, key, fn, args = heapq.heappop(self.waiting)
            self.running[self.pool.submit(timed, fn, *args)] = key

    @property
    def busy(self) -> bool:
        return bool(self.waiting or self.running)

    def finished(self, wait: bool = False) -> list[tuple[Any, dict[str, Any]]]:
        """The (key, result) of the jobs done (if ``wait``, after at least one is)."""
        if wait and self.running:
            cf.wait(list(self.running), return_when=cf.FIRST_COMPLETED)
        done = [f for f in self.running if f.done()]
        out = []
        for f in done:
            key = self.running.pop(f)
            try:
                out.append((key, f.result()))
            except Exception as exc:  # noqa: BLE001 -- e.g. a worker that died
                out.append((key, {"error": f"{type(exc).__name__}: {exc}"}))
        self._fill()
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class Phases:
    """The campaign's phases as wall-clock spans from its start: the main process's own
    (planning, figures, report) and the pool's (cross-check, rollouts: first job's start to
    last job's end, with the jobs' summed wall and CPU seconds)."""

    def __init__(self):
        self.t0 = time.time()
        self.spans: dict[str, dict[str, Any]] = {}

    def begin(self, name: str) -> None:
        self.spans[name] = {"start_s": time.time() - self.t0}

    def end(self, name: str) -> None:
        s = self.spans[name]
        s["end_s"] = time.time() - self.t0
        s["wall_s"] = s["end_s"] - s["start_s"]

    def job(self, name: str, res: dict[str, Any]) -> None:
        """Count one pool job's result (its ``start``/``end`` epoch seconds) into ``name``."""
        s = self.spans.setdefault(name, {"jobs": 0, "job_wall_s": 0.0, "job_cpu_s": 0.0})
        start, end = res.get("start", self.t0) - self.t0, res.get("end", self.t0) - self.t0
        s["start_s"] = min(s.get("start_s", start), start)
        s["end_s"] = max(s.get("end_s", end), end)
        s["wall_s"] = s["end_s"] - s["start_s"]
        s["jobs"] += 1
        s["job_wall_s"] += float(res.get("wall_s", 0.0))
        s["job_cpu_s"] += float(res.get("cpu_s", 0.0))

    def add(self, name: str, key: str, seconds: float) -> None:
        """Add ``seconds`` to the ``key`` total of phase ``name`` (e.g. the main process's share)."""
        s = self.spans.setdefault(name, {"jobs": 0, "job_wall_s": 0.0, "job_cpu_s": 0.0})
        s[key] = s.get(key, 0.0) + seconds

    def record(self) -> dict[str, dict[str, Any]]:
        return {k: dict(v) for k, v in self.spans.items()}


__all__ = ["JobPool", "Phases", "init_worker", "timed", "usable_cores"]
