"""Compiled programs that outlive the process: a compile cache and a store of exported programs.

A JAX plan costs a trace, a lowering and an XLA compilation of the solver program before
its first solve; each is paid again in every new process. Two stores remove them:

* JAX's persistent compilation cache keeps the XLA executables (``<cache>/xla``), so a
  second process skips the XLA compilation;
* :func:`exported` keeps the traced and lowered program itself (``jax.export``, in
  ``<cache>/programs``), so a second process skips the trace and the lowering too, and
  loads the executable from the compilation cache.

Beside them, :mod:`jaxgrasp.runtime.records` keeps small computed results as JSON
(``<cache>/records``), in the same folder under the same checks.

The cache folder is ``$JAXGRASP_CACHE_DIR`` when set (an empty value disables both
stores), else ``$XDG_CACHE_HOME/jaxgrasp`` (default ``~/.cache/jaxgrasp``). A program is
keyed by the source of this package, the JAX version and platform, the static options and
the argument structure and shapes: editing the code or changing an option makes a new
entry, and a stale one is never used. ``benchmarks/end_to_end.py`` measures cold and warm
processes.

What the cache holds is code (XLA executables are native code), so the folders are created
private (0700) and one that is not the user's, or that others can write, is refused with a
line on stderr (the run goes on without the cache); ``JAXGRASP_CACHE_TRUST_SHARED=1``
accepts a folder that trusted users share (a group's), never a world-writable one. The
static data of a stored program's argument types is plain JSON checked against the fields'
types on load (no pickle), so a stored program can describe only a program.
"""

from __future__ import annotations

import dataclasses
import gc
import hashlib
import json
import os
import stat
import sys
import tempfile
import threading
import types
import typing
from pathlib import Path
from typing import Any, Callable

import jax

from jaxgrasp.runtime import lapack

CACHE_ENV = "JAXGRASP_CACHE_DIR"
TRUST_ENV = "JAXGRASP_CACHE_TRUST_SHARED"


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
    ``jax.config``) is left as it is, unchecked. Returns the folder in use, or None when
    disabled or refused (:func:`usable_dir`).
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
        if not usable_dir(root) or not usable_dir(xla):  # said why on stderr: plan without it
            return None
        jax.config.update("jax_compilation_cache_dir", str(xla))
        # the model's small eager programs (IK grids, scales) are hundreds of ~50 ms
        # compilations per process: cache them all
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        _ENABLED = xla
        return xla


def trust_shared() -> bool:
    """Whether the user accepts a cache folder other trusted users may write (``JAXGRASP_CACHE_TRUST_SHARED=1``)."""
    return os.environ.get(TRUST_ENV, "").strip().lower() in ("1", "true", "yes", "on")


def _untrusted(st: os.stat_result, shared: bool) -> tuple[str, bool] | None:
    """Why a folder or file with this status may hold code someone else wrote (and whether
    trusting a shared cache would accept it), or None when only this user can write it."""
    mode = stat.S_IMODE(st.st_mode)
    if mode & stat.S_IWOTH:
        return f"writable by every user (mode {mode:04o})", False
    if shared:
        return None
    if st.st_uid != os.geteuid():
        return f"owned by uid {st.st_uid}, not by this user (uid {os.geteuid()})", True
    if mode & stat.S_IWGRP:
        return f"writable by its group (mode {mode:04o})", True
    return None


_REFUSED: set[str] = set()
_REFUSED_LOCK = threading.Lock()


def _refuse(path: Path, why: str) -> None:
    """One line on stderr per folder and process: which folder, why, and what to do."""
    with _REFUSED_LOCK:
        if str(path) in _REFUSED:
            return
        _REFUSED.add(str(path))
    print(f"jaxgrasp: compile cache disabled: {path} {why}", file=sys.stderr)


