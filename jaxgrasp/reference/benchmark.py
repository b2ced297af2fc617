"""Time the reference: every combination built and solved once, and a loop over mu on one
built NLP.

    python -m jaxgrasp.reference [--out FILE] [--N 100] [--substeps 1,4] [--scenarios ...]
        [--formulations reduced,full] [--variants const,vary] [--mu-sweep lo:hi:n]

(``python -m jaxgrasp.reference`` is the same command.)
"""

from __future__ import annotations

import time


from jaxgrasp.runtime.extras import require
from jaxgrasp.reference.build import build_casadi_ocp
from jaxgrasp.reference.layout import FORMULATIONS, VARIANTS
from jaxgrasp.reference.solve import solve_casadi

ca = require("casadi", "reference", "jaxgrasp.reference (the IPOPT reference)")


def benchmark(names=("3D1", "3D2", "6D1", "6D2"), variants=VARIANTS, formulations=FORMULATIONS,
              substeps=(1, 4), N: int = 100, verbose: bool = True) -> dict:
    """Build and solve every combination once; rows of status, t_e, objective, f_p,
    iterations, build and solve times (s), with the machine's load for context."""
    import os
    import platform
    from jaxgrasp.model.scenario import bundled_path, load_scenario

    rows = []
    for name in names:
        scn = load_scenario(bundled_path(name))
        for form in formulations:
            for M in substeps:
                for var in variants:
                    ocp = build_casadi_ocp(scn, var, form, N, M)
                    sol = solve_casadi(scn, var, form, N, M, built=ocp)
                    row = dict(
                        scenario=name, variant=var, formulation=form, N=N, substeps=M,
                        status=sol.status, message=sol.message, t_e=sol.t_e,
                        objective=sol.objective, fp0=float(sol.x[0, 1]),
                        fp_max=float(sol.x[:, 1].max()),
                        iterations=sol.iterations, solve_time_s=sol.solve_time_s,
                        build_time_s=sol.build_time_s, max_violation=sol.max_violation,
                        n_w=ocp.layout.n_w, n_g=ocp.layout.n_g,
                        load_avg_1min=os.getloadavg()[0],
                    )
                    rows.append(row)
                    if verbose:
                        print(f"{name} {var:5s} {form:7s} M={M} {sol.status:10s} "
                              f"t_e={sol.t_e:.4f} J={sol.objective:.3f} "
                              f"fp0={row['fp0']:.2f} it={sol.iterations:4d} "
                              f"solve={sol.solve_time_s:6.2f}s build={sol.build_time_s:5.2f}s",
                              flush=True)
    return dict(
        solver="casadi " + ca.__version__ + " / IPOPT (MUMPS), jaxgrasp.reference",
        machine=dict(platform=platform.platform(), cpu_count=os.cpu_count(),
                     processor=platform.processor()),
        tol=1e-8, eps=1e-3, rows=rows,
    )


def mu_sweep(scn, mus, variant: str = "const", formulation: str = "reduced", N: int = 100,
             substeps: int = 1, warm: bool = False) -> dict:
    """Solve for every mu in ``mus`` with one built NLP (cold starts from the deterministic
    guess, or ``warm``: each from the previous converged solution). Times in s."""
    t0 = time.perf_counter()
    ocp = build_casadi_ocp(scn, variant, formulation, N, substeps)
    t_build = time.perf_counter() - t0
    rows, prev = [], None
    t0 = time.perf_counter()
    for mu in mus:
        sol = solve_casadi(scn.replace(mu=float(mu)), variant, formulation, N, substeps,
                           built=ocp, warm_start=prev if warm else None)
        rows.append(dict(mu=float(mu), status=sol.status, t_e=sol.t_e,
                         objective=sol.objective, fp0=float(sol.x[0, 1]),
                         iterations=sol.iterations, solve_time_s=sol.solve_time_s))
        if sol.status == "converged":
            prev = sol
    total = time.perf_counter() - t0
    return dict(scenario=scn.name, variant=variant, formulation=formulation, N=N,
                substeps=substeps, warm=warm, build_time_s=t_build, total_time_s=total,
                n_converged=sum(r["status"] == "converged" for r in rows), rows=rows)
