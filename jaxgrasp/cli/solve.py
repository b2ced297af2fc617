"""Command line: plan one scenario and report the paper's metrics (Tables 1-2).

    python -m jaxgrasp.solve SCENARIO.toml [--variant const|vary] [--formulation full|reduced]
        [--N 100] [--node-only] [--solver jax|casadi] [--json OUT.json] [--plot OUT.png]
        [--sensitivity mu,mass,com_offset.0,path.position.2.1]
        [--robust mu=0.40:0.50 --robust mass=1.82:2.22 --robust com_offset.0=0.02:0.04 ...]

SCENARIO is a TOML file or a bundled name (3D1, 3D2, 6D1, 6D2). Every plan is re-checked on
a fine grid and certified: its joint-speed, friction, torsion and f_p rows are bounded over
the whole motion, not only at sampled instants (the JSON key ``"certificate"``: per family
the bound, the margin, the interval where it is tightest). In the default mode a plan whose
certificate fails is re-solved with that interval's rows backed off by the excess, a few
rounds, and the price in t_e is reported (``--no-certify``: the untightened plan);
``--node-only`` and ``--solver casadi`` solve the untightened problem, as the paper and
IPOPT do, and report its certificate. The exit code is 0 for a converged plan that is
certified, 1 for any other status (printed on stderr: ``converged_sampled`` when it passes the
fine-grid check but not the certificate, ``converged_unverified`` when the check fails,
``infeasible`` with the static certificate's reason when the box cannot be held at rest at
an end, then no NLP is solved and --json gets the status and reason only), 2 for bad input.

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
import sys

from jaxgrasp.cli import common
from jaxgrasp.model.certificate import static_certificate
from jaxgrasp.ocp import outcome
from jaxgrasp.ocp.outcome import format_table
from jaxgrasp.ocp.plan import Plan
from jaxgrasp.planning.backends import plan_casadi, plan_jax
from jaxgrasp.runtime.extras import MissingExtra


def _parser() -> argparse.ArgumentParser:
    ap = common.parser("solve", __doc__)
    common.add_scenario(ap)
    common.add_ocp(ap)
    ap.add_argument("--formulation", choices=("reduced", "full"), default="reduced")
    ap.add_argument("--solver", choices=("jax", "casadi"), default="jax")
    ap.add_argument("--certify", action=argparse.BooleanOptionalAction, default=True,
                    help="JAX solver, default mode: re-solve a plan whose certificate (bounds of every "
                         "constraint over the whole motion) fails, its rows backed off by the excess, until "
                         "it holds (default on; --node-only and IPOPT solve the untightened problem and only "
                         "report the certificate)")
    ap.add_argument("--json", help="write the plan and metrics as JSON")
    ap.add_argument("--plot", help="write the paper's figures of the plan (PNG)")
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
    return ap


def _inputs(args: argparse.Namespace):
    """(scenario, options, sensitivity fields or None, robust set or None); raises on bad input."""
    common.check_writable(args.json, args.plot)
    scn = common.load(args.scenario)
    opts = common.ocp_options(args, formulation=args.formulation)
    names = None
    if args.sensitivity is not None:
        from jaxgrasp.planning import sensitivity_report

        if args.solver != "jax":
            raise ValueError("--sensitivity: needs --solver jax (derivatives of the JAX solver's optimum)")
        names = sensitivity_report.parse_fields(args.sensitivity, scn, opts)
    spec = None
    if args.robust:
        from jaxgrasp.model import uncertainty as robust

        if args.solver != "jax" or names is not None or args.formulation != "reduced":
            raise ValueError("--robust: needs --solver jax and the reduced formulation, without --sensitivity")
        if args.robust_draws < 0:
            raise ValueError(f"--robust-draws = {args.robust_draws}: must be >= 0")
        spec = robust.parse_spec(args.robust, scn)
    return scn, opts, names, spec


def main(argv: list[str] | None = None) -> int:
    """The command line above; returns the exit code."""
    args = _parser().parse_args(argv)
    common.setup_logging()
    try:
        scn, opts, names, spec = _inputs(args)
    except common.INPUT_ERRORS as exc:
        return common.bad_input(exc)
    if spec is not None:
        from jaxgrasp.cli.robust import run_robust

        return run_robust(scn, opts, spec, args)
    # the static certificate before any NLP is built or compiled
    cert = static_certificate(scn, opts.eps)
    if cert.infeasible:
        if args.json and not common.write_json(args.json, Plan.certified(scn, opts, args.solver, cert).to_json()):
            return common.BAD_INPUT
        return common.failed("infeasible", cert.reason)
    warn = outcome.coarse_grid_warning(opts.N)
    if warn:
        print(warn, file=sys.stderr)
    try:
        if args.solver == "jax":
            plan, ver = plan_jax(scn, opts, certify=args.certify and opts.constraint_points > 1)
        else:
            plan, ver = plan_casadi(scn, opts)
    except MissingExtra as exc:
        return common.bad_input(exc)
    status, message = outcome.verified_status(plan.status, plan.message, ver)
    rec = dataclasses.replace(plan, status=status, message=message).to_json()
    print(format_table(rec))
    if args.bound:
        from jaxgrasp import bound

        rec["bound"] = bound.gap_record(bound.bound(scn, opts.variant), rec["t_e"], rec["objective"])
        print(bound.format_gap(rec["bound"]))
    if names is not None:
        from jaxgrasp.planning import sensitivity_report

        rec["sensitivity"] = sensitivity_report.sensitivity_record(scn, opts, names)
        print(sensitivity_report.format_record(rec["sensitivity"]))
    if args.json and not common.write_json(args.json, rec):
        return common.BAD_INPUT
    if args.plot:
        from jaxgrasp.ocp.plots import plot_plan

        try:
            plot_plan(scn, ver, f"{scn.name} {opts.variant} {opts.formulation} ({rec['solver']})", args.plot)
        except OSError as exc:
            return common.cannot_write(args.plot, exc)
    if rec["status"] != "converged":
        return common.failed(rec["status"], rec["message"])
    return common.OK


if __name__ == "__main__":
    sys.exit(main())
