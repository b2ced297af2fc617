"""``python -m jaxgrasp.sweep``: the command line of :mod:`jaxgrasp.studies.sweep.run`."""

from __future__ import annotations

import argparse
import sys
import textwrap

from jaxgrasp.cli import common
from jaxgrasp.runtime import cluster

# the sweep's modules are imported in the functions: a process of several must start JAX's
# distributed runtime before any JAX array exists, and the model makes some on import


def _parser() -> argparse.ArgumentParser:
    from jaxgrasp.studies.sweep import grammar
    from jaxgrasp.studies.sweep import run as _lib

    ap = common.parser("sweep", _lib.__doc__)
    ap.epilog = textwrap.fill("valid keys: " + ", ".join(grammar.valid_keys()), width=88)
    grammar.add_arguments(ap)
    cluster.add_arguments(ap)
    return ap


def main(argv: list[str] | None = None) -> int:
    """The command line of :mod:`jaxgrasp.studies.sweep.run`; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    common.setup_logging()
    try:
        me = cluster.initialize(cluster.parse_known(argv))      # before any JAX array
    except cluster.ClusterError as exc:
        return common.bad_input(exc)
    from jaxgrasp.studies.sweep import grammar
    from jaxgrasp.studies.sweep import run as _lib

    ap = _parser()
    try:
        cfg = grammar.from_namespace(ap.parse_intermixed_args(argv))
        if me.num_processes > 1 and cfg.out is None:
            raise grammar.SweepError("several processes: give the folder they share (--out DIR)")
        if me.lead:                        # the others find the folder as the lead prepares it
            _lib.check_output_folder(cfg)
            common.check_folder(cfg.out)
        bases = _lib.load_bases(cfg)     # every scenario loads (and reaches its path) before any solve
    except common.INPUT_ERRORS as exc:
        if me.lead:                        # the others wait for the lead's word: give it
            me.send("work", {"error": common.one_line(exc)})
        return common.bad_input(exc)
    from jaxgrasp.runtime.extras import MissingExtra

    try:
        res = _lib.sweep(cfg, bases=bases, cluster=me)
    except (MissingExtra, grammar.SweepError) as exc:   # no [reference] extra for solver=casadi; another sweep's folder
        return common.bad_input(exc)
    except OSError as exc:          # an output folder or file that cannot be written
        return common.cannot_write(exc.filename, exc)
    if not me.lead:
        print(f"process {me.process_id} of {me.num_processes}: its share is in {res['out']}/chunks; "
              "process 0 wrote the results")
        return common.OK
    n_ok = sum(r["status"] == "converged" for r in res["rows"])
    print(f"{n_ok}/{len(res['rows'])} points converged; results in {res['out']}/")
    for name, m in res["min_mu_bound"].items():
        if m is not None:
            print(f"{name}: no plan exists below mu = {m:.4f} (convex bound)")
    for k, m in res["min_mu"].items():
        print(f"minimal feasible mu for {k}: {m:.4f}" if m is not None else f"{k}: every swept mu feasible")
    return common.OK
