"""Shared machinery of the sensitivity tests: tight re-solves, the implicit
gradients at a solved plan, and central finite differences of warm re-solves polished to
the base point's active set. Not a test module (no ``test_`` prefix)."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp.ocp import problem
from jaxgrasp.planning import sensitivity
from jaxgrasp.planning import sensitivity_report
from jaxgrasp.nlp import implicit
from jaxgrasp.nlp.stages import evaluate
from jaxgrasp.planning.planner import timed_solve
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.nlp import SolverConfig, Status

OPTS = OCPOptions(variant="const", N=20, constraint_points=1)
OPTS_VARY = dataclasses.replace(OPTS, variant="vary")
TIGHT = SolverConfig(tol_primal=1e-10, tol_dual=1e-8, tol_compl=1e-10, max_outer=200)
"""Tight tolerances: the finite differences divide the re-solves' error by the step."""
CP = "path.position.2.1"
"""One interior control point coordinate of 3D1 (y of control point 2)."""


def solve(scn, cfg=TIGHT, opts=OPTS):
    sol, _, _ = timed_solve(scn, opts, cfg)
    return sol


def base_point(scn, opts=OPTS):
    sol = solve(scn, opts=opts)
    assert sol.converged, sol.message
    vals, grads, env, deg = jax.device_get(sensitivity_report.gradients_at(sol))
    return scn, sol, vals, grads, env, deg


def implicit_grad(base, fig: str, name: str) -> float:
    scn, _, _, grads, _, _ = base
    i = sensitivity_report.FIGURES.index(fig)
    return sensitivity_report.contract({f: np.asarray(v)[i] for f, v in grads.items()}, name, scn)


def perturbed(scn, name: str, value: float):
    field, idx = sensitivity_report.field_index(name, scn)
    arr = np.array(getattr(scn, field), dtype=float)
    if idx is None:
        arr[...] = value
    else:
        arr[idx] = value
    return scn.replace(**{field: arr})


def value(scn, name):
    field, idx = sensitivity_report.field_index(name, scn)
    arr = np.asarray(getattr(scn, field))
    return float(arr if idx is None else arr[idx])


@functools.lru_cache(maxsize=None)
def warm_program(opts):
    """Re-solve from a solved point (same local optimum; the solver's PHR phase restarts there
    when PBM does not reach the tight tolerance) and return the figures: one program per variant."""
    def run(scn, warm):
        point = sensitivity.solve_point(scn, opts, TIGHT, warm)
        nlp = problem.build_nlp(opts)
        fixed = jnp.asarray(problem.fixed_mask(opts))
        data = jnp.arange(opts.N + 1)
        prm = sensitivity.solver_params(scn, opts, point.scales)
        # the base point's active set, kept: the re-solve polished to its KKT point (the solver's
        # tolerance leaves t_e* uncertain at ~1e-7 s in vary, too coarse for a 1e-4 step)
        active = implicit.active_set(nlp, warm.w, warm.p, warm.mult, data, prm)
        w, p, mult, _ = implicit.newton_polish(nlp, point.w, point.p, point.mult, fixed, data, prm, active)
        r = implicit.kkt_residual(nlp, w, p, mult, data, prm, active)
        res = jnp.max(jnp.stack([jnp.max(jnp.abs(x * m)) for x, m in zip(r, (1.0 - fixed, 1.0, 1.0, 1.0))]))
        _, _, ni, _, li = evaluate(nlp, w, p, data, prm)
        # the active set did not change in the step: inactive rows feasible, active multipliers >= 0
        same = (jnp.all(ni * (1 - active.node_in) <= 1e-9) & jnp.all(mult.node_in * active.node_in >= 0)
                & jnp.all(li * (1 - active.link_in) <= 1e-9))
        out = sensitivity._figures(nlp, w, p, prm, opts, point.status)
        return point.status, res, same, jnp.stack([getattr(out, k) for k in sensitivity_report.FIGURES])

    return jax.jit(run)


STEP_CUTS = 2
"""Times the finite-difference step is cut by 10 when a side's re-solve leaves the base point's
active set (a row whose margin is below the step's effect: 6D2 const's cone_right at node 2,
margin 1.8e-4, switches off at mu - 1e-4)."""


def _side(opts, scn, name: str, x: float, warm):
    status, res, same, figs = jax.device_get(warm_program(opts)(perturbed(scn, name, x).unlabelled(), warm))
    # a re-solve that stops at its iteration limit near the point (3D1 const at com_offset.0 - 1e-5 m
    # does, at these tight tolerances) is accepted only if the Newton polish reaches the KKT point
    assert int(status) in (Status.CONVERGED, Status.MAX_ITERATIONS), (name, x, Status(int(status)).message)
    return float(res) <= 1e-11 and bool(same), (Status(int(status)).label, float(res), bool(same)), figs


def central(base, name: str, rel: float, fig: str):
    """Central difference of ``fig`` in ``name`` with the step rel * max(|x|, 1), cut by 10 (at most
    STEP_CUTS times) while a side's polished re-solve is not at the base point's active set."""
    scn, sol = base[0], base[1]
    warm = sensitivity.plan_point(sol)
    x0 = value(scn, name)
    h = rel * max(abs(x0), 1.0)
    for cut in range(STEP_CUTS + 1):
        sides = [_side(sol.options, scn, name, x0 + sgn * h, warm) for sgn in (1.0, -1.0)]
        if all(ok for ok, _, _ in sides) or cut == STEP_CUTS:
            break
        h /= 10.0
    for sgn, (ok, why, _) in zip((1.0, -1.0), sides):
        assert ok, (name, sgn, h, why)
    i = sensitivity_report.FIGURES.index(fig)
    return (float(sides[0][2][i]) - float(sides[1][2][i])) / (2 * h)


def check_central(base, fig: str, name: str, rel: float, label: str) -> None:
    """Implicit derivative against central differences: relative agreement <= 1e-3, and for a
    derivative that is zero at the optimum (dt_e*/dmu in const: the joint speeds and jerk set
    t_e* there, friction only the one f_p) both within 1e-7 of the figure per unit parameter."""
    fd = central(base, name, rel, fig)
    ift = implicit_grad(base, fig, name)
    scale = abs(float(getattr(base[1], fig)))
    print(f"{label} d{fig}/d{name}: implicit {ift:.10g}, central differences {fd:.10g}, "
          f"relative difference {abs(ift - fd) / max(abs(fd), 1e-300):.2e}")
    assert np.isfinite(ift)
    assert abs(ift - fd) <= 1e-3 * abs(fd) + 1e-7 * scale, (label, fig, name, ift, fd)
