"""``python -m jaxgrasp.pathopt``: the command line of :mod:`jaxgrasp.studies.pathopt`."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from jaxgrasp.cli import common
from jaxgrasp.studies import pathopt as _lib


def _parser() -> argparse.ArgumentParser:
    cfg = _lib.PathOptConfig
    ap = common.parser("pathopt", _lib.__doc__)
    common.add_scenario(ap)
    ap.add_argument("--steps", type=int, default=cfg.steps, help=f"optimiser steps (default {cfg.steps})")
    ap.add_argument("--out", type=Path, help="output folder (default runs/pathopt-NAME)")
    common.add_ocp(ap, N=40, points=2)
    ap.add_argument("--objective", choices=tuple(_lib.FIGURE_OF), default="t_e")
    ap.add_argument("--optimiser", choices=("lbfgs", "adam"), default=cfg.optimiser)
    ap.add_argument("--lr", type=float, default=cfg.lr, help="step (m, rad) of Adam / first L-BFGS step")
    return ap


def main(argv: list[str] | None = None) -> int:
    """The command line of :mod:`jaxgrasp.studies.pathopt`; returns the exit code."""
    args = _parser().parse_args(argv)
    common.setup_logging()
    from jaxgrasp.planning import sensitivity

    try:
        config = _lib.PathOptConfig(steps=args.steps, objective=args.objective, optimiser=args.optimiser,
                                    lr=args.lr)
        opts = common.ocp_options(args)
        sensitivity.check_options(opts)
        common.check_folder(args.out)
        scn = common.load(args.scenario)
        _lib.interior(scn)
        out = args.out or Path("runs") / f"pathopt-{scn.name}"
        common.check_folder(out)
    except common.INPUT_ERRORS as exc:
        return common.bad_input(exc)
    res = _lib.optimise(scn, opts, config, log=lambda m: print(m, file=sys.stderr, flush=True))
    if not res.history[0]["accepted"]:
        common.error(res.stop)
        return common.FAILED
    from jaxgrasp.model.generate import write_scenario

    best = dataclasses.replace(res.scenario, name=f"{scn.name}-opt")
    try:
        toml = write_scenario(best, out / f"{scn.name}-opt.toml")
        if not common.write_json(out / "history.json", _lib.history_record(res, opts, config)):
            return common.BAD_INPUT
        _lib.plot(scn, best, res.history, out / "path.png")
    except OSError as exc:
        return common.cannot_write(exc.filename or out, exc)
    t0, t1 = res.t_e_start, res.t_e_best
    print(f"{scn.name}: t_e* {t0:.5f} s -> {t1:.5f} s ({100 * (t1 - t0) / t0:+.2f} %), {res.stop}; wrote {toml}")
    return common.OK
