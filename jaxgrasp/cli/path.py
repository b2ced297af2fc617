"""``python -m jaxgrasp.path``: the command line of :mod:`jaxgrasp.model.path_fit`."""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxgrasp.cli import common
from jaxgrasp.model import path_fit as _lib


def _parser() -> argparse.ArgumentParser:
    ap = common.parser("path", _lib.__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    fp = sub.add_parser("fit", help="fit the scenario's B-spline through waypoint poses")
    fp.add_argument("waypoints", type=Path, help="the waypoint file (TOML)")
    fp.add_argument("--out", type=Path, required=True, help="scenario TOML to write")
    fp.add_argument("--no-check", action="store_true", help="skip the IK check of the fitted path")
    return ap


def main(argv: list[str] | None = None) -> int:
    """The command line of :mod:`jaxgrasp.model.path_fit`; returns the exit code (1 when the
    fitted path fails the IK check)."""
    args = _parser().parse_args(argv)
    common.setup_logging()
    from jaxgrasp.model.generate import write_scenario

    try:
        common.check_writable(args.out)
        scn, rep = _lib.fit_file(args.waypoints)
    except common.INPUT_ERRORS as exc:
        return common.bad_input(exc)
    try:
        write_scenario(scn, args.out)
    except OSError as exc:
        return common.cannot_write(args.out, exc)
    print(f"{args.out}: {scn.n_ctrl} control points, degree {scn.degree}; {rep.summary()}")
    if args.no_check:
        return common.OK
    try:
        common.load(str(args.out))
    except common.INPUT_ERRORS as exc:
        common.error(f"the fitted path fails the IK check: {exc}")
        return common.FAILED
    print("IK check: reachable, no singularity or branch switch along the path")
    return common.OK
