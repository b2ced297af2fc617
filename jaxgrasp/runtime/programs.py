"""Compiled programs that outlive the process: a compile cache and a store of exported programs.

A JAX plan costs a trace, a lowering and an XLA compilation of the solver program before
its first solve; each is paid again in every new process. Two stores remove them:

* JAX's persistent compilation cache keeps the XLA executables (``<cache>/xla``), so a
  second process skips the XLA compilation;
* :func:`exported` keeps the traced and lowered program itself (``jax.export``, in
  ``<cache>/programs``), so a second process skips the trace and the lowering too, and
  loads the executable from the compilation cache.

The cache folder is ``$JAXGRASP_CACHE_DIR`` when set (an empty value disables both
stores), else ``$XDG_CACHE_HOME/jaxgrasp`` (default ``~/.cache/jaxgrasp``). A program is
keyed by the source of this package, the JAX version and platform, the static options and
the argument structure and shapes: editing the code or changing an option makes a new
entry, and a stale one is never used. ``benchmarks/end_to_end.py`` measures cold and warm
processes.
"""

from __future__ import annotations

import gc
import hashlib
import os
import pickle
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any, Callable

import jax

CACHE_ENV = "JAXGRASP_CACHE_DIR"


def cache_dir() -> Path | None:
    """The cache folder, or None when the cache is disabled (``JAXGRASP_CACHE_DIR=""``)."""
    value = os.environ.get(CACHE_ENV)
    if value is None:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        return Path(base) / "jaxgrasp"
    if not value.strip():
        return None
    return Path(value).expanduser()


_ENABLED: Path | None = None
_LOCK = threading.Lock()


def enable_persistent_cache() -> Path | None:
    """Point JAX's persistent compilation cache at ``<cache>/xla`` (once per process).

    A cache folder the user configured for JAX itself (``JAX_COMPILATION_CACHE_DIR`` or
    ``jax.config``) is left as it is. Returns the folder in use, or None when disabled.
    """
    global _ENABLED
    with _LOCK:
        if _ENABLED is not None:
            return _ENABLED
        root = cache_dir()
        if root is None:
            return None
        configured = jax.config.jax_compilation_cache_dir
        if configured:
            _ENABLED = Path(configured)
            return _ENABLED
        xla = root / "xla"
        try:
            xla.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # a read-only home: plan without a cache, say so once
            print(f"jaxgrasp: compile cache disabled ({xla}: {exc.strerror})", file=sys.stderr)
            return None
        jax.config.update("jax_compilation_cache_dir", str(xla))
        # the model's small eager programs (IK grids, scales) are hundreds of ~50 ms
        # compilations per process: cache them all
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        _ENABLED = xla
        return xla


_HELD: list[dict] = []


def holds(table: dict) -> dict:
    """``table`` (a module's store of compiled executables), emptied by :func:`release_compiled`."""
    _HELD.append(table)
    return table


def release_compiled() -> None:
    """Drop every compiled program this process holds: JAX's caches and jaxgrasp's own tables.

    Each XLA CPU executable keeps ~3 memory mappings; a process that has compiled ~20,000
    programs (eager operations included) reaches Linux's default ``vm.max_map_count``
    (65,530), after which LLVM fails with "Cannot allocate memory" and the process dies (the
    test suite's long-lived workers did; ``tests/conftest.py`` calls this after each test
    file). A later call compiles again, or loads the executable from the persistent cache.
    """
    for table in _HELD:
        table.clear()
    jax.clear_caches()
    gc.collect()


# ---------------------------------------------------------------------------------------
# Exported programs
# ---------------------------------------------------------------------------------------

_SOURCE_HASH: str | None = None


