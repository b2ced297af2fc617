"""``python -m jaxgrasp.front``: the command line of :mod:`jaxgrasp.studies.front`."""

from __future__ import annotations

from jaxgrasp.model.scenario import ScenarioError
from jaxgrasp.model.scenario import load_scenario
from jaxgrasp.ocp.problem import OCPOptions
from pathlib import Path
import argparse
import dataclasses
import json
import math
import numpy as np
import sys
from jaxgrasp.studies.front import default_caps, pareto_front, plot_front
from jaxgrasp.studies import front as _lib

_HELP = _lib.__doc__
"""The command's help: the docstring of :mod:`jaxgrasp.studies.front`."""


def _caps_arg(text: str) -> list[float]:
    parts = text.split(":")
    try:
        if len(parts) == 3:
            return [float(v) for v in np.linspace(float(parts[0]), float(parts[1]), int(parts[2]))]
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LO:HI:N or a list a,b,c of forces in N") from None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxgrasp.front", description=_HELP.split("\n\n")[0])
    ap.add_argument("scenario", help="a scenario file or a bundled name (3D1, 3D2, 6D1, 6D2)")
    ap.add_argument("--variant", choices=("const", "vary"), default="const")
    ap.add_argument("--fp-max", type=_caps_arg, default=None, metavar="LO:HI:N",
                    help="the caps (default: 7 from the force that holds the box at rest to fp_max)")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--node-only", action="store_true")
    ap.add_argument("--grid", type=int, default=500, help="grid of the convex bound's front (0: none)")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--plot", type=Path)
    a = ap.parse_args(argv)
    import logging

    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    try:
        scn = load_scenario(a.scenario)
        opts = OCPOptions(variant=a.variant, N=a.N, constraint_points=1 if a.node_only else 4)
    except (ScenarioError, ValueError) as exc:
        print(f"jaxgrasp.studies.front: {exc}", file=sys.stderr)
        return 2
    caps = a.fp_max or default_caps(scn, eps=opts.eps)
    if any(not math.isfinite(c) or c <= 0 for c in caps):
        print(f"jaxgrasp.studies.front: --fp-max: caps must be positive forces in N, got {caps}", file=sys.stderr)
        return 2
    rows = pareto_front(scn, caps, a.variant, opts, a.grid)
    print(f"{scn.name} {a.variant}: least time under a cap on f_p (k1 = 0)")
    print("  cap [N]   status        t_e [s]   f_p,max [N]   dJ/dcap [s/N]  (finite diff.)   bound t_e [s]")
    for r in rows:
        print(f"  {r.fp_cap:7.3f}   {r.status:<12s} {r.t_e:9.5f}   {r.f_p_max:9.4f}   {r.slope:12.5g}   "
              f"({r.slope_fd:10.5g})   {r.bound_t_e:9.5f}")
    if a.json:
        from jaxgrasp.runtime.provenance import provenance

        a.json.write_text(json.dumps({"scenario": scn.name, "variant": a.variant, "N": a.N,
                                      "rows": [dataclasses.asdict(r) for r in rows], "jaxgrasp": provenance()},
                                     indent=1))
    if a.plot:
        plot_front(scn, rows, a.variant, a.plot)
    return 0 if any(r.status == "converged" for r in rows) else 1
