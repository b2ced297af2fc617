"""What the command line and studies read off the differentiable plan: the scenario fields\nnamed as the sweep names them, derivatives of the plan's figures in them (implicit, at the\nKKT point), the degenerate rows of the active set, and the JSON record and table of\n``python -m jaxgrasp.solve --sensitivity``."""

from __future__ import annotations
import dataclasses
import functools
from typing import Any
import jax
import jax.numpy as jnp
import numpy as np
from jaxgrasp.model import friction
from jaxgrasp.ocp import problem
from jaxgrasp.nlp import implicit
from jaxgrasp.nlp.implicit import ImplicitConfig
from jaxgrasp.ocp.problem import N_JOINT, N_NOSLIP, OCPOptions, Params, Scales
from jaxgrasp.model.scenario import NUMERIC_FIELDS, Scenario
from jaxgrasp.nlp import SolverConfig, Status
from jaxgrasp.planning.sensitivity import PlanPoint, _figures, _fixed_and_data, _float_leaves, check_options, numeric, plan_point, solver_params, with_numeric


STATIC_NAMES = ("N", "degree", "constraint_points", "points", "variant", "formulation", "feature_pieces",
                "eps", "n_ctrl", "ik_branch", "ik_wrap", "name", "source", "has_seeds", "ik_resolved")
"""Names that are static (they fix the problem's shape or are discrete): no derivative."""


PATH_FIELDS = ("position", "euler_xyz")


def field_index(name: str, scn: Scenario) -> tuple[str, tuple[int, ...] | None]:
    """(field, index or None = every entry moved together) of a sweep-style name; ValueError
    with a one-line message naming the field when it is not a differentiable numeric field."""
    parts = name.split(".")
    if parts[0] in STATIC_NAMES:
        raise ValueError(f"{name}: a static field (it fixes the problem's shape or is a discrete "
                         "choice): no derivative")
    if parts[0] == "path":
        if len(parts) != 4 or parts[1] not in PATH_FIELDS or not (parts[2].isdigit() and parts[3].isdigit()):
            raise ValueError(f"{name}: expected path.position.I.J or path.euler_xyz.I.J (control point I, "
                             "coordinate J)")
        i, j = int(parts[2]), int(parts[3])
        if i >= scn.n_ctrl or j > 2:
            raise ValueError(f"{name}: control point {i}, coordinate {j} out of range (the path has "
                             f"{scn.n_ctrl} control points, coordinates 0-2)")
        return parts[1], (i, j)
    field = parts[0]
    if field not in NUMERIC_FIELDS or field in PATH_FIELDS or field in ("q0_left", "q0_right"):
        valid = [f for f in NUMERIC_FIELDS if f not in PATH_FIELDS + ("q0_left", "q0_right")]
        raise ValueError(f"{name}: unknown field (valid: {', '.join(valid)}, with .I for an entry of a "
                         "vector field, and path.position.I.J, path.euler_xyz.I.J)")
    shape = np.shape(getattr(scn, field))
    if len(parts) == 1:
        return field, None
    if len(parts) != 2 or not parts[1].isdigit() or len(shape) != 1 or int(parts[1]) >= shape[0]:
        raise ValueError(f"{name}: {field} has shape {shape}: expected {field}"
                         + (f" or {field}.I with I in 0..{shape[0] - 1}" if len(shape) == 1 else ""))
    return field, (int(parts[1]),)


def parse_fields(text: str, scn: Scenario, opts: OCPOptions | None = None) -> list[str]:
    """The comma-separated names of ``--sensitivity``, each checked (:func:`field_index`), and
    the options (:func:`check_options`)."""
    if opts is not None:
        check_options(opts)
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise ValueError("--sensitivity: no field given")
    for nm in names:
        field_index(nm, scn)
    return names


def contract(grad: dict[str, Any], name: str, scn: Scenario) -> float:
    """The derivative along one named field from a gradient over every numeric field (an
    unindexed vector field: all its entries moved together, as the sweep sets them)."""
    field, idx = field_index(name, scn)
    g = np.asarray(grad[field])
    return float(np.sum(g) if idx is None else g[idx])


FIGURES = ("t_e", "objective", "f_p0", "f_p_max")
"""The scalar figures whose gradients :func:`gradients_at` returns."""


def params_tangent(prm: Params, fields: dict[str, Any]) -> Params:
    """A tangent of the solver's parameters that moves only scenario fields the feature table
    does not read (mu, safety, pad_radius, qdot_max, fp bounds, jerk bounds, k1, k2): the
    table's tangent is zero, so no derivative of the IK is traced."""
    def zero(x):
        x = jnp.asarray(x)
        if jnp.issubdtype(x.dtype, jnp.inexact):
            return jnp.zeros_like(x)
        return np.zeros(x.shape, jax.dtypes.float0)

    dprm = jax.tree_util.tree_map(zero, prm)
    scn_t = dataclasses.replace(dprm.scn, **{k: jnp.broadcast_to(jnp.asarray(v, jnp.float64),
                                                                  jnp.shape(getattr(prm.scn, k)))
                                             for k, v in fields.items()})
    return dataclasses.replace(dprm, scn=scn_t)