def usable_dir(path: Path) -> bool:
    """Create ``path`` private (0700; a shared cache's subfolder takes its parent's group
    bits) and check that only this user can write it (or trusted users, with
    ``JAXGRASP_CACHE_TRUST_SHARED=1``). False, said once on stderr, when it cannot be used:
    what the cache holds is run as code."""
    shared = trust_shared()
    try:
        if not path.is_dir():
            path.parent.mkdir(parents=True, exist_ok=True)
            mode = 0o700
            if shared:
                mode |= stat.S_IMODE(path.parent.stat().st_mode) & 0o2070
            try:
                path.mkdir(mode=mode)
                os.chmod(path, mode)  # exact bits, whatever the umask
            except FileExistsError:  # another process or thread made it first
                pass
        st = path.stat()
    except OSError as exc:  # a read-only home, a file in the way: plan without a cache
        _refuse(path, f"cannot be used ({exc.strerror})")
        return False
    if not stat.S_ISDIR(st.st_mode):
        _refuse(path, "is not a folder")
        return False
    problem = _untrusted(st, shared)
    if problem is not None:
        why, shareable = problem
        advice = "use a folder only you can write (chmod 700)"
        if shareable:
            advice += f", or set {TRUST_ENV}=1 if only trusted users can write it"
        _refuse(path, f"is {why}: anyone who can write it can run code as you; {advice}")
        return False
    return True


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


def register_pytree_types(*classes: type) -> None:
    """Make dataclass pytree node types serialisable in exported programs (static fields as
    checked JSON, :class:`StaticCodec`)."""
    with _REGISTER_LOCK:  # threads of batch.solve_each register at once
        for cls in classes:
            if cls in _REGISTERED:
                continue
            codec = StaticCodec(cls)
            jax.export.register_pytree_node_serialization(
                cls, serialized_name=codec.name, serialize_auxdata=codec.encode, deserialize_auxdata=codec.decode)
            _REGISTERED.add(cls)


_AUX_FORMAT = "jaxgrasp.static/1"
_PLAIN = (bool, int, float, str)


