"""Command line: plan one scenario and report the paper's metrics (Tables 1-2).

    python -m jaxgrasp.solve SCENARIO.toml [--variant const|vary] [--formulation full|reduced]
        [--N 100] [--node-only] [--solver jax|casadi] [--json OUT.json] [--plot OUT.png]
        [--sensitivity mu,mass,com_offset.0,path.position.2.1]
        [--robust mu=0.40:0.50 --robust mass=1.82:2.22 --robust com_offset.0=0.02:0.04 ...]

SCENARIO is a TOML file or a bundled name (3D1, 3D2, 6D1, 6D2). The exit code is 0 for a
converged plan that passes its fine-grid check, 1 for any other status (printed on stderr:
``converged_unverified`` when the check fails, ``infeasible`` with the static certificate's
reason when the box cannot be held at rest at an end, then no NLP is solved and --json gets
the status and reason only), 2 for bad input.

``--sensitivity FIELDS`` (JAX solver) adds the derivatives of t_e*, J*, f_p(0) and f_p,max
with respect to the named scenario fields (the sweep's names) by the implicit function
theorem at the optimum (:mod:`jaxgrasp.planning.sensitivity`), the envelope theorem's dJ*/d(field)
as a check, and the degeneracy report of the active set: the JSON key ``"sensitivity"``.

``--robust KEY=LO:HI`` (repeatable, JAX solver; keys mu, mass, com_offset.0, com_offset.1,
pad_radius, absolute values) plans one motion and one f_p(t) that hold the box at every
realisation of the box of intervals (:mod:`jaxgrasp.planning.robust`), re-checked on the fine grid
at every corner and at ``--robust-draws`` seeded random draws: the JSON key ``"robust"`` has the
set, the worst violation over the corners and over the draws and which corner binds where.
The exit code is 0 only when the plan converged and holds over the whole set.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from pathlib import Path
from typing import Any

from jaxgrasp.model import arms
from jaxgrasp.ocp import outcome
from jaxgrasp.model.certificate import static_certificate
from jaxgrasp.runtime.extras import MissingExtra
from jaxgrasp.ocp.outcome import format_table
from jaxgrasp.ocp.plan import Plan
from jaxgrasp.planning.backends import plan_casadi, plan_jax
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import ScenarioError, bundled_path, load_scenario



def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxgrasp.solve", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", help="TOML file or bundled name (3D1, 3D2, 6D1, 6D2)")
    ap.add_argument("--variant", choices=("const", "vary"), default="const")
    ap.add_argument("--formulation", choices=("reduced", "full"), default="reduced")
    ap.add_argument("--N", type=int, default=100, help="number of intervals (default 100)")
    ap.add_argument("--points", type=int, default=4,
                    help="constraint points per interval (default 4; see --node-only)")
    ap.add_argument("--node-only", action="store_true",
                    help="constrain the nodes only, as the paper does (like-for-like with IPOPT)")
    ap.add_argument("--solver", choices=("jax", "casadi"), default="jax")
    ap.add_argument("--json", type=Path, help="write the plan and metrics as JSON")
    ap.add_argument("--plot", type=Path, help="write the paper's figures of the plan (PNG)")
    ap.add_argument("--bound", action="store_true",
                    help="also the SOCP lower bound (jaxgrasp.bound) and the plan's gap to it")
    ap.add_argument("--sensitivity", metavar="FIELDS",
                    help="comma-separated scenario fields (sweep names: mu, mass, com_offset.0, qdot_max, "
                         "path.position.I.J, ...): derivatives of t_e*, J*, f_p(0), f_p,max (JAX solver)")
    ap.add_argument("--robust", action="append", metavar="KEY=LO:HI",
                    help="an interval of the uncertainty set (repeatable; mu, mass, com_offset.0, com_offset.1, "
                         "pad_radius): plan for all of it (JAX solver)")
    ap.add_argument("--robust-draws", type=int, default=1000, help="random realisations re-checked (default 1000)")
    ap.add_argument("--robust-seed", type=int, default=0, help="seed of the random realisations (default 0)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    try:
        scn = arms.resolve_ik(load_scenario(bundled_path(args.scenario)))
        opts = OCPOptions(variant=args.variant, formulation=args.formulation, N=args.N,
                          constraint_points=1 if args.node_only else args.points)
        names = None
        if args.sensitivity is not None:
            from jaxgrasp.planning import sensitivity

            if args.solver != "jax":
                raise ValueError("--sensitivity: needs --solver jax (derivatives of the JAX solver's optimum)")
            names = sensitivity.parse_fields(args.sensitivity, scn, opts)
        spec = None
        if args.robust:
            from jaxgrasp.model import uncertainty as robust

            if args.solver != "jax" or names is not None or args.formulation != "reduced":
                raise ValueError("--robust: needs --solver jax and the reduced formulation, without --sensitivity")
            if args.robust_draws < 0:
                raise ValueError(f"--robust-draws = {args.robust_draws}: must be >= 0")
            spec = robust.parse_spec(args.robust, scn)
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if spec is not None:
        from jaxgrasp.cli.robust import run_robust

        return run_robust(scn, opts, spec, args, _write_json)
    # the static certificate before any NLP is built or compiled (issue 21)
    cert = static_certificate(scn, opts.eps)
    if cert.infeasible:
        if args.json and not _write_json(args.json, Plan.certified(scn, opts, args.solver, cert).to_json()):
            return 2
        print(outcome.status_line("jaxgrasp.cli.solve", "infeasible", cert.reason), file=sys.stderr)
        return 1
    warn = outcome.coarse_grid_warning(opts.N)
    if warn:
        print(f"jaxgrasp.cli.solve: {warn}", file=sys.stderr)
    try:
        plan, ver = (plan_jax if args.solver == "jax" else plan_casadi)(scn, opts)
    except MissingExtra as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    status, message = outcome.verified_status(plan.status, plan.message, ver)
    rec = dataclasses.replace(plan, status=status, message=message).to_json()
    print(format_table(rec))
    if args.bound:
        from jaxgrasp import bound

        rec["bound"] = bound.gap_record(bound.bound(scn, opts.variant), rec["t_e"], rec["objective"])
        print(bound.format_gap(rec["bound"]))
    if names is not None:
        rec["sensitivity"] = sensitivity.sensitivity_record(scn, opts, names)
        print(sensitivity.format_record(rec["sensitivity"]))
    if args.json and not _write_json(args.json, rec):
        return 2
    if args.plot:
        from jaxgrasp.ocp.plots import plot_plan

        plot_plan(scn, ver, f"{scn.name} {opts.variant} {opts.formulation} ({rec['solver']})", args.plot)
    if rec["status"] != "converged":
        print(outcome.status_line("jaxgrasp.cli.solve", rec["status"], rec["message"]), file=sys.stderr)
        return 1
    return 0


def _write_json(path: Path, rec: dict[str, Any]) -> bool:
    """Write ``rec`` to ``path``; False (after a one-line error) when it cannot be written."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(outcome.json_safe(rec), indent=1, allow_nan=False))
    except OSError as exc:
        print(f"error: {path}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return False
    return True


if __name__ == "__main__":
    sys.exit(main())
