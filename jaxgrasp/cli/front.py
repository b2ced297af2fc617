"""``python -m jaxgrasp.front``: the command line of :mod:`jaxgrasp.studies.front`."""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from jaxgrasp.cli import common
from jaxgrasp.studies import front as _lib


def _caps_arg(text: str) -> list[float]:
    parts = text.split(":")
    try:
        if len(parts) == 3:
            return [float(v) for v in np.linspace(float(parts[0]), float(parts[1]), int(parts[2]))]
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LO:HI:N or a list a,b,c of forces in N") from None


def _parser() -> argparse.ArgumentParser:
    ap = common.parser("front", _lib.__doc__)
    common.add_scenario(ap)
    ap.add_argument("--fp-max", type=_caps_arg, default=None, metavar="LO:HI:N",
                    help="the caps (default: 7 from the force that holds the box at rest to fp_max)")
    common.add_ocp(ap)
    ap.add_argument("--grid", type=int, default=500, help="grid of the convex bound's front (0: none)")
    ap.add_argument("--json", help="write the rows as JSON")
    ap.add_argument("--plot", help="write the front (PNG)")
    return ap


def _inputs(args: argparse.Namespace):
    """(scenario, options, caps); raises on bad input."""
    common.check_writable(args.json, args.plot)
    scn = common.load(args.scenario)
    opts = common.ocp_options(args)
    caps = _lib.default_caps(scn, eps=opts.eps) if args.fp_max is None else args.fp_max
    if not caps or any(not math.isfinite(c) or c <= 0 for c in caps):
        raise ValueError(f"--fp-max: caps must be positive forces in N, got {caps}")
    if args.grid < 0:
        raise ValueError(f"--grid = {args.grid}: must be >= 0")
    return scn, opts, caps


def main(argv: list[str] | None = None) -> int:
    """The command line of :mod:`jaxgrasp.studies.front`; returns the exit code (1 when no cap
    gave a converged plan)."""
    args = _parser().parse_args(argv)
    common.setup_logging()
    try:
        scn, opts, caps = _inputs(args)
    except common.INPUT_ERRORS as exc:
        return common.bad_input(exc)
    rows = _lib.pareto_front(scn, caps, args.variant, opts, args.grid)
    print(f"{scn.name} {args.variant}: least time under a cap on f_p (k1 = 0)")
    print("  cap [N]   status        t_e [s]   f_p,max [N]   dJ/dcap [s/N]  (finite diff.)   bound t_e [s]")
    for r in rows:
        print(f"  {r.fp_cap:7.3f}   {r.status:<12s} {r.t_e:9.5f}   {r.f_p_max:9.4f}   {r.slope:12.5g}   "
              f"({r.slope_fd:10.5g})   {r.bound_t_e:9.5f}")
    if args.json:
        from jaxgrasp.runtime.provenance import provenance

        rec = {"scenario": scn.name, "variant": args.variant, "N": args.N,
               "constraint_points": opts.constraint_points,
               "rows": [dataclasses.asdict(r) for r in rows], "jaxgrasp": provenance()}
        if not common.write_json(args.json, rec):
            return common.BAD_INPUT
    if args.plot:
        try:
            _lib.plot_front(scn, rows, args.variant, args.plot)
        except OSError as exc:
            return common.cannot_write(args.plot, exc)
    if not any(r.status == "converged" for r in rows):
        common.error("no cap gave a converged plan")
        return common.FAILED
    return common.OK