def _params_of(scn: Scenario, opts: OCPOptions, scales: Scales):
    """(numeric fields -> solver parameters) at ``scn``, the function the gradient pulls back."""
    def prm_of(num):
        return solver_params(with_numeric(scn, num), opts, scales)

    return prm_of


def gradient_arrays(scn: Scenario, point: PlanPoint, opts: OCPOptions, icfg: ImplicitConfig = ImplicitConfig()):
    """(values of FIGURES, their gradients over every numeric field (a dict of (4, ...) arrays),
    the envelope gradient of J, the degeneracy arrays): traceable.

    The figures are pulled back to the solver's parameters first (one transposed KKT solve per
    figure, vmapped), the envelope's ∂L/∂(parameters) joins them, and the five cotangents go
    through one vmapped pullback of the parameters (the feature table's reverse pass) together.
    """
    check_options(opts)
    nlp = problem.build_nlp(opts)
    fixed, data = _fixed_and_data(opts)
    prm_of = _params_of(scn, opts, point.scales)
    prm, prm_pull = jax.vjp(prm_of, numeric(scn))
    sg = jax.lax.stop_gradient
    prm0 = sg(prm)
    active = implicit.active_set(nlp, point.w, point.p, point.mult, data, prm0, icfg.degenerate_tol)
    mult = implicit.active_multipliers(point.mult, active)

    floats, merge, cot_merge = _float_leaves(prm0)

    def figs(fl):
        prm_ = merge(fl)
        w, p = implicit.implicit_point(nlp, point.w, point.p, point.mult, point.status, fixed, data, prm_, active,
                                       icfg)
        out = _figures(nlp, w, p, prm_, opts, point.status)
        return jnp.stack([getattr(out, k) for k in FIGURES])

    vals, pull = jax.vjp(figs, floats)
    cot = jax.vmap(pull)(jnp.eye(len(FIGURES), dtype=vals.dtype))[0]
    env = jax.grad(lambda fl: implicit.lagrangian(nlp, point.w, point.p, mult, data, merge(fl)))(floats)
    env = [e * point.scales.J0 for e in env]
    both = [jnp.concatenate([c, e[None]]) for c, e in zip(cot, env)]
    grads = jax.vmap(lambda fl: prm_pull(cot_merge(fl))[0])(both)
    env_g = jax.tree_util.tree_map(lambda g: g[-1], grads)
    grads = jax.tree_util.tree_map(lambda g: g[:-1], grads)
    deg = _degeneracy(nlp, scn, point, opts, icfg, prm0, active, mult, fixed, data)
    return vals, grads, env_g, deg


def _degeneracy(nlp, scn, point, opts, icfg, prm, active, mult, fixed, data):
    kind, k, i, margin = active.worst()
    # the structured solve's accuracy along one direction (mu): the residual the report gives
    dprm = params_tangent(prm, {"mu": 1.0})
    res = implicit.tangent_residual(nlp, point.w, point.p, mult, fixed, data, prm, active, dprm, icfg)
    return dict(count=active.n_degenerate, active=active.n_active, kind=kind, stage=k, row=i, margin=margin,
                kkt_residual=res)


def degeneracy_arrays(scn: Scenario, point: PlanPoint, opts: OCPOptions, icfg: ImplicitConfig = ImplicitConfig()):
    """(n_degenerate, n_active, kind, stage, row, margin, KKT residual along mu): the degeneracy
    report's numbers and the relative residual of the structured KKT solve (traceable)."""
    nlp = problem.build_nlp(opts)
    fixed, data = _fixed_and_data(opts)
    prm = jax.lax.stop_gradient(solver_params(scn, opts, point.scales))
    active = implicit.active_set(nlp, point.w, point.p, point.mult, data, prm, icfg.degenerate_tol)
    mult = implicit.active_multipliers(point.mult, active)
    return _degeneracy(nlp, scn, point, opts, icfg, prm, active, mult, fixed, data)


@functools.lru_cache(maxsize=None)
def _gradient_program(opts: OCPOptions):
    return jax.jit(lambda scn, point, icfg: gradient_arrays(scn, point, opts, icfg))


