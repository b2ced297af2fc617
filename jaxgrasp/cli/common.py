"""What every command line shares: its parser, the scenario argument, the OCP options, one
error shape, guarded JSON writing and logging.

Errors are one line on stderr, ``error: <message>``. Exit codes: :data:`OK` (0) success,
:data:`FAILED` (1) a plan that did not converge or failed its check, :data:`BAD_INPUT` (2)
bad input, an output that cannot be written or a missing extra.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path
from typing import Any, NoReturn

from jaxgrasp.model.scenario import BUNDLED, Scenario, ScenarioError
from jaxgrasp.runtime.extras import MissingExtra

OK, FAILED, BAD_INPUT = 0, 1, 2

INPUT_ERRORS = (ScenarioError, ValueError, MissingExtra)
"""What a command's input phase catches: a bad scenario or value, or a missing extra."""

SCENARIO_HELP = f"a scenario TOML file or a bundled name ({', '.join(BUNDLED)})"


class Parser(argparse.ArgumentParser):
    """argparse whose usage errors are one ``error:`` line (exit 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(BAD_INPUT, f"error: {message} ({self.prog} --help lists the options)\n")


def parser(command: str, doc: str | None) -> Parser:
    """The parser of ``python -m jaxgrasp.<command>``, ``doc`` its description as written."""
    return Parser(prog=f"python -m jaxgrasp.{command}", description=doc,
                  formatter_class=argparse.RawDescriptionHelpFormatter)


def add_scenario(ap: argparse.ArgumentParser) -> None:
    """The positional scenario argument (load it with :func:`load`)."""
    ap.add_argument("scenario", help=SCENARIO_HELP)


def add_variant(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--variant", choices=("const", "vary"), default="const",
                    help="f_p(t) constant or varying along the motion (default const)")


def add_ocp(ap: argparse.ArgumentParser, N: int = 100, points: int = 4, variant: bool = True) -> None:
    """``--variant`` (unless ``variant`` is False), ``--N``, ``--points``, ``--node-only``."""
    if variant:
        add_variant(ap)
    ap.add_argument("--N", type=int, default=N, help=f"number of intervals (default {N})")
    ap.add_argument("--points", type=int, default=points,
                    help=f"constraint points per interval (default {points}; see --node-only)")
    ap.add_argument("--node-only", action="store_true",
                    help="constrain the nodes only, as the paper does (like-for-like with IPOPT)")


def constraint_points(args: argparse.Namespace) -> int:
    return 1 if args.node_only else args.points


def ocp_options(args: argparse.Namespace, **kw: Any):
    """The :class:`~jaxgrasp.ocp.problem.OCPOptions` of :func:`add_ocp`'s arguments (ValueError
    for a bad value)."""
    from jaxgrasp.ocp.options import OCPOptions

    return OCPOptions(variant=args.variant, N=args.N, constraint_points=constraint_points(args), **kw)


def load(name: str) -> Scenario:
    """The scenario of a file or bundled name, loaded and IK-checked (reachable, no singularity
    or branch switch along the path); :class:`ScenarioError` naming file, key and value."""
    from jaxgrasp.model import arms
    from jaxgrasp.model.scenario import load_scenario

    return arms.resolve_ik(load_scenario(name))


def one_line(text: object) -> str:
    return " ".join(ln.strip() for ln in str(text).splitlines() if ln.strip())


def error(message: object) -> None:
    """Print ``error: <message>`` (one line) on stderr."""
    print(f"error: {one_line(message)}", file=sys.stderr)


def bad_input(message: object) -> int:
    """Print the error; :data:`BAD_INPUT`."""
    error(message)
    return BAD_INPUT


def failed(status: str, message: str) -> int:
    """Print ``error: status: message`` (the status once); :data:`FAILED`."""
    from jaxgrasp.ocp.outcome import status_line

    print(one_line(status_line("error", status, message)), file=sys.stderr)
    return FAILED


def cannot_write(path: object, exc: OSError) -> int:
    """Print ``error: PATH: cannot write: REASON``; :data:`BAD_INPUT`."""
    return bad_input(f"{path}: cannot write: {exc.strerror or exc}")


def _check_parent(folder: Path, shown: Path) -> None:
    """ValueError naming ``shown`` unless ``folder`` is, or can be made as, a writable folder."""
    anc = folder
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise ValueError(f"{shown}: cannot write: {anc} is not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ValueError(f"{shown}: cannot write: permission denied in {anc}")


def check_writable(*paths: str | Path | None) -> None:
    """ValueError for an output file that cannot be written (a folder, or under a file or an
    unwritable folder), checked before any work; None is skipped."""
    for p in paths:
        if p is None:
            continue
        p = Path(p)
        if p.is_dir():
            raise ValueError(f"{p}: cannot write: is a folder")
        _check_parent(p.parent, p)


def check_folder(path: str | Path | None) -> None:
    """ValueError for an output folder that cannot be made or written."""
    if path is None:
        return
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{p}: cannot write: not a folder")
    _check_parent(p, p)


def _plain(obj: Any) -> Any:
    """Array scalars and arrays as Python numbers and lists (json_safe walks those)."""
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes, int, float)):
        return _plain(obj.tolist())
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def json_text(rec: Any) -> str:
    """``rec`` as JSON, every non-finite number written null."""
    from jaxgrasp.ocp.outcome import json_safe

    return json.dumps(json_safe(_plain(rec)), indent=1, allow_nan=False)


def write_json(path: str | Path, rec: Any) -> bool:
    """Write ``rec`` to ``path`` (folders made, NaN as null); False, after a one-line error,
    when it cannot be written."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json_text(rec) + "\n")
    except OSError as exc:
        cannot_write(path, exc)
        return False
    return True


class _Stderr(logging.StreamHandler):
    """A handler on whatever ``sys.stderr`` is when a record comes (redirections included)."""

    stream = property(lambda self: sys.stderr, lambda self, value: None)


def _shown(record: logging.LogRecord) -> bool:
    """The IK branch choices (INFO of :mod:`jaxgrasp.model.arms`) stay in the log, off the
    screen: a bad input after a good scenario is then still one line."""
    return record.levelno >= logging.WARNING or record.name != "jaxgrasp.model.arms"


def exit_process(code: int) -> NoReturn:
    """End a command-line process with exit status ``code`` without the interpreter's
    teardown: what a normal exit does that matters first (the other threads finished, the
    atexit handlers run, the standard streams flushed), then ``os._exit``. Why: freeing the
    loaded XLA programs and JAX's state at teardown takes a large share of a warm ``python
    -m jaxgrasp.solve`` (benchmarks/end_to_end.py). A thread still at work after a second
    (a pool not shut down): the normal exit, which waits for it."""
    import atexit
    import threading

    others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    for t in others:
        t.join(timeout=1.0)
    if any(t.is_alive() for t in others):
        sys.exit(code)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def setup_logging() -> None:
    """The package's INFO records (the compile notices) on stderr, once."""
    log = logging.getLogger("jaxgrasp")
    log.setLevel(logging.INFO)
    if not any(isinstance(h, _Stderr) for h in log.handlers):
        h = _Stderr()
        h.setFormatter(logging.Formatter("%(name)s: %(message)s"))
        h.addFilter(_shown)
        log.addHandler(h)


__all__ = ["BAD_INPUT", "FAILED", "INPUT_ERRORS", "OK", "Parser", "add_ocp", "add_scenario", "add_variant",
           "bad_input", "cannot_write", "check_folder", "check_writable", "constraint_points", "error", "failed",
           "json_text", "load", "ocp_options", "parser", "setup_logging", "write_json"]
