"""Where a sweep's wall time goes: the ``timings`` record of results.json (import, program
load/compile, certificates and bounds, solve, fine-grid check, reports; seconds, wall), read by
``benchmarks/end_to_end.py``.
"""

from __future__ import annotations

import os
import threading
import time
from contextlib import contextmanager

TIMING_KEYS = ("import_s", "load_scenarios_s", "programs_s", "certificates_bounds_s", "solve_s",
               "min_mu_search_s", "fine_grid_check_s", "reports_s", "sweep_s", "process_s")
"""The keys of results.json's ``timings``: seconds from the process's start to the sweep's
(imports; the scenarios' loading apart), JAX's program tracing, lowering and compiling or
loading from the compile cache (summed over threads, inside the solves and checks), the static
certificates and convex bounds (their own seconds, partly on a spare thread), the grid's solves,
the minimal-mu bisection, the fine-grid checks, the output files and plots, the sweep's call
and the process so far."""

_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")
_compile = {"s": 0.0}
_lock = threading.Lock()
_listening = {"on": False}


def _on_duration(event: str, duration: float, **_kw) -> None:
    if event in _COMPILE_EVENTS:
        with _lock:
            _compile["s"] += float(duration)


def compile_seconds() -> float:
    """JAX's program tracing, lowering and compile (or cache load) seconds in this process
    since the first call (the listener is registered then)."""
    if not _listening["on"]:
        import jax

        jax.monitoring.register_event_duration_secs_listener(_on_duration)
        _listening["on"] = True
    return _compile["s"]


def process_age() -> float | None:
    """Seconds since this process started (Linux ``/proc``; None elsewhere)."""
    try:
        with open("/proc/self/stat") as fh:
            start_ticks = float(fh.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as fh:
            uptime = float(fh.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return None


class SweepClock:
    """The sweep's timings: ``with clock.span(key):`` adds the block's wall seconds to ``key``
    (thread-safe: the bounds run on a spare thread); :meth:`record` is results.json's dict."""

    def __init__(self, loaded_before_s: float | None = None):
        age = process_age()
        self.t0 = time.perf_counter()
        self.age0 = age
        self.compile0 = compile_seconds()
        self.s = {k: 0.0 for k in TIMING_KEYS}
        self.s["load_scenarios_s"] = loaded_before_s or 0.0
        self.s["import_s"] = None if age is None else max(0.0, age - (loaded_before_s or 0.0))

    @contextmanager
    def span(self, key: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(key, time.perf_counter() - t0)

    def add(self, key: str, seconds: float) -> None:
        with _lock:
            self.s[key] = (self.s.get(key) or 0.0) + seconds

    def record(self) -> dict[str, float | None]:
        out = dict(self.s)
        out["programs_s"] = compile_seconds() - self.compile0
        out["sweep_s"] = time.perf_counter() - self.t0
        out["process_s"] = None if self.age0 is None else self.age0 + out["sweep_s"]
        return out


__all__ = ["TIMING_KEYS", "SweepClock", "compile_seconds", "process_age"]
