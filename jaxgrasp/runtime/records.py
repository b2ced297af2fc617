"""Small computed results that outlive the process, as JSON beside the compiled programs.

A warm process need not recompute what an earlier one found from the same numbers with the
same source: :func:`remember` stores a JSON value under a key (``<cache>/records``, the
folder of :mod:`jaxgrasp.runtime.programs`, private and checked the same way; keyed by the
package source too, so an edit makes new entries), :func:`recall` reads it back. What comes
back is data the caller checks as input (never code, never a pickle): the IK branch choice
of a scenario (:func:`jaxgrasp.model.arms.resolve_ik`, ~0.4 s of a warm ``solve``,
``benchmarks/end_to_end.py``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from jaxgrasp.runtime import programs


def recall(kind: str, key_text: str) -> Any | None:
    """The JSON value :func:`remember` stored under (``kind``, ``key_text``) with this
    package's source, or None (cache off, nothing stored, unreadable). Plain data only: the
    caller checks it as input (a computed result a later process need not compute again)."""
    path = _record_path(kind, key_text)
    if path is None or not path.is_file():
        return None
    try:
        value = json.loads(programs._read_own(path))
    except (OSError, ValueError):
        return None
    programs.STATS["recalled"] += 1
    return value


def remember(kind: str, key_text: str, value: Any) -> None:
    """Store the JSON-able ``value`` for :func:`recall` (nothing when the cache is off)."""
    path = _record_path(kind, key_text)
    if path is not None:
        programs._write_atomic(path, json.dumps(value).encode())


def _record_path(kind: str, key_text: str) -> Path | None:
    root = programs.cache_dir()
    if root is None or not programs.usable_dir(root) or not programs.usable_dir(root / "records"):
        return None
    key = hashlib.sha256(repr((kind, programs.source_hash(), key_text)).encode()).hexdigest()[:32]
    return root / "records" / f"{kind}-{key}.json"


__all__ = ["recall", "remember"]
