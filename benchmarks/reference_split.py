"""Same behaviour of the CasADi reference across its split into ``jaxgrasp.reference``.

    PYTHONPATH=TREE python benchmarks/reference_split.py OUT.json

Solves the eight campaign cases (3D1 3D2 6D1 6D2 x const/vary, reduced, N = 100, 4
constraint points) with whatever ``jaxgrasp.reference`` the tree on PYTHONPATH holds and
writes IPOPT's iteration count, the objective and t_e (as ``repr`` floats, all digits), the
NLP's sizes and the wall times: run once on the tree before the change and once after, then
compare (``--compare BEFORE.json AFTER.json`` prints the table of
benchmarks/results/reference_split.md).
"""

from __future__ import annotations

import json
import sys
import time

CASES = [(n, v) for n in ("3D1", "3D2", "6D1", "6D2") for v in ("const", "vary")]


def run(out: str) -> None:
    """Solve the eight cases and write their numbers to ``out``."""
    import jaxgrasp  # noqa: F401  (float64)
    from jaxgrasp import reference as casadi_ref
    from jaxgrasp.model import arms
    from jaxgrasp.model.scenario import bundled_path, load_scenario

    rows = []
    for name, variant in CASES:
        scn = arms.resolve_ik(load_scenario(bundled_path(name)))
        t0 = time.perf_counter()
        built = casadi_ref.build_casadi_ocp(scn, variant, "reduced", 100, 4)
        sol = casadi_ref.solve_casadi(scn, variant, "reduced", 100, 4, built=built)
        layout = built.layout
        n_w, n_g = (layout["n_w"], layout["n_g"]) if isinstance(layout, dict) else (layout.n_w, layout.n_g)
        rows.append(dict(scenario=name, variant=variant, status=sol.status, iterations=sol.iterations,
                         objective=repr(float(sol.objective)), t_e=repr(float(sol.t_e)), n_w=n_w, n_g=n_g,
                         build_s=sol.build_time_s, solve_s=sol.solve_time_s, wall_s=time.perf_counter() - t0))
        print(rows[-1], flush=True)
    with open(out, "w") as fh:
        json.dump({"module": casadi_ref.__file__, "rows": rows}, fh, indent=1)


def compare(before: str, after: str) -> None:
    """Print the markdown table of the two runs (iterations, objectives, relative differences)."""
    b, a = (json.load(open(p))["rows"] for p in (before, after))
    print("| case | status | iterations before / after | objective before | objective after | rel. diff | t_e rel. diff | n_w, n_g |")
    print("|---|---|---|---|---|---|---|---|")
    for rb, ra in zip(b, a):
        jb, ja, tb, ta = (float(r[k]) for r, k in ((rb, "objective"), (ra, "objective"), (rb, "t_e"), (ra, "t_e")))
        print(f"| {rb['scenario']} {rb['variant']} | {rb['status']} / {ra['status']} | {rb['iterations']} / "
              f"{ra['iterations']} | {rb['objective']} | {ra['objective']} | {abs(ja - jb) / abs(jb):.1e} | "
              f"{abs(ta - tb) / abs(tb):.1e} | {rb['n_w']}, {rb['n_g']} / {ra['n_w']}, {ra['n_g']} |")


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        run(sys.argv[1])
