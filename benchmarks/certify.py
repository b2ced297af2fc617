"""Certification of plans: its time per plan against a solve, the tightening rounds and the
price in t_e, on the bundled problems and the held-out suite.

    python -m benchmarks.certify [--bundled] [--suite N] [--seed 2026] [--variants const,vary]
        [--N 100] [--ipopt] [--overshoot 1.5] [--no-neighbours] [--out benchmarks/results/certify.json]

Per problem (scenario x variant, reduced form): the node-only plan (the paper's form,
constraint_points = 1) and the default plan (4 points per interval) are solved; each is
certified (:func:`jaxgrasp.ocp.certify.certify_plan`, timed warm: the feature table's
program compiled before), the default plan is tightened until certified
(:func:`jaxgrasp.planning.certified.tighten`). Reported: the certified bound per family of
both plans, the certification time and its ratio to the default plan's solve time, the
tightening rounds, and the price in t_e over the untightened default plan and over the
node-constrained optimum. ``--ipopt`` also certifies IPOPT's node-only plans of the same
problems with the same code (the ``[reference]`` extra). The held-out suite is the report half
(odd indices) of ``benchmarks/solver_suite.py``'s scenarios: the first ``--suite`` of them.
Results go to ``--out`` (JSON, with machine and commit) and a markdown table beside it.
"""

from __future__ import annotations

import argparse
import datetime
import json
import statistics
import time
from pathlib import Path

from benchmarks.solver_suite import commit, machine
from jaxgrasp.model import arms, generate
from jaxgrasp.model.scenario import BUNDLED, bundled_path, load_scenario
from jaxgrasp.nlp import SolverConfig
from jaxgrasp.ocp import certify
from jaxgrasp.ocp.enclosure import FAMILY_ROWS
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning import certified, planner
from jaxgrasp.planning.certified import tighten

ROOT = Path(__file__).resolve().parent.parent


def cases(a) -> list[tuple[str, object]]:
    """(label, scenario) of the selected problems: the bundled ones, then the held-out suite's."""
    out = []
    if a.bundled:
        out += [(n, arms.resolve_ik(load_scenario(bundled_path(n)))) for n in BUNDLED]
    report = [i for i in range(4 * a.suite + 2) if generate.split_half(i) == "report"][: a.suite]
    out += [(f"suite{a.seed}/{i}", generate.random_scenario(a.seed, i)) for i in report]
    return out


def _timed_certificate(scn, sol) -> tuple[certify.Certificate, float]:
    """The plan's certificate and the warm certification time (the table's program compiled by a
    first call)."""
    certify.certify_plan(scn, sol.t_e, sol.x, sol.u)
    t0 = time.perf_counter()
    cert = certify.certify_plan(scn, sol.t_e, sol.x, sol.u)
    return cert, time.perf_counter() - t0


def one(label: str, scn, variant: str, N: int, ipopt: bool) -> dict:
    js = generate.canonical(scn)
    cfg = SolverConfig()
    node, _, t_node = planner.timed_solve(js, OCPOptions(variant=variant, N=N, constraint_points=1), cfg)
    dflt, _, t_dflt = planner.timed_solve(js, OCPOptions(variant=variant, N=N), cfg)
    c_node, _ = _timed_certificate(js, node)
    c_dflt, t_cert = _timed_certificate(js, dflt)
    row = {"problem": label, "variant": variant, "N": N,
           "node_status": node.status_enum.label, "node_t_e": float(node.t_e),
           "node_bound": c_node.bound, "node_certified": c_node.certified,
           "default_status": dflt.status_enum.label, "default_t_e": float(dflt.t_e),
           "default_bound": c_dflt.bound, "default_certified": c_dflt.certified,
           "solve_s": t_dflt, "node_solve_s": t_node, "certify_s": t_cert, "certify_ratio": t_cert / t_dflt,
           "spans": c_dflt.spans, "branch_rounds": c_dflt.rounds}
    if dflt.converged:
        best, tg = tighten(dflt, cfg)
        row.update({"tightening_rounds": tg.rounds, "certified_t_e": tg.t_e, "certified": tg.certified,
                    "price_vs_default": tg.price, "price_vs_node_only": tg.t_e / float(node.t_e) - 1.0,
                    "tightening_s": tg.solve_time_s, "history": tg.history,
                    "certified_bound": best.verification.certificate.bound})
    if ipopt:
        from jaxgrasp import reference

        cs = reference.solve_casadi(scn, variant=variant, formulation="reduced", N=N, substeps=1)
        if cs.status == "converged":
            cert = certify.certify_plan(scn, cs.t_e, cs.x, cs.u)
            row.update({"ipopt_t_e": float(cs.t_e), "ipopt_bound": cert.bound, "ipopt_certified": cert.certified})
        else:
            row["ipopt_status"] = cs.status
    return row


