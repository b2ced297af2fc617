"""What produced a result: the package version and the git commit of the code that ran.

Every JSON the project writes records :func:`provenance`, so a result can be traced back
to the code. The commit is read from the checkout the package was imported from (an
editable install or a source tree); an installed copy in site-packages has none.
"""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import tomllib
from pathlib import Path
from typing import Any

PACKAGE_DIR = Path(__file__).resolve().parent.parent
"""Folder of the imported ``jaxgrasp`` package."""

_GIT_TIMEOUT_S = 10.0
"""s, bound on each git call: provenance must never hang a run."""


def _pyproject_version() -> str | None:
    """``[project] version`` of the pyproject.toml beside the package (a source tree)."""
    try:
        project = tomllib.loads((PACKAGE_DIR.parent / "pyproject.toml").read_text())["project"]
        name, version = project["name"], project["version"]
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, KeyError, TypeError):
        return None
    return version if name == "jaxgrasp" and isinstance(version, str) else None


def package_version() -> str:
    """Version of jaxgrasp: the installed distribution's, else the source tree's pyproject."""
    # a source tree (editable install, or run from a checkout while another copy is
    # installed): its own pyproject is the truth, not the installed distribution's metadata
    version = _pyproject_version()
    if version is not None:
        return version
    try:
        return importlib.metadata.version("jaxgrasp")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _git(*args: str) -> str | None:
    """Output of ``git -C <package dir> args`` (stripped), None on any failure."""
    try:
        out = subprocess.run(
            ["git", "-C", str(PACKAGE_DIR), *args],
            capture_output=True, text=True, timeout=_GIT_TIMEOUT_S, check=False,
        )
    except (OSError, subprocess.SubprocessError, ValueError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _in_checkout() -> bool:
    """Whether this package's files are tracked by a git work tree (not merely inside one,
    like a virtual environment's site-packages within some unrelated repository)."""
    return _git("ls-files", "--error-unmatch", "__init__.py") is not None


def git_commit() -> str | None:
    """HEAD commit (40 hex digits) of the checkout jaxgrasp was imported from, else None."""
    if not _in_checkout():
        return None
    head = _git("rev-parse", "HEAD")
    return head if head and re.fullmatch(r"[0-9a-f]{40}", head) else None


def git_dirty() -> bool | None:
    """Whether that checkout has uncommitted changes to tracked files; None if no checkout."""
    if not _in_checkout():
        return None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return None if status is None else bool(status)


def provenance() -> dict[str, Any]:
    """``{"jaxgrasp_version", "git_commit", "git_dirty"}`` for a result file; never raises.

    ``git_commit`` is None and ``git_dirty`` is None outside a git checkout (an installed
    copy) or where git is not available.
    """
    try:
        version = package_version()
    except Exception:  # noqa: BLE001 -- provenance must never fail a run
        version = "unknown"
    try:
        commit = git_commit()
        dirty = git_dirty() if commit is not None else None
    except Exception:  # noqa: BLE001
        commit, dirty = None, None
    return {"jaxgrasp_version": version, "git_commit": commit, "git_dirty": dirty}
