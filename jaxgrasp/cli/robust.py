"""``python -m jaxgrasp.solve SCENARIO --robust KEY=LO:HI ...``: a robust plan, its table, its
JSON (the nominal plan's keys plus ``"robust"``) and its plots (:mod:`jaxgrasp.planning.robust`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from jaxgrasp.cli import common
from jaxgrasp.model.scenario import Scenario
from jaxgrasp.model.uncertainty import RobustSpec
from jaxgrasp.nlp import SolverConfig
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning.robust import format_report, plot_robust, solve_robust


def run_robust(scn: Scenario, opts: OCPOptions, spec: RobustSpec, args) -> int:
    """Plan, print, write; exit code 0 when the plan converged and holds over the set, else 1
    (2 when an output cannot be written)."""
    from jaxgrasp.ocp.outcome import format_table

    cfg = SolverConfig()
    rp = solve_robust(scn, spec, opts, cfg, draws=args.robust_draws, seed=args.robust_seed)
    if rp.solution is None:
        rec = {"scenario": scn.name, "source": scn.source, "solver": "jax", "variant": opts.variant,
               "N": opts.N, "status": rp.status, "message": rp.message, "robust": rp.to_json()}
        if args.json and not common.write_json(args.json, rec):
            return common.BAD_INPUT
        print(format_report(rp))
        return common.failed(rp.status, rp.message)
    anc = rp.solution.scenario
    plan, ver = rp.solution.to_plan(cfg, solve_time_s=rp.solve_time_s).checked(anc)
    rec = dataclasses.replace(plan, scenario=scn.name, source=scn.source, status=rp.status,
                              message=rp.message).to_json()
    rec["robust"] = rp.to_json()
    print(format_table(rec))
    print(format_report(rp))
    if args.json and not common.write_json(args.json, rec):
        return common.BAD_INPUT
    if args.plot:
        from jaxgrasp.ocp.plots import plot_plan

        title = f"{scn.name} {opts.variant} robust (R = {len(rp.imposed)})"
        try:
            plot_plan(anc, ver, title, args.plot)
            if rp.check is not None:
                plot_robust(rp, title, Path(args.plot).with_name(Path(args.plot).stem + "-robust.png"))
        except OSError as exc:
            return common.cannot_write(args.plot, exc)
    if rp.status != "converged":
        return common.failed(rp.status, rp.message)
    return common.OK


__all__ = ["run_robust"]
