"""One plan type for every back end: :class:`Plan`, and its JSON (``to_json`` / ``from_json``).

The JAX solver's results (:meth:`jaxgrasp.planning.planner.Solution.to_plan`), the CasADi reference's
(:meth:`jaxgrasp.reference.CasadiSolution.to_plan`), the sweep's points, the rollout's input
(:func:`jaxgrasp.sim.as_plan`) and the plan files of ``python -m jaxgrasp.solve --json`` and
the campaign are all a :class:`Plan`; :meth:`Plan.to_json` is the plan JSON (its keys those
of the files written before the type existed, so those still load). The back ends keep their
own results (the solver's pytree ``Solution`` with its multipliers, IPOPT's with its raw
decision vector for warm starts) and hand a Plan to everything that does not care which
back end made it. Statuses are one vocabulary, :class:`PlanStatus`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

import jax
import numpy as np

from jaxgrasp.ocp.problem import OCPOptions


class PlanStatus(str, enum.Enum):
    """How a plan ended: the JAX solver's :class:`jaxgrasp.nlp.Status` names, and the few
    outcomes only IPOPT or the fine-grid check reach. The values are the JSON labels."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    INFEASIBLE = "infeasible"
    NONFINITE = "nonfinite"
    TIME_LIMIT = "time_limit"
    """IPOPT stopped by its time limit (the JAX solver's compiled loop cannot watch a clock)."""
    FAILED = "failed"
    """IPOPT returned another status (restoration failure, invalid numbers, ...)."""
    CONVERGED_UNVERIFIED = "converged_unverified"
    """converged at the constraint points, but the fine-grid re-check fails (:mod:`jaxgrasp.ocp.outcome`)."""
    CONVERGED_SAMPLED = "converged_sampled"
    """converged and within the fine-grid check, but its certificate (bounds over the whole motion,
    :mod:`jaxgrasp.ocp.certify`) does not hold."""

    @classmethod
    def of(cls, status) -> "PlanStatus":
        """The member of the same name as a :class:`jaxgrasp.nlp.Status`."""
        return cls[status.name]


STATUSES = frozenset(s.value for s in PlanStatus)
"""Every status label a plan may carry."""

METRIC_KEYS = ("t_e", "objective", "f_p0", "f_p_max", "f_p_mean", "max_speed", "max_accel",
               "max_omega", "max_omega_dot", "max_joint_speed_ratio")
"""The fine-grid metrics of a plan (:class:`jaxgrasp.ocp.verify.Verification` ``metrics``), Tables 1-2."""

NODE_KEYS = ("s", "f_p", "s_dot", "fp_dot", "s_ddot", "fp_ddot")
"""JSON keys of the node-state columns x[:, 0..5], in order."""

MOTION_KEYS = ("t", *NODE_KEYS, "u")
"""JSON keys of a plan's motion: node times, node states, jerks."""

_RECORD_KEYS = {"scenario", "source", "solver", "jaxgrasp", "variant", "formulation", "N",
                "constraint_points", "status", "message", "violations", "iterations", "solve_time_s",
                "compile_time_s", "t", "q_left", "q_right", "u", "solver_options", *METRIC_KEYS, *NODE_KEYS}
"""JSON keys that map to Plan fields; any other key is kept in ``details``."""


