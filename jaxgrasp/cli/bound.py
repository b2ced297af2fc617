"""``python -m jaxgrasp.bound``: the bound of one scenario on the command line."""

from __future__ import annotations

import argparse
import math

from jaxgrasp.cli import common

DESCRIPTION = """Convex lower bound on t_e* and J* on the scenario's fixed path, with the jerk limits dropped.

    python -m jaxgrasp.bound SCENARIO [--variant const|vary] [--mu X] [--grid n] [--min-mu]
        [--json OUT.json] [--plot OUT.png]

Exit code 0 with a bound, 1 infeasible or failed, 2 bad input."""


def _parser() -> argparse.ArgumentParser:
    from jaxgrasp.bound.grid import DEFAULT_GRID

    ap = common.parser("bound", DESCRIPTION)
    common.add_scenario(ap)
    common.add_variant(ap)
    ap.add_argument("--mu", type=str, help="raw friction coefficient (replaces the scenario's)")
    ap.add_argument("--grid", type=str, default=str(DEFAULT_GRID), help=f"s-grid nodes (default {DEFAULT_GRID})")
    ap.add_argument("--min-mu", action="store_true", help="also the minimal mu by bisection on the SOCP")
    ap.add_argument("--json", help="write the result as JSON")
    ap.add_argument("--plot", help="write the profiles and binding constraints (PNG)")
    return ap


def _inputs(args: argparse.Namespace):
    """(scenario, grid nodes); raises on bad input."""
    common.check_writable(args.json, args.plot)
    scn = common.load(args.scenario)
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
    return scn, n


def main(argv: list[str] | None = None) -> int:
    """The command line above; returns the exit code."""
    args = _parser().parse_args(argv)
    common.setup_logging()
    from jaxgrasp.bound.grid import make_grid
    from jaxgrasp.bound.mu import min_mu
    from jaxgrasp.bound.report import format_result, plot_bound
    from jaxgrasp.bound.result import bound

    try:
        scn, n = _inputs(args)
        grid = make_grid(scn, n)
        res = bound(scn, args.variant, grid)
        m = min_mu(scn, grid)[0] if args.min_mu else None
    except common.INPUT_ERRORS as exc:
        return common.bad_input(exc)
    print(format_result(scn, res, m))
    if args.json:
        import clarabel

        from jaxgrasp.runtime.provenance import provenance

        rec = {"scenario": scn.name, "source": scn.source, "solver": f"clarabel {clarabel.__version__}",
               "jaxgrasp": provenance(), **res.to_json()}
        if args.min_mu:
            rec["min_mu"] = m
        if not common.write_json(args.json, rec):
            return common.BAD_INPUT
    if args.plot and res.status == "optimal":
        try:
            plot_bound(scn, res, args.plot)
        except OSError as exc:
            return common.cannot_write(args.plot, exc)
    if res.status != "optimal":
        return common.failed(res.status, res.message)
    return common.OK