def row_name(opts: OCPOptions, kind: int, stage: int, row: int) -> dict[str, Any]:
    """Name and place of an inequality row of the OCP: which constraint (no-slip row of
    :data:`jaxgrasp.model.friction.NO_SLIP_NAMES`, joint_{left,right}_{1..6}_{pos,neg}, jerk_{s,fp}_{pos,neg},
    t_min), at which node and constraint point."""
    if kind != 0:
        return {"row": f"link row {row}", "node": stage, "point": None}
    M = opts.constraint_points
    per = N_NOSLIP + N_JOINT
    if row < M * per:
        j, r = divmod(row, per)
        if r < N_NOSLIP:
            label = friction.NO_SLIP_NAMES[r]
        else:
            q = r - N_NOSLIP
            sign = "pos" if q < 12 else "neg"
            q %= 12
            label = f"joint_{'left' if q < 6 else 'right'}_{q % 6 + 1}_{sign}"
        point = 0 if stage == opts.N else j
        return {"row": label, "node": stage, "point": point, "tau": (stage + point / M) / opts.N}
    r = row - M * per
    labels = ("jerk_s_pos", "jerk_fp_pos", "jerk_s_neg", "jerk_fp_neg", "t_min")
    return {"row": labels[r], "node": stage, "point": None, "tau": stage / opts.N}


def gradients_at(sol, icfg: ImplicitConfig = ImplicitConfig()):
    """(values, gradients, envelope gradient of J, degeneracy arrays) of a solved plan: one
    reverse pass per figure of :data:`FIGURES` over every numeric field, in one program."""
    scn = sol.scenario
    opts = sol.options
    return _gradient_program(opts)(scn.unlabelled(), plan_point(sol), icfg)


def degeneracy(sol, icfg: ImplicitConfig = ImplicitConfig()) -> dict[str, Any]:
    """The degeneracy report of a solved plan (host values)."""
    deg = jax.device_get(_degeneracy_program(sol.scenario.unlabelled(), plan_point(sol), sol.options, icfg))
    return _degeneracy_record(deg, sol, icfg)


_degeneracy_program = jax.jit(degeneracy_arrays, static_argnums=2)


def _degeneracy_record(deg, sol, icfg) -> dict[str, Any]:
    where = row_name(sol.options, int(deg["kind"]), int(deg["stage"]), int(deg["row"]))
    t_e = float(sol.t_e)
    if where.get("tau") is not None:
        where["t"] = where["tau"] * t_e
    return {"count": int(deg["count"]), "tol": float(icfg.degenerate_tol), "active_rows": int(deg["active"]),
            "closest": {**where, "margin": float(deg["margin"])},
            "note": ("derivatives are one-sided (the active set as identified)" if int(deg["count"])
                     else "none: the active set is strict, derivatives are two-sided")}


def sensitivity_record(scn: Scenario, opts: OCPOptions, names: list[str], cfg: SolverConfig = SolverConfig(),
                       icfg: ImplicitConfig = ImplicitConfig(), sol=None) -> dict[str, Any]:
    """The ``"sensitivity"`` key of the command line's JSON: d(figure)/d(field) for each named
    field and figure, the envelope theorem's dJ*/d(field), the degeneracy report, the status."""
    from jaxgrasp.planning.planner import timed_solve

    if sol is None:
        sol, _, _ = timed_solve(scn, opts, cfg)
    vals, grads, env, deg = jax.device_get(gradients_at(sol, icfg))
    out: dict[str, Any] = {}
    for i, fig in enumerate(FIGURES):
        g = {f: np.asarray(v)[i] for f, v in grads.items()}
        out[fig] = {nm: contract(g, nm, scn) for nm in names}
    out["objective_envelope"] = {nm: contract(env, nm, scn) for nm in names}
    out["degenerate"] = _degeneracy_record(deg, sol, icfg)
    out["kkt_residual"] = float(deg["kkt_residual"])
    out["status"] = Status(int(sol.status)).label
    return out


def format_record(rec: dict[str, Any]) -> str:
    """The command line's table of a :func:`sensitivity_record`."""
    names = list(rec["t_e"])
    lines = [f"sensitivity (implicit function theorem at the optimum; status {rec['status']}, "
             f"KKT solve residual {rec['kkt_residual']:.1e}):",
             f"  {'field':<24s} {'dt_e/d':>13s} {'dJ/d':>13s} {'dJ/d envelope':>14s} {'df_p(0)/d':>13s} "
             f"{'df_p,max/d':>13s}"]
    for nm in names:
        lines.append(f"  {nm:<24s} {rec['t_e'][nm]:13.6g} {rec['objective'][nm]:13.6g} "
                     f"{rec['objective_envelope'][nm]:14.6g} {rec['f_p0'][nm]:13.6g} {rec['f_p_max'][nm]:13.6g}")
    d = rec["degenerate"]
    c = d["closest"]
    lines.append(f"  degenerate rows: {d['count']} (tol {d['tol']:g}; {d['active_rows']} active); closest: "
                 f"{c['row']} at node {c['node']}" + (f", point {c['point']}" if c.get("point") is not None else "")
                 + (f" (t = {c['t']:.4g} s)" if c.get("t") is not None else "") + f", margin {c['margin']:.2e}")
    return "\n".join(lines)


__all__ = ["FIGURES", "contract", "degeneracy", "field_index", "format_record", "gradient_arrays", "gradients_at", "params_tangent", "parse_fields", "row_name", "sensitivity_record"]
