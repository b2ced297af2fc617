"""``python -m jaxgrasp.path``: the command line of :mod:`jaxgrasp.model.path_fit`."""

from __future__ import annotations

from jaxgrasp.model.scenario import ScenarioError
from jaxgrasp.model.scenario import load_scenario
from pathlib import Path
import argparse
import sys
from jaxgrasp.model.path_fit import fit_file
from jaxgrasp.model import path_fit as _lib

_HELP = _lib.__doc__
"""The command's help: the docstring of :mod:`jaxgrasp.model.path_fit`."""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxgrasp.path", description=_HELP,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    fp = sub.add_parser("fit", help="fit the scenario's B-spline through waypoint poses")
    fp.add_argument("waypoints", type=Path)
    fp.add_argument("--out", type=Path, required=True, help="scenario TOML to write")
    fp.add_argument("--no-check", action="store_true", help="skip the IK check of the fitted path")
    a = ap.parse_args(argv)
    from jaxgrasp.model.generate import write_scenario

    try:
        scn, rep = fit_file(a.waypoints)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_scenario(scn, a.out)
    print(f"{a.out}: {scn.n_ctrl} control points, degree {scn.degree}; {rep.summary()}")
    if a.no_check:
        return 0
    from jaxgrasp.model import arms

    try:
        arms.resolve_ik(load_scenario(a.out))
    except ScenarioError as exc:
        print(f"the fitted path fails the IK check: {exc}", file=sys.stderr)
        return 1
    print("IK check: reachable, no singularity or branch switch along the path")
    return 0