class StaticCodec:
    """The static fields of a ``jax.tree_util.register_dataclass`` type (its pytree aux
    data, the tuple of those fields' values) as JSON, and back only if every value is of its
    field's declared type: plain values, Literals, unions, tuples and dataclasses of them.

    A stored program is read back through this, so it can describe only a program (pickle
    would run whatever the file says).
    """

    def __init__(self, cls: type):
        if not dataclasses.is_dataclass(cls):
            raise TypeError(f"{cls!r}: only dataclass pytree types can be stored in exported programs")
        self.cls = cls
        self.name = f"{cls.__module__}.{cls.__qualname__}"
        hints = typing.get_type_hints(cls)
        self.fields = [(f.name, hints[f.name]) for f in dataclasses.fields(cls) if f.metadata.get("static", False)]
        for field, hint in self.fields:  # an unsupported static field fails here, not at load
            _check_hint(hint, f"{cls.__qualname__}.{field}")

    def encode(self, aux: Any) -> bytes:
        """The aux data as JSON bytes (TypeError for a value its field's type does not admit)."""
        if not isinstance(aux, tuple) or len(aux) != len(self.fields):
            raise TypeError(f"{self.name}: expected the {len(self.fields)} static fields' values, got {aux!r}")
        values = {f: _encode(v, hint, f"{self.cls.__qualname__}.{f}") for (f, hint), v in zip(self.fields, aux)}
        return json.dumps({"format": _AUX_FORMAT, "type": self.name, "fields": values},
                          sort_keys=True, allow_nan=False).encode()

    def decode(self, data: bytes) -> tuple:
        """The aux data back from :meth:`encode`'s bytes (ValueError for anything else)."""
        try:
            doc = json.loads(bytes(data).decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise ValueError(f"{self.name}: static data is not JSON ({exc})") from None
        if not isinstance(doc, dict) or set(doc) != {"format", "type", "fields"} or doc["format"] != _AUX_FORMAT:
            raise ValueError(f"{self.name}: static data is not of format {_AUX_FORMAT}")
        if doc["type"] != self.name:
            raise ValueError(f"{self.name}: static data is of type {doc['type']!r}")
        values = doc["fields"]
        names = [f for f, _ in self.fields]
        if not isinstance(values, dict) or sorted(values) != sorted(names):
            raise ValueError(f"{self.name}: static fields {sorted(values) if isinstance(values, dict) else values!r}, "
                             f"expected {sorted(names)}")
        return tuple(_decode(values[f], hint, f"{self.cls.__qualname__}.{f}") for f, hint in self.fields)


def _check_hint(hint: Any, where: str) -> None:
    """TypeError unless :func:`_encode` and :func:`_decode` know this type."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is type(None) or hint in _PLAIN:
        return
    if origin is typing.Literal:
        if all(type(a) in _PLAIN or a is None for a in args):
            return
    elif origin in (typing.Union, types.UnionType):
        for a in args:
            _check_hint(a, where)
        return
    elif origin is tuple:
        for a in args:
            if a is not Ellipsis:
                _check_hint(a, where)
        return
    elif dataclasses.is_dataclass(hint) and isinstance(hint, type):
        hints = typing.get_type_hints(hint)
        for f in dataclasses.fields(hint):
            if f.init:
                _check_hint(hints[f.name], f"{where}.{f.name}")
        return
    raise TypeError(f"{where}: a static field of type {hint!r} cannot be stored in exported programs")


def _plain_of(value: Any, hint: type) -> bool:
    if hint is float:  # an integer given for a float option is kept as it is
        return type(value) in (float, int)
    return type(value) is hint


def _encode(value: Any, hint: Any, where: str) -> Any:
    """``value`` as JSON data, TypeError unless it is of type ``hint``."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is type(None):
        if value is None:
            return None
    elif hint in _PLAIN:
        if _plain_of(value, hint):
            return value
    elif origin is typing.Literal:
        if any(type(value) is type(a) and value == a for a in args):
            return value
    elif origin in (typing.Union, types.UnionType):
        for a in args:
            try:
                return _encode(value, a, where)
            except TypeError:
                pass
    elif origin is tuple:
        if isinstance(value, tuple):
            arms = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else list(args)
            if len(arms) == len(value):
                return [_encode(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, arms))]
    elif type(value) is hint:  # a dataclass (checked by _check_hint)
        hints = typing.get_type_hints(hint)
        return {f.name: _encode(getattr(value, f.name), hints[f.name], f"{where}.{f.name}")
                for f in dataclasses.fields(hint) if f.init}
    raise TypeError(f"{where} = {value!r}: not of its declared type {hint!r}, cannot be stored")


