"""``python -m jaxgrasp.bound``: the bound of one scenario on the command line."""

from __future__ import annotations

import math

import clarabel

from jaxgrasp.model import arms
from jaxgrasp.bound.grid import DEFAULT_GRID, make_grid
from jaxgrasp.bound.mu import min_mu
from jaxgrasp.bound.report import format_result, plot_bound
from jaxgrasp.bound.result import bound

DESCRIPTION = "Convex lower bound on t_e* and J* on the fixed path, with the jerk limits dropped (issue 16)."


def main(argv: list[str] | None = None) -> int:
    """``python -m jaxgrasp.bound SCENARIO [--variant const|vary] [--mu X] [--grid n]
    [--min-mu] [--json OUT] [--plot OUT.png]``: 0 bound found, 1 infeasible or failed, 2 bad input."""
    import argparse
    import json
    import sys
    from pathlib import Path

    from jaxgrasp.ocp import outcome
    from jaxgrasp.runtime.provenance import provenance
    from jaxgrasp.model.scenario import ScenarioError, bundled_path, load_scenario

    ap = argparse.ArgumentParser(prog="python -m jaxgrasp.bound", description=DESCRIPTION)
    ap.add_argument("scenario", help="TOML file or bundled name (3D1, 3D2, 6D1, 6D2)")
    ap.add_argument("--variant", choices=("const", "vary"), default="const")
    ap.add_argument("--mu", type=str, help="raw friction coefficient (replaces the scenario's)")
    ap.add_argument("--grid", type=str, default=str(DEFAULT_GRID), help=f"s-grid nodes (default {DEFAULT_GRID})")
    ap.add_argument("--min-mu", action="store_true", help="also the minimal mu by bisection on the SOCP")
    ap.add_argument("--json", type=Path, help="write the result as JSON")
    ap.add_argument("--plot", type=Path, help="write the profiles and binding constraints (PNG)")
    args = ap.parse_args(argv)
    try:
        scn = arms.resolve_ik(load_scenario(bundled_path(args.scenario)))   # reachable, non-singular
        if args.mu is not None:
            try:
                mu = float(args.mu)
            except ValueError:
                mu = math.nan
            if not (math.isfinite(mu) and mu > 0):
                raise ValueError(f"--mu = {args.mu!r}: expected a finite number > 0")
            scn = scn.replace(mu=mu)
        try:
            n = int(args.grid)
        except ValueError:
            n = -1
        if n < 3:
            raise ValueError(f"--grid = {args.grid!r}: expected an integer >= 3")
        grid = make_grid(scn, n)
        res = bound(scn, args.variant, grid)
        m = min_mu(scn, grid)[0] if args.min_mu else None
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_result(scn, res, m))
    if args.json:
        rec = {"scenario": scn.name, "source": scn.source, "solver": f"clarabel {clarabel.__version__}",
               "jaxgrasp": provenance(), **res.to_json()}
        if args.min_mu:
            rec["min_mu"] = m
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(outcome.json_safe(rec), indent=1, allow_nan=False))
        except OSError as exc:
            print(f"error: {args.json}: cannot write: {exc.strerror or exc}", file=sys.stderr)
            return 2
    if args.plot and res.status == "optimal":
        plot_bound(scn, res, args.plot)
    if res.status != "optimal":
        print(outcome.status_line("jaxgrasp.bound", res.status, res.message), file=sys.stderr)
        return 1
    return 0