@dataclasses.dataclass(frozen=True)
class Plan:
    """A plan: the motion (t_e, node states, jerks), who made it for what, how it ended.

    As a JAX pytree its leaves are ``t_e``, ``x``, ``u`` and ``joints``, and every other field
    is static: to pass through ``jit`` those must be hashable, so a rollout runs
    :meth:`motion` (the motion alone, the rest at its defaults, one compilation per N). A plan with no motion (a
    certified-infeasible problem) has ``x`` and ``u`` None and ``t_e`` NaN.
    """

    t_e: Any
    """s, motion time (NaN when there is no plan)."""
    x: Any
    """(N + 1, 6 or 18) node states [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot (, q_l, q_r)] in
    m-free path units (s in [0, 1]), N, rad; or None."""
    u: Any
    """(N, 2) piecewise-constant jerks [s''' (1/s^3), f_p''' (N/s^3)]; or None."""
    objective: float | None = None
    """cost integral of 1 + k1 f_p + k2 u'u (29a), SI."""
    scenario: str = ""
    """name of the scenario it was planned for."""
    source: str = ""
    """the scenario's file."""
    solver: str = ""
    """'jax' or 'casadi'."""
    options: OCPOptions | None = None
    """the transcription it was planned with."""
    status: str | None = None
    """a :class:`PlanStatus` value; None when the record does not say."""
    message: str = ""
    """the back end's one-line explanation of the status."""
    iterations: int = 0
    """Newton steps (JAX) or IPOPT iterations."""
    solve_time_s: float = 0.0
    """s, the solve."""
    compile_time_s: float = 0.0
    """s, compilation (JAX) or the NLP's build (CasADi)."""
    joints: np.ndarray | None = None
    """(N + 1, 12) rad, joint angles [q_left, q_right] at the nodes (IK for reduced plans)."""
    metrics: dict[str, float] | None = None
    """the fine-grid metrics of :data:`METRIC_KEYS`, once checked."""
    violations: dict[str, float] | None = None
    """the fine-grid violation of each constraint group (>= 0), once checked."""
    solver_options: dict[str, Any] | None = None
    """{"ocp": the OCPOptions, "solver": the solver's settings}, as JSON."""
    provenance: dict[str, Any] | None = None
    """the code that made it (:func:`jaxgrasp.runtime.provenance.provenance`); to_json fills it when None."""
    details: dict[str, Any] | None = None
    """the back end's other JSON keys (phase, residuals, certificate, bound), written as they are."""

    def __post_init__(self):
        if self.status is not None and self.status not in STATUSES:
            raise ValueError(f"plan: status {self.status!r} is not one of {sorted(STATUSES)}")

    @property
    def N(self) -> int:
        """Intervals."""
        return int(np.shape(self.u)[0]) if self.u is not None else int(self.options.N)

    @property
    def converged(self) -> bool:
        return self.status == PlanStatus.CONVERGED.value

    # ---- making plans -----------------------------------------------------------------

    @classmethod
    def from_solution(cls, sol, cfg=None, *, solve_time_s: float = 0.0, compile_time_s: float = 0.0) -> "Plan":
        """The plan of an unbatched :class:`jaxgrasp.planning.planner.Solution` (``cfg``: its
        SolverConfig, recorded in ``solver_options``)."""
        scn, opts, res = sol.params.scn, sol.options, sol.residuals
        solver_options = None if cfg is None else {"ocp": dataclasses.asdict(opts), "solver": dataclasses.asdict(cfg)}
        details = {"phase": "pbm" if bool(sol.pbm) else "phr", "outer_iterations": int(sol.outer_iterations),
                   "inner_iterations": int(sol.inner_iterations),
                   "residuals": {"primal": float(res.primal), "dual": float(res.dual), "compl": float(res.compl)}}
        return cls(t_e=float(sol.t_e), x=np.asarray(sol.x), u=np.asarray(sol.u), objective=float(sol.objective),
                   scenario=scn.name, source=scn.source, solver="jax", options=opts,
                   status=PlanStatus.of(sol.status_enum).value, message=sol.message,
                   iterations=int(sol.inner_iterations), solve_time_s=float(solve_time_s),
                   compile_time_s=float(compile_time_s), solver_options=solver_options, details=details)

    @classmethod
    def certified(cls, scn, opts: OCPOptions, solver: str, cert, solve_time_s: float = 0.0) -> "Plan":
        """The record of a problem the static certificate proves infeasible: no motion."""
        from jaxgrasp.ocp.outcome import certified_record

        return cls(t_e=math.nan, x=None, u=None, scenario=scn.name, source=scn.source, solver=solver,
                   options=opts, status=PlanStatus.INFEASIBLE.value, message=cert.reason,
                   solve_time_s=float(solve_time_s),
                   details={"certificate": certified_record(scn, opts, solver, cert)["certificate"]})

    def checked(self, scn, n_samples: int = 4001):
        """(this plan with its fine-grid metrics, violations and joint angles, the
        :class:`jaxgrasp.ocp.verify.Verification`) on ``scn``."""
        from jaxgrasp.ocp.verify import verify_plan

        ver = verify_plan(scn, self.options, self.t_e, self.x, self.u, self.objective, n_samples)
        joints = self.joints if self.joints is not None else joint_angles(scn, self.options, self.x)
        return self.with_verification(ver, joints=joints), ver

    def with_verification(self, ver, joints: np.ndarray | None = None) -> "Plan":
        """This plan with the metrics and violations of ``ver`` (and ``joints`` if given), and
        its certificate (``details["certificate"]``, the plan JSON's key) when ``ver`` has one."""
        details = self.details
        if getattr(ver, "certificate", None) is not None:
            details = {**(details or {}), "certificate": ver.certificate.to_json()}
        return dataclasses.replace(self, metrics=dict(ver.metrics), violations=dict(ver.violations),
                                   joints=self.joints if joints is None else joints, details=details)

    def motion(self) -> "Plan":
        """The motion alone, t_e, x[:, :6] and u as JAX arrays: what a rollout runs."""
        import jax.numpy as jnp

        return Plan(t_e=jnp.asarray(self.t_e), x=jnp.asarray(self.x)[:, :6], u=jnp.asarray(self.u))

    # ---- JSON -------------------------------------------------------------------------

    def to_json(self) -> dict[str, Any]:
        """The plan JSON object (NaN stays NaN: :func:`jaxgrasp.ocp.outcome.json_safe` before writing)."""
        from jaxgrasp.runtime.provenance import provenance

        opts = self.options or OCPOptions(N=self.N)
        rec: dict[str, Any] = {
            "scenario": self.scenario, "source": self.source, "solver": self.solver,
            "jaxgrasp": self.provenance if self.provenance is not None else provenance(),
            "variant": opts.variant, "formulation": opts.formulation, "N": opts.N,
            "constraint_points": opts.constraint_points, "status": self.status, "message": self.message,
        }
        if self.metrics is not None:
            rec.update(self.metrics)
        elif self.x is not None:
            rec.update(t_e=float(self.t_e), objective=_float(self.objective))
        if self.violations is not None:
            rec["violations"] = dict(self.violations)
        if self.x is not None:
            x, u, N = np.asarray(self.x), np.asarray(self.u), self.N
            rec.update(iterations=int(self.iterations), solve_time_s=float(self.solve_time_s),
                       compile_time_s=float(self.compile_time_s),
                       t=(float(self.t_e) * np.arange(N + 1) / N).tolist(),
                       **{k: x[:, i].tolist() for k, i in zip(("s", "s_dot", "s_ddot", "f_p", "fp_dot", "fp_ddot"),
                                                              (0, 2, 4, 1, 3, 5))})
            if self.joints is not None:
                q = np.asarray(self.joints)
                rec.update(q_left=q[:, :6].tolist(), q_right=q[:, 6:].tolist())
            rec["u"] = u.tolist()
        if self.solver_options is not None:
            rec["solver_options"] = self.solver_options
        rec.update(self.details or {})
        return rec

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> "Plan":
        """The plan of a plan JSON object; ValueError naming what is malformed. A record
        without the node series (a certified-infeasible problem) gives a plan without motion."""
        present = [k for k in MOTION_KEYS if k in obj]
        x = u = joints = None
        t_e = _float(obj.get("t_e"))
        if present:
            missing = [k for k in MOTION_KEYS if k not in obj]
            if missing:
                raise ValueError(f"plan: missing keys {missing}")
            cols = [_numbers(obj, k, 1) for k in NODE_KEYS]
            if len({c.shape for c in cols}) > 1:
                raise ValueError(f"plan: the node series {', '.join(NODE_KEYS)} differ in length "
                                 f"({', '.join(str(c.size) for c in cols)})")
            x = np.stack(cols, -1)
            u = _numbers(obj, "u", 2)
            if obj.get("t_e") is not None:
                t_e = float(_numbers(obj, "t_e", 0))
            else:
                t = _numbers(obj, "t", 1)
                if t.size == 0:
                    raise ValueError("plan: t is empty")
                t_e = float(t[-1])
            check_motion(t_e, x, u, finite=False)
            if "q_left" in obj and "q_right" in obj:
                joints = np.concatenate([_numbers(obj, "q_left", 2).reshape(-1, 6),
                                         _numbers(obj, "q_right", 2).reshape(-1, 6)], -1)
                if obj.get("formulation") == "full":
                    x = np.concatenate([x, joints], -1)
        so = obj.get("solver_options")
        if isinstance(so, dict) and isinstance(so.get("ocp"), dict):
            known = {f.name for f in dataclasses.fields(OCPOptions)}
            opts = OCPOptions(**{k: v for k, v in so["ocp"].items() if k in known})
        else:
            opts = OCPOptions(**{k: obj[k] for k in ("variant", "formulation", "N", "constraint_points") if k in obj},
                              **({} if "N" in obj or u is None else {"N": int(u.shape[0])}))
        metrics = {k: obj[k] for k in METRIC_KEYS if k in obj} if "violations" in obj else None
        details = {k: v for k, v in obj.items() if k not in _RECORD_KEYS}
        return cls(t_e=t_e, x=x, u=u, objective=None if obj.get("objective") is None else _float(obj["objective"]), scenario=obj.get("scenario", ""),
                   source=obj.get("source", ""), solver=obj.get("solver", ""), options=opts,
                   status=obj.get("status"), message=obj.get("message", ""),
                   iterations=int(obj.get("iterations", 0)), solve_time_s=float(obj.get("solve_time_s", 0.0)),
                   compile_time_s=float(obj.get("compile_time_s", 0.0)), joints=joints, metrics=metrics,
                   violations=obj.get("violations"), solver_options=so, provenance=obj.get("jaxgrasp"),
                   details=details or None)


