"""``python -m jaxgrasp.campaign``: the command line of :mod:`jaxgrasp.studies.campaign.run`."""

from __future__ import annotations

from jaxgrasp.studies.campaign.config import CampaignConfig
from pathlib import Path
import argparse
import datetime
import sys
from jaxgrasp.studies.campaign.run import prepare, run_campaign
from jaxgrasp.studies.campaign import run as _lib

_HELP = _lib.__doc__
"""The command's help: the docstring of :mod:`jaxgrasp.studies.campaign.run`."""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxgrasp.campaign", description=_HELP,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder (default runs/campaign-YYYYmmdd-HHMMSS; must be new or empty)")
    ap.add_argument("--solver", choices=("jax", "casadi"), default="jax")
    ap.add_argument("--scenarios", default="3D1,3D2,6D1,6D2", help="comma-separated bundled names or TOML files")
    ap.add_argument("--variants", default="const,vary")
    ap.add_argument("--N", type=int, default=100, help="intervals (default 100)")
    ap.add_argument("--points", type=int, default=4, help="constraint points per interval (default 4)")
    ap.add_argument("--node-only", action="store_true", help="constrain the nodes only (as the paper)")
    ap.add_argument("--no-rollout", action="store_true")
    ap.add_argument("--no-crosscheck", action="store_true")
    ap.add_argument("--t-squeeze", type=float, default=3.0, help="s, squeeze-up before each rollout (default 3)")
    ap.add_argument("--t-after", type=float, default=0.5, help="s, hold after each rollout's motion (default 0.5)")
    args = ap.parse_args(argv)
    from jaxgrasp.runtime.extras import MissingExtra, require
    from jaxgrasp.model.scenario import ScenarioError

    out = args.out or Path("runs") / datetime.datetime.now().strftime("campaign-%Y%m%d-%H%M%S")
    try:
        cfg = CampaignConfig(out=out, solver=args.solver,
                             scenarios=tuple(s for s in args.scenarios.split(",") if s),
                             variants=tuple(s for s in args.variants.split(",") if s), N=args.N,
                             constraint_points=1 if args.node_only else args.points,
                             crosscheck=not args.no_crosscheck, rollout=not args.no_rollout,
                             t_squeeze=args.t_squeeze, t_after=args.t_after)
        scns = prepare(cfg)
        if cfg.rollout:
            require("mujoco", "sim", "the campaign's rollouts (--no-rollout skips them)")
        if cfg.crosschecked or cfg.solver == "casadi":
            require("casadi", "reference", "the IPOPT reference (--no-crosscheck skips the cross-check)")
    except (ScenarioError, ValueError, MissingExtra) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary = run_campaign(cfg, scns=scns)
    print(f"report: {out / 'report.md'}  ({summary['timings']['total_s']:.1f} s)")
    if not summary["ok"]:
        for r in summary["reasons"]:
            print(f"jaxgrasp.studies.campaign.run: {r}", file=sys.stderr)
        return 1
    return 0