def markdown(res: dict) -> str:
    fmt = lambda x, f: "-" if x is None else format(x, f)
    lines = [(f"Certification: commit {res['commit']}, {res['date']}, {res['machine']['cpus']} CPUs "
             f"(under load: load average {res['machine']['load_average'][0]:.1f}), N = {res['N']}, reduced form; "
             f"backoff {res['overshoot']}x the excess{', with the neighbours' if res['neighbours'] else ''}."),
             "", ("Worst certified bound over the motion (N; joint speed: fraction of qdot_max above 1); "
             "price: certified t_e over the untightened default plan / over the node-only optimum."), "",
             ("| problem | variant | node-only cone / joint bound | default cone / joint bound | rounds | "
             "certified | price vs default | price vs node-only | certify s | solve s | ratio |"),
             "|" + "---|" * 11]
    for r in res["rows"]:
        nb, db = r["node_bound"], r["default_bound"]
        lines.append(f"| {r['problem']} | {r['variant']} | {nb['friction_cone']:.3g} / {nb['joint_speed']:.3g} | "
                     f"{db['friction_cone']:.3g} / {db['joint_speed']:.3g} | {r.get('tightening_rounds', '-')} | "
                     f"{r.get('certified', '-')} | {fmt(r.get('price_vs_default'), '.4%')} | "
                     f"{fmt(r.get('price_vs_node_only'), '.4%')} | {r['certify_s']:.3f} | {r['solve_s']:.3f} | "
                     f"{r['certify_ratio']:.2f} |")
    s = res["summary"]
    lines += ["", (f"{s['certified']}/{s['problems']} certified after tightening; rounds median {s['rounds_median']}, "
              f"max {s['rounds_max']}; price vs node-only max {fmt(s['price_vs_node_only_max'], '.4%')}; "
              f"certification / solve time median {s['certify_ratio_median']:.2f}, max {s['certify_ratio_max']:.2f}; "
              f"node-only plans certified: {s['node_certified']}/{s['problems']}.")]
    if any("ipopt_bound" in r for r in res["rows"]):
        lines += ["", "| problem | variant | IPOPT node-only t_e | cone bound | joint bound | certified |", "|" + "---|" * 6]
        for r in res["rows"]:
            if "ipopt_bound" in r:
                b = r["ipopt_bound"]
                lines.append(f"| {r['problem']} | {r['variant']} | {r['ipopt_t_e']:.5f} | {b['friction_cone']:.3g} | "
                             f"{b['joint_speed']:.3g} | {r['ipopt_certified']} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bundled", action="store_true", help="the four bundled scenarios")
    ap.add_argument("--suite", type=int, default=0, help="held-out suite problems (report half), default 0")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--variants", default="const,vary")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--ipopt", action="store_true", help="also certify IPOPT's node-only plans")
    ap.add_argument("--overshoot", type=float, default=certified.OVERSHOOT,
                    help=f"factor on each round's excess (default {certified.OVERSHOOT})")
    ap.add_argument("--no-neighbours", action="store_true", help="back off the offending interval only")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "certify.json"))
    a = ap.parse_args(argv)
    certified.OVERSHOOT, certified.NEIGHBOURS = a.overshoot, not a.no_neighbours
    rows = []
    for label, scn in cases(a):
        for v in a.variants.split(","):
            rows.append(one(label, scn, v, a.N, a.ipopt))
            r = rows[-1]
            print(f"{label} {v}: node-only bound cone {r['node_bound']['friction_cone']:.3g} joint "
                  f"{r['node_bound']['joint_speed']:.3g}; default rounds {r.get('tightening_rounds')} certified "
                  f"{r.get('certified')} price {r.get('price_vs_node_only')}; certify {r['certify_s']:.3f} s / "
                  f"solve {r['solve_s']:.3f} s", flush=True)
    done = [r for r in rows if "certified" in r]
    summary = {"problems": len(rows), "certified": sum(r["certified"] for r in done),
               "node_certified": sum(r["node_certified"] for r in rows),
               "rounds_median": statistics.median(r["tightening_rounds"] for r in done) if done else None,
               "rounds_max": max((r["tightening_rounds"] for r in done), default=None),
               "price_vs_node_only_max": max((r["price_vs_node_only"] for r in done), default=None),
               "price_vs_default_max": max((r["price_vs_default"] for r in done), default=None),
               "certify_ratio_median": statistics.median(r["certify_ratio"] for r in rows),
               "certify_ratio_max": max(r["certify_ratio"] for r in rows)}
    res = {"commit": commit(), "date": datetime.datetime.now(datetime.UTC).isoformat(),
           "machine": machine(), "N": a.N, "overshoot": a.overshoot, "neighbours": not a.no_neighbours,
           "families": list(FAMILY_ROWS), "rows": rows, "summary": summary}
    out = Path(a.out)
    out.write_text(json.dumps(res, indent=1))
    out.with_suffix(".md").write_text(markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()
