"""What this process compiled, counted from JAX's monitoring events: a warm process should
compile nothing (``tests/test_startup.py``; the warm solve of ``benchmarks/end_to_end.py``).

``JAXGRASP_COMPILE_STATS=FILE`` (read when ``jaxgrasp`` is imported, before its first
compilation) writes, at the process's exit, a JSON object to FILE:

* ``compiled``: the names of the programs XLA compiled (persistent-cache misses, and every
  compilation when the cache is off), in order;
* ``cache_hits``: executables loaded from the persistent compilation cache;
* ``traced``: jaxprs traced (jitted functions and eager operations alike);
* ``exported``, ``loaded``: jaxgrasp's programs traced and stored, or taken from the store
  of exported programs (:data:`jaxgrasp.runtime.programs.STATS`); ``programs``: their
  names, each with "exported" or "loaded", in order; ``recalled``: results taken from the
  store of records (:func:`jaxgrasp.runtime.records.recall`).
"""

from __future__ import annotations

import atexit
import json
import os
import threading

ENV = "JAXGRASP_COMPILE_STATS"

# JAX's event names (jax._src.dispatch and jax._src.compiler): every XLA compilation request
# reports a backend-compile duration when it ends, a persistent-cache hit an event just
# before, on the same thread
_BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"
_TRACE = "/jax/core/compile/jaxpr_trace_duration"
_CACHE_HIT = "/jax/compilation_cache/cache_hits"

COUNTS: dict = {"compiled": [], "cache_hits": 0, "traced": 0}
"""This process's counts (filled once :func:`install` ran)."""

_STATE = threading.local()
_LOCK = threading.Lock()
_INSTALLED = False


def _on_event(event: str, **kwargs) -> None:
    if event == _CACHE_HIT:
        _STATE.hit = True
        with _LOCK:
            COUNTS["cache_hits"] += 1


def _on_duration(event: str, duration: float, **kwargs) -> None:
    if event == _TRACE:
        with _LOCK:
            COUNTS["traced"] += 1
    elif event == _BACKEND_COMPILE:
        if getattr(_STATE, "hit", False):
            _STATE.hit = False
            return
        with _LOCK:
            COUNTS["compiled"].append(str(kwargs.get("fun_name", "?")))


def install() -> None:
    """Start counting (once per process; before the first compilation to count them all)."""
    global _INSTALLED
    if _INSTALLED:
        return
    from jax._src import monitoring

    monitoring.register_event_listener(_on_event)
    monitoring.register_event_duration_secs_listener(_on_duration)
    _INSTALLED = True


def report() -> dict:
    """The counts so far, with the store's (a JSON-ready copy)."""
    from jaxgrasp.runtime import programs

    with _LOCK:
        out = {"compiled": list(COUNTS["compiled"]), "cache_hits": COUNTS["cache_hits"],
               "traced": COUNTS["traced"]}
    out.update(exported=programs.STATS["exported"], loaded=programs.STATS["loaded"],
               recalled=programs.STATS["recalled"], programs=[list(h) for h in programs.HISTORY])
    return out


def install_from_environment() -> None:
    """:func:`install`, and write :func:`report` at exit, when ``$JAXGRASP_COMPILE_STATS`` names a file."""
    path = os.environ.get(ENV)
    if not path:
        return
    install()

    def write() -> None:
        try:
            with open(path, "w") as fh:
                json.dump(report(), fh)
        except OSError:
            pass

    atexit.register(write)