_LEAVES = ("t_e", "x", "u", "joints")
"""The array fields: a Plan's pytree leaves (None, an empty subtree, where absent)."""
jax.tree_util.register_dataclass(
    Plan, data_fields=list(_LEAVES), meta_fields=[f.name for f in dataclasses.fields(Plan) if f.name not in _LEAVES])


def _float(v) -> float:
    """``v`` as a float, None (JSON null) as NaN."""
    return math.nan if v is None else float(v)


def check_motion(t_e: float, x: np.ndarray, u: np.ndarray, finite: bool = True) -> None:
    """ValueError unless x is (N + 1, >= 6) and u (N, 2) with N >= 1 (and, with ``finite``,
    all finite and t_e > 0: what a rollout can run)."""
    if u.ndim != 2 or u.shape[1] != 2 or u.shape[0] < 1 or x.ndim != 2 or x.shape[0] != u.shape[0] + 1 \
            or x.shape[1] < 6:
        raise ValueError(f"plan: x must be (N + 1, 6) and u (N, 2) with N >= 1, got {x.shape} and {u.shape}")
    if finite and not (np.isfinite(t_e) and t_e > 0 and np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        raise ValueError(f"plan: non-finite values or t_e <= 0 (t_e = {t_e})")


def _numbers(obj: dict, key: str, ndim: int) -> np.ndarray:
    """obj[key] as a float array of ``ndim`` dimensions (numbers only, no strings or bools)."""
    def ok(v, d):
        if d == 0:
            return isinstance(v, (int, float)) and not isinstance(v, bool)
        return isinstance(v, list) and all(ok(e, d - 1) for e in v)

    v = obj[key]
    if not ok(v, ndim) or (ndim == 2 and len({len(r) for r in v}) > 1):
        raise ValueError(f"plan: {key} must be {'a number' if ndim == 0 else f'a {ndim}-D list of numbers'}")
    return np.asarray(v, dtype=float).reshape(-1, 2) if ndim == 2 and not v else np.asarray(v, dtype=float)


def joint_angles(scn, opts: OCPOptions, x) -> np.ndarray:
    """(N + 1, 12) rad, [q_left, q_right] at the nodes: the states (full) or the IK at s (reduced)."""
    x = np.asarray(x)
    if opts.formulation == "full":
        return x[:, 6:18]
    from jaxgrasp.model import arms

    return arms.joint_angles_at(scn, np.clip(x[:, 0], 0.0, 1.0))


__all__ = ["Plan", "PlanStatus", "STATUSES", "METRIC_KEYS", "MOTION_KEYS", "NODE_KEYS", "check_motion", "joint_angles"]