def _decode(data: Any, hint: Any, where: str) -> Any:
    """The value :func:`_encode` made ``data`` from, ValueError unless it is of type ``hint``."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is type(None):
        if data is None:
            return None
    elif hint in _PLAIN:
        if _plain_of(data, hint):
            return data
    elif origin is typing.Literal:
        if any(type(data) is type(a) and data == a for a in args):
            return data
    elif origin in (typing.Union, types.UnionType):
        for a in args:
            try:
                return _decode(data, a, where)
            except ValueError:
                pass
    elif origin is tuple:
        if type(data) is list:
            arms = [args[0]] * len(data) if len(args) == 2 and args[1] is Ellipsis else list(args)
            if len(arms) == len(data):
                return tuple(_decode(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(data, arms)))
    elif dataclasses.is_dataclass(hint) and type(data) is dict:  # exactly its fields
        hints = typing.get_type_hints(hint)
        names = [f.name for f in dataclasses.fields(hint) if f.init]
        if sorted(data) == sorted(names):
            kwargs = {n: _decode(data[n], hints[n], f"{where}.{n}") for n in names}
            try:
                return hint(**kwargs)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{where}: {exc}") from None
    raise ValueError(f"{where} = {data!r}: not of its declared type {hint!r}")


def _program_key(name: str, static: Any, args: tuple) -> str:
    leaves, tree = jax.tree_util.tree_flatten(args)
    spec = [(tuple(jax.numpy.shape(a)), str(jax.numpy.result_type(a))) for a in leaves]
    import jaxlib

    text = repr((name, source_hash(), jax.__version__, jaxlib.__version__, jax.default_backend(),
                 jax.config.jax_enable_x64, repr(static), str(tree), spec))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


_LOADED: dict[str, Callable] = {}
_EXPORTED: dict[int, Any] = {}    # id of each call in _LOADED -> its jax.export.Exported
STATS = {"loaded": 0, "exported": 0, "recalled": 0}
"""Programs this process took from the store ("loaded") or traced and stored ("exported"),
and results it took from the store of records (:func:`jaxgrasp.runtime.records.recall`,
"recalled")."""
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
    folder = _programs_dir()
    path = None if folder is None else folder / f"{name}-{key}.jaxexport"
    exp = None
    found = False
    if path is not None and path.is_file():
        try:
            exp = jax.export.deserialize(bytearray(_read_own(path)))
            found = True
        except Exception as exc:  # a truncated, foreign or crafted file: export again over it
            print(f"jaxgrasp: stored program {path} is unreadable, compiling it again "
                  f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})", file=sys.stderr)
            exp = None
    if exp is None:
        if announce is not None:
            announce()
        exp = jax.export.export(fn)(*args)
        if path is not None:
            try:
                _write_atomic(path, exp.serialize())
            except (ImportError, TypeError) as exc:  # flatbuffers missing; a static value of another type
                print(f"jaxgrasp: compiled programs are not stored ({exc})", file=sys.stderr)
    lapack.preload()
    STATS["loaded" if found else "exported"] += 1
    HISTORY.append((name, "loaded" if found else "exported"))
    call = jax.jit(exp.call)
    _LOADED[key] = call
    _EXPORTED[id(call)] = exp
    return call, found


def output_shapes(call: Callable) -> Any | None:
    """The result type of a program :func:`exported` returned (a pytree of
    ``jax.ShapeDtypeStruct``), read from the stored program without a trace; else None."""
    exp = _EXPORTED.get(id(call))
    return None if exp is None else jax.tree_util.tree_unflatten(
        exp.out_tree, [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in exp.out_avals])


def is_stored(name: str, static: Any, args: tuple) -> bool:
    """Whether :func:`exported` would find this program (in this process or in the store)."""
    key = _program_key(name, static, args)
    if key in _LOADED:
        return True
    folder = _programs_dir()
    return folder is not None and (folder / f"{name}-{key}.jaxexport").is_file()


def _programs_dir() -> Path | None:
    """``<cache>/programs``, checked (:func:`usable_dir`), or None when disabled or refused."""
    root = cache_dir()
    if root is None or not usable_dir(root) or not usable_dir(root / "programs"):
        return None
    return root / "programs"


def _read_own(path: Path) -> bytes:
    """The file's bytes, if it is a plain file (not a link) only this user (or, sharing,
    trusted users) can write; OSError otherwise."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise OSError(f"{path.name} is not a plain file")
        problem = _untrusted(st, trust_shared())
        if problem is not None:
            raise OSError(f"{path.name} is {problem[0]}")
        return fh.read()


def _write_atomic(path: Path, data: bytes | bytearray) -> None:
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")  # 0600
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if trust_shared():  # readable by those who may read the folder
                os.fchmod(fh.fileno(), 0o600 | (stat.S_IMODE(path.parent.stat().st_mode) & 0o040))
        os.replace(tmp, path)
    except OSError as exc:
        print(f"jaxgrasp: could not store the compiled program {path.name} ({exc.strerror})", file=sys.stderr)


def stored(name: str, fn: Callable, static: Any, args: tuple, types: tuple[type, ...] = (),
           announce: Callable[[], None] | None = None) -> Callable:
    """``fn`` (jitted) for ``args`` from the store of exported programs when the cache is on,
    else ``fn`` itself: a later process neither traces nor lowers it, and its executable comes
    from the compilation cache (the model's small programs, traced in every process otherwise:
    the warm solve of ``benchmarks/end_to_end.py``). ``types``: the pytree node types of
    ``args`` and of the result (:func:`register_pytree_types`); ``announce``: called before a
    compilation (:func:`exported`)."""
    if enable_persistent_cache() is None:
        return fn
    register_pytree_types(*types)
    call, _ = exported(name, fn, static, args, announce=announce)
    return call
