"""``python -m jaxgrasp.campaign``: the command line of :mod:`jaxgrasp.studies.campaign.run`."""

from __future__ import annotations

import argparse
import datetime
from pathlib import Path

from jaxgrasp.cli import common
from jaxgrasp.studies.campaign import run as _lib
from jaxgrasp.studies.campaign.config import CampaignConfig


def _parser() -> argparse.ArgumentParser:
    ap = common.parser("campaign", _lib.__doc__)
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder (default runs/campaign-YYYYmmdd-HHMMSS; must be new or empty)")
    ap.add_argument("--solver", choices=("jax", "casadi"), default="jax")
    ap.add_argument("--scenarios", default="3D1,3D2,6D1,6D2",
                    help="comma-separated scenario files or bundled names (default all four bundled)")
    ap.add_argument("--variants", default="const,vary", help="comma-separated f_p variants (default const,vary)")
    common.add_ocp(ap, variant=False)
    ap.add_argument("--no-rollout", action="store_true")
    ap.add_argument("--no-crosscheck", action="store_true")
    ap.add_argument("--t-squeeze", type=float, default=3.0, help="s, squeeze-up before each rollout (default 3)")
    ap.add_argument("--t-after", type=float, default=0.5, help="s, hold after each rollout's motion (default 0.5)")
    return ap


def main(argv: list[str] | None = None) -> int:
    """The command line of :mod:`jaxgrasp.studies.campaign.run`; returns the exit code."""
    args = _parser().parse_args(argv)
    common.setup_logging()
    from jaxgrasp.runtime.extras import require

    out = args.out or Path("runs") / datetime.datetime.now().strftime("campaign-%Y%m%d-%H%M%S")
    try:
        cfg = CampaignConfig(out=out, solver=args.solver,
                             scenarios=tuple(s for s in args.scenarios.split(",") if s),
                             variants=tuple(s for s in args.variants.split(",") if s), N=args.N,
                             constraint_points=common.constraint_points(args),
                             crosscheck=not args.no_crosscheck, rollout=not args.no_rollout,
                             t_squeeze=args.t_squeeze, t_after=args.t_after)
        common.check_folder(out)
        scns = _lib.prepare(cfg)
        if cfg.rollout:
            require("mujoco", "sim", "the campaign's rollouts (--no-rollout skips them)")
        if cfg.crosschecked or cfg.solver == "casadi":
            require("casadi", "reference", "the IPOPT reference (--no-crosscheck skips the cross-check)")
    except common.INPUT_ERRORS as exc:
        return common.bad_input(exc)
    try:
        summary = _lib.run_campaign(cfg, scns=scns)
    except OSError as exc:
        return common.cannot_write(exc.filename or out, exc)
    print(f"report: {out / 'report.md'}  ({summary['timings']['total_s']:.1f} s)")
    if not summary["ok"]:
        for r in summary["reasons"]:
            common.error(r)
        return common.FAILED
    return common.OK
