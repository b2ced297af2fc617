"""``python -m jaxgrasp.reference``: the command line of :mod:`jaxgrasp.reference.benchmark`."""

from __future__ import annotations

import numpy as np
from jaxgrasp.reference.benchmark import benchmark, mu_sweep


def main(argv: list[str] | None = None) -> int:
    """The command line above; returns the exit code."""
    import argparse
    import json

    ap = argparse.ArgumentParser(prog="python -m jaxgrasp.reference", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="JSON file for the table")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--substeps", default="1,4")
    ap.add_argument("--scenarios", default="3D1,3D2,6D1,6D2")
    ap.add_argument("--formulations", default="reduced,full")
    ap.add_argument("--variants", default="const,vary")
    ap.add_argument("--mu-sweep", default=None,
                    help="lo:hi:n, e.g. 0.3:0.8:64: also time a mu loop on the first scenario")
    a = ap.parse_args(argv)
    res = benchmark(tuple(a.scenarios.split(",")), tuple(a.variants.split(",")),
                    tuple(a.formulations.split(",")),
                    tuple(int(m) for m in a.substeps.split(",")), a.N)
    if a.mu_sweep:
        from jaxgrasp.model.scenario import bundled_path, load_scenario

        from jaxgrasp.studies.sweep.grammar import parse_values

        mus = np.asarray(parse_values("--mu-sweep", a.mu_sweep))
        scn0 = load_scenario(bundled_path(a.scenarios.split(",")[0]))
        res["mu_sweep"] = []
        for var in a.variants.split(","):
            for warm in (False, True):
                sw = mu_sweep(scn0, mus, var, "reduced", a.N, 1, warm=warm)
                print(f"mu sweep {var} warm={warm}: {sw['n_converged']}/{len(mus)} converged, "
                      f"{sw['total_time_s']:.2f} s total (build {sw['build_time_s']:.2f} s)",
                      flush=True)
                res["mu_sweep"].append(sw)
    if a.out:
        from jaxgrasp.ocp.outcome import json_safe

        with open(a.out, "w") as fh:       # a certified-infeasible row has no t_e: null, not NaN
            json.dump(json_safe(res), fh, indent=1, allow_nan=False)
    return 0