def source_hash() -> str:
    """Hash of this package's Python sources (a code change invalidates every program)."""
    global _SOURCE_HASH
    if _SOURCE_HASH is None:
        h = hashlib.sha256()
        root = Path(__file__).resolve().parent.parent
        for f in sorted(root.rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
        _SOURCE_HASH = h.hexdigest()
    return _SOURCE_HASH


_REGISTERED: set[type] = set()
_REGISTER_LOCK = threading.Lock()


def register_pytree_types(*types: type) -> None:
    """Make dataclass pytree node types serialisable in exported programs (aux data pickled)."""
    with _REGISTER_LOCK:  # threads of batch.solve_each register at once
        for cls in types:
            if cls in _REGISTERED:
                continue
            jax.export.register_pytree_node_serialization(
                cls, serialized_name=f"{cls.__module__}.{cls.__qualname__}",
                serialize_auxdata=pickle.dumps, deserialize_auxdata=pickle.loads)
            _REGISTERED.add(cls)


def _program_key(name: str, static: Any, args: tuple) -> str:
    leaves, tree = jax.tree_util.tree_flatten(args)
    spec = [(tuple(jax.numpy.shape(a)), str(jax.numpy.result_type(a))) for a in leaves]
    import jaxlib

    text = repr((name, source_hash(), jax.__version__, jaxlib.__version__, jax.default_backend(),
                 jax.config.jax_enable_x64, repr(static), str(tree), spec))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


_LOADED: dict[str, Callable] = {}
STATS = {"loaded": 0, "exported": 0}
"""Programs this process took from the store ("loaded") or traced and stored ("exported")."""
HISTORY: list[tuple[str, str]] = []
"""(program name, "loaded" or "exported") of each of them, in order."""


def exported(name: str, fn: Callable, static: Any, args: tuple, announce: Callable[[], None] | None = None
             ) -> tuple[Callable, bool]:
    """A jitted callable for ``fn(*args)`` through the store of exported programs.

    ``fn`` is a jitted function, ``static`` everything besides the argument shapes that
    selects its program (options, solver statics). Returns (callable, found): ``found`` is
    True when the program came from the store (no trace, no lowering). ``announce`` is
    called before a program is traced (to tell the user a compilation is coming).
    """
    key = _program_key(name, static, args)
    if key in _LOADED:
        return _LOADED[key], True
    root = cache_dir()
    path = None if root is None else root / "programs" / f"{name}-{key}.jaxexport"
    exp = None
    found = False
    if path is not None and path.is_file():
        try:
            exp = jax.export.deserialize(bytearray(path.read_bytes()))
            found = True
        except Exception:  # a truncated or foreign file: export again over it
            exp = None
    if exp is None:
        if announce is not None:
            announce()
        exp = jax.export.export(fn)(*args)
        if path is not None:
            try:
                _write_atomic(path, exp.serialize())
            except ImportError as exc:  # serialisation needs flatbuffers (a dependency)
                print(f"jaxgrasp: compiled programs are not stored ({exc})", file=sys.stderr)
    STATS["loaded" if found else "exported"] += 1
    HISTORY.append((name, "loaded" if found else "exported"))
    call = jax.jit(exp.call)
    _LOADED[key] = call
    return call, found


def is_stored(name: str, static: Any, args: tuple) -> bool:
    """Whether :func:`exported` would find this program (in this process or in the store)."""
    key = _program_key(name, static, args)
    if key in _LOADED:
        return True
    root = cache_dir()
    return root is not None and (root / "programs" / f"{name}-{key}.jaxexport").is_file()


def _write_atomic(path: Path, data: bytes | bytearray) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except OSError as exc:
        print(f"jaxgrasp: could not store the compiled program {path.name} ({exc.strerror})", file=sys.stderr)


def stored(name: str, fn: Callable, static: Any, args: tuple, types: tuple[type, ...] = ()) -> Callable:
    """``fn`` (jitted) for ``args`` from the store of exported programs when the cache is on,
    else ``fn`` itself: a later process neither traces nor lowers it, and its executable comes
    from the compilation cache (the model's small programs, traced in every process otherwise:
    the warm solve of ``benchmarks/end_to_end.py``). ``types``: the pytree node types of
    ``args`` and of the result (:func:`register_pytree_types`)."""
    if enable_persistent_cache() is None:
        return fn
    register_pytree_types(*types)
    call, _ = exported(name, fn, static, args)
    return call
