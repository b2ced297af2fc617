"""A sweep's results folder while it runs: the manifest (what the sweep is), the chunks
(rows written as they are solved) and the processes' records, so that a folder is readable at
any moment and a killed sweep continues where it stopped (``--resume``).

::

    DIR/manifest.json            the sweep's definition and its hash, the number of cases
    DIR/chunks/NNNNNNNN.json     rows of consecutive cases (NNNNNNNN: the first case's index)
    DIR/processes/*.json         who solved what: each process's host, pid, devices, timings

A case is one (variant, scenario, point) of the grid, numbered variant by variant, then scenario
by scenario, then point by point (:func:`case_order`). Every file is written to a temporary
name in its folder and renamed (``os.replace``: atomic on one file system), so a reader sees a
chunk whole or not at all; a chunk also carries the SHA-256 of its content and the manifest's
hash, so one cut short or altered otherwise is found (:func:`scan`) and its cases solved again.
Chunks are JSON (never unpickled); :func:`read_rows` gives the rows of a folder, partial or whole.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from jaxgrasp.studies.sweep.grammar import SweepConfig

MANIFEST = "manifest.json"
CHUNKS = "chunks"
PROCESSES = "processes"
FORMAT = "jaxgrasp-sweep/1"
_CHUNK_NAME = re.compile(r"^(\d{8})\.json$")
DEFINITION_FIELDS = ("values", "scenarios", "paths", "seed", "variants", "formulation", "N", "node_only", "solver",
                     "execution", "solver_options", "bound", "certify")
"""The :class:`SweepConfig` fields that make a sweep's results (not: the folder, the chunk size)."""

HOOK: Callable[[str, Path], None] | None = None
"""Called as ``HOOK(phase, path)`` as a file of the folder is written (phases ``mid``: half of
it written to the temporary file, ``written``: before the rename; for a chunk also ``begin``
and ``renamed``): the crash tests stop a sweep there."""


def _error(message: str) -> Exception:
    """A :class:`~jaxgrasp.studies.sweep.grammar.SweepError` (imported here: this module is
    imported before a process of several starts JAX's runtime, and the grammar's model makes
    JAX arrays on import)."""
    from jaxgrasp.studies.sweep.grammar import SweepError

    return SweepError(message)


def _hook(phase: str, path: Path) -> None:
    if HOOK is not None:
        HOOK(phase, path)


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True, default=_plain).encode()


def _plain(obj: Any) -> Any:
    """numpy scalars and arrays as Python numbers and lists (what JSON writes)."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON")


def fingerprint(scn) -> str:
    """SHA-256 of a scenario's name, degree and numbers (its file's place left out)."""
    import jax

    h = hashlib.sha256(f"{scn.name}|{scn.degree}".encode())
    for leaf in jax.tree_util.tree_leaves(scn):
        a = np.asarray(leaf, dtype=float)
        h.update(str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def definition(cfg: SweepConfig, bases: dict) -> dict[str, Any]:
    """What the sweep solves: the defining fields of ``cfg`` and every scenario's fingerprint."""
    d = {f: getattr(cfg, f) for f in DEFINITION_FIELDS}
    d["values"] = {k: list(v) for k, v in cfg.values.items()}
    d["scenarios"], d["variants"] = list(cfg.scenarios), list(cfg.variants)
    d["bases"] = {name: fingerprint(scn) for name, scn in bases.items()}
    return d


def case_order(cfg: SweepConfig, bases: dict) -> list[tuple[str, str, int]]:
    """(variant, scenario name, point index) of every case, in the order of their indices."""
    return [(v, name, p) for v in cfg.variants for name in bases for p in range(len(cfg.points))]


def row_order(cfg: SweepConfig, bases: dict) -> np.ndarray:
    """The case indices in results.csv's order: scenario by scenario, then variant, then point."""
    nb, npt = len(bases), len(cfg.points)
    return np.array([(v * nb + b) * npt + p for b in range(nb) for v in range(len(cfg.variants)) for p in range(npt)],
                    dtype=np.int64)


