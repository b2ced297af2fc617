"""``python -m jaxgrasp.solve SCENARIO --robust KEY=LO:HI ...``: a robust plan, its table, its
JSON (the nominal plan's keys plus ``"robust"``) and its plots (:mod:`jaxgrasp.planning.robust`)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from jaxgrasp.ocp import outcome
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.uncertainty import RobustSpec
from jaxgrasp.planning.robust import format_report, plot_robust, solve_robust
from jaxgrasp.model.scenario import Scenario
from jaxgrasp.nlp import SolverConfig


def run_robust(scn: Scenario, opts: OCPOptions, spec: RobustSpec, args, write_json) -> int:
    """Plan, print, write; exit code 0 when the plan converged and holds over the set, else 1
    (``write_json(path, rec)``: the nominal command's writer, False when it could not write)."""
    from jaxgrasp.ocp.outcome import format_table

    cfg = SolverConfig()
    rp = solve_robust(scn, spec, opts, cfg, draws=args.robust_draws, seed=args.robust_seed)
    if rp.solution is None:
        rec = {"scenario": scn.name, "source": scn.source, "solver": "jax", "variant": opts.variant,
               "N": opts.N, "status": rp.status, "message": rp.message, "robust": rp.to_json()}
        if args.json and not write_json(args.json, rec):
            return 2
        print(format_report(rp))
        print(outcome.status_line("jaxgrasp.cli.solve", rp.status, rp.message), file=sys.stderr)
        return 1
    anc = rp.solution.scenario
    plan, ver = rp.solution.to_plan(cfg, solve_time_s=rp.solve_time_s).checked(anc)
    rec = dataclasses.replace(plan, scenario=scn.name, source=scn.source, status=rp.status,
                              message=rp.message).to_json()
    rec["robust"] = rp.to_json()
    print(format_table(rec))
    print(format_report(rp))
    if args.json and not write_json(args.json, rec):
        return 2
    if args.plot:
        from jaxgrasp.ocp.plots import plot_plan

        title = f"{scn.name} {opts.variant} robust (R = {len(rp.imposed)})"
        plot_plan(anc, ver, title, args.plot)
        if rp.check is not None:
            plot_robust(rp, title, Path(args.plot).with_name(Path(args.plot).stem + "-robust.png"))
    if rp.status != "converged":
        print(outcome.status_line("jaxgrasp.cli.solve", rp.status, rp.message), file=sys.stderr)
        return 1
    return 0


__all__ = ["run_robust"]
