"""``python -m jaxgrasp.pathopt``: the command line of :mod:`jaxgrasp.studies.pathopt`."""

from __future__ import annotations

from jaxgrasp.model import arms
from jaxgrasp.model.scenario import ScenarioError
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning import sensitivity
from pathlib import Path
import argparse
import dataclasses
import json
import sys
from jaxgrasp.studies.pathopt import FIGURE_OF, PathOptConfig, history_record, interior, optimise, plot
from jaxgrasp.studies import pathopt as _lib

_HELP = _lib.__doc__
"""The command's help: the docstring of :mod:`jaxgrasp.studies.pathopt`."""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxgrasp.pathopt", description=_HELP,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", help="scenario file or bundled name")
    ap.add_argument("--steps", type=int, default=PathOptConfig.steps)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--variant", choices=("const", "vary"), default="const")
    ap.add_argument("--objective", choices=tuple(FIGURE_OF), default="t_e")
    ap.add_argument("--optimiser", choices=("lbfgs", "adam"), default=PathOptConfig.optimiser)
    ap.add_argument("--lr", type=float, default=PathOptConfig.lr, help="step (m, rad) of Adam / first L-BFGS step")
    ap.add_argument("--N", type=int, default=40)
    ap.add_argument("--points", type=int, default=2)
    a = ap.parse_args(argv)
    from jaxgrasp.model.generate import write_scenario
    from jaxgrasp.model.scenario import load_scenario

    try:
        config = PathOptConfig(steps=a.steps, objective=a.objective, optimiser=a.optimiser, lr=a.lr)
        opts = OCPOptions(variant=a.variant, N=a.N, constraint_points=a.points)
        scn = arms.resolve_ik(load_scenario(a.scenario))
        interior(scn)
        sensitivity.check_options(opts)
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = a.out or Path("runs") / f"pathopt-{scn.name}"
    out.mkdir(parents=True, exist_ok=True)
    res = optimise(scn, opts, config, log=lambda m: print(m, file=sys.stderr, flush=True))
    if not res.history[0]["accepted"]:
        print(f"error: {res.stop}", file=sys.stderr)
        return 1
    best = dataclasses.replace(res.scenario, name=f"{scn.name}-opt")
    toml = write_scenario(best, out / f"{scn.name}-opt.toml")
    (out / "history.json").write_text(json.dumps(history_record(res, opts, config), indent=1))
    plot(scn, best, res.history, out / "path.png")
    t0, t1 = res.t_e_start, res.t_e_best
    print(f"{scn.name}: t_e* {t0:.5f} s -> {t1:.5f} s ({100 * (t1 - t0) / t0:+.2f} %), {res.stop}; wrote {toml}")
    return 0