def write_atomic(path: Path, data: bytes) -> None:
    """``data`` to ``path`` by a temporary file in its folder, flushed to disk and renamed."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    half = len(data) // 2
    with open(tmp, "wb") as fh:
        fh.write(data[:half])
        fh.flush()
        _hook("mid", path)
        fh.write(data[half:])
        fh.flush()
        os.fsync(fh.fileno())
    _hook("written", path)
    os.replace(tmp, path)


def _record_text(obj: dict) -> bytes:
    return json.dumps(obj, indent=1, allow_nan=True, default=_plain).encode() + b"\n"


def _manifest(cfg: SweepConfig, bases: dict) -> dict[str, Any]:
    d = definition(cfg, bases)
    return {"format": FORMAT, "definition": d, "hash": hashlib.sha256(_canonical(d)).hexdigest(),
            "cases": len(cfg.points) * len(bases) * len(cfg.variants)}


def definition_hash(cfg: SweepConfig, bases: dict) -> str:
    """The hash of :func:`definition` (a manifest's ``hash``)."""
    return _manifest(cfg, bases)["hash"]


def read_manifest(out: Path) -> dict | None:
    """The folder's manifest, None when it has none (:class:`SweepError` when unreadable)."""
    p = out / MANIFEST
    if not p.exists():
        return None
    try:
        m = json.loads(p.read_text())
        if m.get("format") != FORMAT or not isinstance(m.get("hash"), str):
            raise ValueError("not a sweep manifest")
    except (OSError, ValueError, AttributeError) as exc:
        raise _error(f"{p}: unreadable sweep manifest ({exc})") from None
    return m


def _differences(a: dict, b: dict) -> str:
    keys = [k for k in dict.fromkeys([*a, *b]) if a.get(k) != b.get(k)]
    return "; ".join(f"{k}: {_short(a.get(k))} there, {_short(b.get(k))} here" for k in keys[:4])


def _short(v: Any) -> str:
    t = json.dumps(v, default=str)
    return t if len(t) <= 60 else t[:57] + "..."


def prepare(out: Path, cfg: SweepConfig, bases: dict) -> dict[str, Any]:
    """Make ``out`` ready for the sweep (the lead process, before any other writes) and return
    its manifest. ``cfg.resume``: continue the sweep there (refused, naming the differences, if
    its definition is another), removing the chunks cut short; ``cfg.overwrite``: start anew,
    the folder's earlier sweep files removed; else a folder holding a sweep is refused."""
    want = _manifest(cfg, bases)
    have = read_manifest(out) if out.exists() else None
    if have is not None and cfg.resume:
        if have["hash"] != want["hash"]:
            raise _error(f"--resume {out}: the folder holds another sweep ({_differences(have['definition'], want['definition'])})")
        _drop_bad(out, want)
        return have
    if have is not None and not cfg.overwrite:
        done = sum(len(ix) for ix in scan(out, have)[0].values())
        raise _error(f"--out {out}: holds an unfinished sweep ({done} of {have['cases']} cases done); "
                         "pass --resume to continue it or --overwrite to start anew")
    if have is not None or cfg.overwrite:
        _clear(out)
    (out / CHUNKS).mkdir(parents=True, exist_ok=True)
    (out / PROCESSES).mkdir(exist_ok=True)
    write_atomic(out / MANIFEST, _record_text(want))
    return want


def _clear(out: Path) -> None:
    """Remove an earlier sweep's manifest, chunks, process records and result files (only
    those: a new sweep's manifest never sits beside another sweep's results)."""
    for sub in (CHUNKS, PROCESSES):
        d = out / sub
        if d.is_dir():
            for f in d.iterdir():
                if f.is_file() and f.suffix in (".json", ".tmp"):
                    f.unlink()
    for name in (MANIFEST, "results.csv", "results.json", "summary.md"):
        (out / name).unlink(missing_ok=True)


def _drop_bad(out: Path, manifest: dict) -> None:
    """Remove the temporary files of writes cut short and the chunks :func:`scan` rejects."""
    (out / CHUNKS).mkdir(exist_ok=True)
    (out / PROCESSES).mkdir(exist_ok=True)
    for d in (out / CHUNKS, out / PROCESSES):
        for f in d.glob(".*.tmp"):
            f.unlink()
    for name in (MANIFEST, "results.csv", "results.json", "summary.md"):
        for f in out.glob(f".{name}.*.tmp"):
            f.unlink()
    for f, why in scan(out, manifest)[1].items():
        print(f"jaxgrasp.studies.sweep: {f}: {why}; its cases are solved again", file=sys.stderr)
        f.unlink()


def _load_chunk(f: Path, manifest: dict) -> tuple[list[int], list[dict]]:
    """(indices, rows) of a chunk file; ValueError saying why it is not a whole chunk of this sweep."""
    try:
        c = json.loads(f.read_bytes())
    except (OSError, ValueError) as exc:
        raise ValueError(f"unreadable ({exc.__class__.__name__})") from None
    if not isinstance(c, dict) or c.get("format") != FORMAT or "sha256" not in c:
        raise ValueError("not a sweep chunk")
    body = {k: v for k, v in c.items() if k != "sha256"}
    if hashlib.sha256(_canonical(body)).hexdigest() != c["sha256"]:
        raise ValueError("checksum mismatch")
    if c.get("manifest") != manifest["hash"]:
        raise ValueError("written by another sweep")
    ix, rows = c.get("indices"), c.get("rows")
    if (not isinstance(ix, list) or not isinstance(rows, list) or len(ix) != len(rows) or not ix
            or any(not isinstance(i, int) or not 0 <= i < manifest["cases"] for i in ix)):
        raise ValueError("malformed indices")
    if _CHUNK_NAME.match(f.name)[1] != f"{ix[0]:08d}":
        raise ValueError("named after another case")
    return ix, rows


def _chunk_files(out: Path) -> list[Path]:
    """The folder's chunk files (by name: by first case), temporary files left out."""
    d = out / CHUNKS
    return sorted(f for f in d.glob("*.json") if _CHUNK_NAME.match(f.name)) if d.is_dir() else []


def scan(out: Path, manifest: dict) -> tuple[dict[Path, list[int]], dict[Path, str]]:
    """({chunk: its case indices} of the whole chunks, {chunk: why} of the others): a chunk
    cut short, altered, of another sweep or repeating cases of an earlier chunk is rejected."""
    good: dict[Path, list[int]] = {}
    bad: dict[Path, str] = {}
    seen: set[int] = set()
    for f in _chunk_files(out):
        try:
            ix = _load_chunk(f, manifest)[0]
        except ValueError as exc:
            bad[f] = str(exc)
            continue
        if seen.intersection(ix):
            bad[f] = "repeats cases of an earlier chunk"
            continue
        seen.update(ix)
        good[f] = ix
    return good, bad


def missing(out: Path, manifest: dict) -> list[int]:
    """The case indices no whole chunk holds, in order."""
    done = np.zeros(manifest["cases"], bool)
    for ix in scan(out, manifest)[0].values():
        done[ix] = True
    return [int(i) for i in np.flatnonzero(~done)]


def as_ranges(indices: list[int]) -> list[list[int]]:
    """Sorted indices as [first, last] runs (what the lead sends the other processes)."""
    runs: list[list[int]] = []
    for i in indices:
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return runs


def from_ranges(runs: Iterable[Iterable[int]]) -> list[int]:
    return [i for a, b in runs for i in range(a, b + 1)]


def write_chunk(out: Path, manifest: dict, indices: list[int], rows: list[dict], producer: dict) -> Path:
    """The rows of ``indices`` as one chunk (atomic)."""
    path = out / CHUNKS / f"{indices[0]:08d}.json"
    _hook("begin", path)
    body = {"format": FORMAT, "manifest": manifest["hash"], "indices": [int(i) for i in indices],
            "producer": producer, "rows": rows}
    body = json.loads(_canonical(body))         # the rows as a reader parses them (numpy scalars as numbers)
    write_atomic(path, _canonical({**body, "sha256": hashlib.sha256(_canonical(body)).hexdigest()}))
    _hook("renamed", path)
    return path


def write_process(out: Path, name: str, record: dict) -> None:
    """One process's record (its host, devices, chunks, timings) into ``processes/``."""
    write_atomic(out / PROCESSES / f"{name}.json", _record_text(record))


def processes(out: Path) -> list[dict]:
    """Every process record of the folder (this run's and earlier runs' of a resumed sweep), by start."""
    recs = []
    for f in sorted((out / PROCESSES).glob("*.json")):
        try:
            recs.append(json.loads(f.read_text()))
        except (OSError, ValueError):
            continue
    return sorted(recs, key=lambda r: (str(r.get("started", "")), r.get("process_id", 0)))


def read_rows(out: Path, manifest: dict | None = None, order: np.ndarray | None = None) -> tuple[list[dict], int]:
    """(rows, cases in all) of the folder's whole chunks, by case index or in ``order``
    (:func:`row_order`; the cases not solved yet left out): a sweep's results while it runs."""
    manifest = manifest or read_manifest(out)
    if manifest is None:
        raise _error(f"{out}: no {MANIFEST} (not a sweep folder)")
    by_index: dict[int, dict] = {}
    for f in _chunk_files(out):         # one pass: what scan() accepts, each file read once
        try:
            ix, rows = _load_chunk(f, manifest)
        except ValueError:
            continue
        if not by_index.keys() & set(ix):
            by_index.update(zip(ix, rows))
    keys = order if order is not None else sorted(by_index)
    return [by_index[int(i)] for i in keys if int(i) in by_index], manifest["cases"]


__all__ = ["CHUNKS", "DEFINITION_FIELDS", "FORMAT", "HOOK", "MANIFEST", "PROCESSES", "as_ranges", "case_order",
           "definition", "definition_hash", "fingerprint", "from_ranges", "missing", "prepare", "processes", "read_manifest", "read_rows",
           "row_order", "scan", "write_atomic", "write_chunk", "write_process"]
