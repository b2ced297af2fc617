"""``python -m jaxgrasp.sweep``: the command line of :mod:`jaxgrasp.studies.sweep.run`."""

from __future__ import annotations

from jaxgrasp.model.scenario import ScenarioError
from jaxgrasp.studies.sweep.grammar import SweepError
from jaxgrasp.studies.sweep.grammar import parse_args
from jaxgrasp.studies.sweep.report import check_output_folder
import sys
from jaxgrasp.studies.sweep.run import load_bases, sweep
from jaxgrasp.studies.sweep import run as _lib

_HELP = _lib.__doc__
"""The command's help: the docstring of :mod:`jaxgrasp.studies.sweep.run`."""


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in argv):
        print(_HELP)
        return 0
    import logging

    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    try:
        cfg = parse_args(argv)
        check_output_folder(cfg)
        bases = load_bases(cfg)     # every scenario loads (and reaches its path) before any solve
    except (SweepError, ScenarioError) as exc:
        print(f"jaxgrasp.studies.sweep.run: {exc}", file=sys.stderr)
        return 2
    from jaxgrasp.runtime.extras import MissingExtra

    try:
        res = sweep(cfg, bases=bases)
    except MissingExtra as exc:     # solver=casadi without the [reference] extra
        print(f"jaxgrasp.studies.sweep.run: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:          # an output folder or file that cannot be written
        print(f"jaxgrasp.studies.sweep.run: {exc.filename}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
    n_ok = sum(r["status"] == "converged" for r in res["rows"])
    print(f"{n_ok}/{len(res['rows'])} points converged; results in {res['out']}/")
    for name, m in res["min_mu_bound"].items():
        if m is not None:
            print(f"{name}: no plan exists below mu = {m:.4f} (convex bound)")
    for k, m in res["min_mu"].items():
        print(f"minimal feasible mu for {k}: {m:.4f}" if m is not None else f"{k}: every swept mu feasible")
    return 0
