"""``python -m jaxgrasp.reference``: the command line of :mod:`jaxgrasp.reference.benchmark`."""

from __future__ import annotations

import argparse

from jaxgrasp.cli import common


def _parser() -> argparse.ArgumentParser:
    ap = common.parser("reference", "The IPOPT reference's timing table: build and solve every combination once.")
    ap.add_argument("--out", default=None, help="JSON file for the table")
    ap.add_argument("--N", type=int, default=100, help="number of intervals (default 100)")
    ap.add_argument("--substeps", default="1,4", help="comma-separated RK4 steps per interval (default 1,4)")
    ap.add_argument("--scenarios", default="3D1,3D2,6D1,6D2",
                    help="comma-separated scenario files or bundled names (default all four bundled)")
    ap.add_argument("--formulations", default="reduced,full")
    ap.add_argument("--variants", default="const,vary")
    ap.add_argument("--mu-sweep", default=None,
                    help="lo:hi:n, e.g. 0.3:0.8:64: also time a mu loop on the first scenario")
    return ap


def _list(flag: str, text: str, allowed: tuple[str, ...] | None = None) -> tuple[str, ...]:
    items = tuple(s for s in text.split(",") if s)
    bad = [s for s in items if allowed is not None and s not in allowed]
    if not items or bad:
        raise ValueError(f"{flag} = {text!r}: expected a comma-separated list"
                         + (f" of {', '.join(allowed)}" if allowed else ""))
    return items


def _inputs(args: argparse.Namespace):
    """(scenarios, variants, formulations, substeps, mu values or None); raises on bad input."""
    from jaxgrasp.studies.sweep.grammar import parse_values

    common.check_writable(args.out)
    if args.N < 2:
        raise ValueError(f"--N = {args.N}: must be >= 2")
    names = _list("--scenarios", args.scenarios)
    for name in names:
        common.load(name)
    variants = _list("--variants", args.variants, ("const", "vary"))
    forms = _list("--formulations", args.formulations, ("reduced", "full"))
    steps = _list("--substeps", args.substeps)
    if not all(s.isdigit() and int(s) >= 1 for s in steps):
        raise ValueError(f"--substeps = {args.substeps!r}: expected positive integers a,b,c")
    mus = parse_values("--mu-sweep", args.mu_sweep) if args.mu_sweep else None
    return names, variants, forms, tuple(int(s) for s in steps), mus


def main(argv: list[str] | None = None) -> int:
    """The command line above; returns the exit code."""
    args = _parser().parse_args(argv)
    common.setup_logging()
    try:
        names, variants, forms, steps, mus = _inputs(args)
        from jaxgrasp.reference.benchmark import (  # the [reference] extra
            benchmark,
            mu_sweep,
        )
    except common.INPUT_ERRORS as exc:
        return common.bad_input(exc)
    res = benchmark(names, variants, forms, steps, args.N)
    if mus is not None:
        import numpy as np

        from jaxgrasp.model.scenario import load_scenario

        scn0 = load_scenario(names[0])
        res["mu_sweep"] = []
        for var in variants:
            for warm in (False, True):
                sw = mu_sweep(scn0, np.asarray(mus), var, "reduced", args.N, 1, warm=warm)
                print(f"mu sweep {var} warm={warm}: {sw['n_converged']}/{len(mus)} converged, "
                      f"{sw['total_time_s']:.2f} s total (build {sw['build_time_s']:.2f} s)",
                      flush=True)
                res["mu_sweep"].append(sw)
    if args.out and not common.write_json(args.out, res):   # a certified-infeasible row: t_e null
        return common.BAD_INPUT
    return common.OK
