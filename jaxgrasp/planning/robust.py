"""Robust plans: one motion s(t) and one f_p(t) that hold the box at every realisation of an
uncertainty set (:mod:`jaxgrasp.model.uncertainty`), planned by the project's solver and re-checked.

:func:`solve_robust` (1) proves a set infeasible before any NLP when one of its corners
cannot hold the box at rest at an end of the path (the static certificate, naming the
corner); (2) solves the OCP of :mod:`jaxgrasp.ocp.problem` with ``OCPOptions(robust=R)``: the
contact rows of the R worst-case corners vmapped at every constraint point, still one
stage-structured NLP, one solver program per R; (3) re-checks the plan on the fine grid
(:data:`N_SAMPLES` instants, exact norms) at every corner of the whole set and at
``draws`` seeded uniform draws from it (vmapped over the realisations), and reports the
worst violation of each and which corner binds where. A plan that does not converge is
explained where the convex bound (:mod:`jaxgrasp.bound`) certifies a corner infeasible at any
speed.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp.model import arms, friction, path
from jaxgrasp.ocp import outcome
from jaxgrasp.model import uncertainty as rset
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.uncertainty import RobustSet, RobustSpec
from jaxgrasp.model.scenario import Scenario
from jaxgrasp.nlp import SolverConfig
from jaxgrasp.ocp.verify import sample_trajectory

N_SAMPLES = 4001
"""Fine-grid instants of the re-check (those of :func:`jaxgrasp.ocp.verify.verify`)."""
DRAWS = 1000
"""Seeded random realisations re-checked besides the corners."""
FRICTION_TOL = 0.05
"""N, largest fine-grid violation of a contact row that passes (verify.Verification.within's)."""
ACTIVE_TOL = 0.1
"""N, a corner's contact row within this of its bound counts as binding in the report."""
GROUPS = ("normal_force", "friction_cone", "torsion", "fp_bounds")
"""The no-slip groups of :data:`jaxgrasp.ocp.verify.VIOLATION_UNITS` re-checked per realisation."""
_CHUNK = 64
"""Realisations per vmapped chunk of the fine-grid re-check (bounds its memory)."""


def _grid_one(scn: Scenario, motion, fp, mu, m, e, r):
    """Group maxima (4,) of one realisation's no-slip rows and its worst contact row (n,)."""
    sc = dataclasses.replace(scn, mu=mu, mass=m, com_offset=e, pad_radius=r)
    ns = friction.no_slip_from_motion(sc, motion, fp, eps=0.0)
    groups = jnp.stack([jnp.max(ns[:, 0:2]), jnp.max(ns[:, 2:4]), jnp.max(ns[:, 4:8]), jnp.max(ns[:, 8:10])])
    return jnp.maximum(groups, 0.0), jnp.max(ns[:, : friction.N_SLIP], -1), jnp.argmax(ns[:, : friction.N_SLIP], -1)


@functools.partial(jax.jit, static_argnames=("n_samples", "profile"))
def fine_grid(scn: Scenario, rs: RobustSet, t_e, x, u, n_samples: int = N_SAMPLES, profile: bool = False):
    """The plan's no-slip rows on the fine grid at every realisation of ``rs``: group maxima
    (R, 4) (>= 0, N) and, with ``profile``, each realisation's worst contact row (R, n) and its
    index (R, n), with the instants (n,). The motion is sampled once; the realisations go
    through vmapped chunks of :data:`_CHUNK`."""
    t = jnp.linspace(0.0, t_e, n_samples)
    xs = sample_trajectory(t_e, x, u, t)
    s, fp, sd, sdd = jnp.clip(xs[:, 0], 0.0, 1.0), xs[:, 1], xs[:, 2], xs[:, 4]
    motion = path.object_motion(scn, s, sd, sdd)

    def one(args):
        g, w, i = _grid_one(scn, motion, fp, *args)
        return (g, w, i) if profile else (g, None, None)

    g, w, i = jax.lax.map(one, (rs.mu, rs.mass, rs.com_offset, rs.pad_radius), batch_size=_CHUNK)
    return g, w, i, t


@dataclasses.dataclass(frozen=True)
class RobustCheck:
    """The fine-grid re-check of a robust plan over its set (forces in N, >= 0)."""

    vertices: list[dict[str, float]]
    """Every corner of the set."""
    vertex_violations: np.ndarray
    """(V, 4) largest violation of each group of :data:`GROUPS` at each corner."""
    draws: int
    """Random realisations checked (seeded uniform in the box)."""
    seed: int
    """Seed of the draws."""
    draw_violations: np.ndarray
    """(D, 4) largest violation of each group at each draw."""
    binding: list[dict[str, Any]]
    """Runs of the fine grid where one corner's contact row is the worst over the corners and
    within :data:`ACTIVE_TOL` of its bound: corner index and label, row, t_from, t_to (s)."""
    t: np.ndarray | None = None
    """(n,) s, the fine grid's instants."""
    profile: np.ndarray | None = None
    """(V, n) N, each corner's worst contact row on the fine grid (<= 0 when held; for plots)."""

    @property
    def worst_vertex(self) -> float:
        return float(self.vertex_violations.max(initial=0.0))

    @property
    def worst_draw(self) -> float:
        return float(self.draw_violations.max(initial=0.0))

    @property
    def worst(self) -> float:
        return max(self.worst_vertex, self.worst_draw)

    def within(self, tol: float = FRICTION_TOL) -> bool:
        return self.worst <= tol

    def to_json(self) -> dict[str, Any]:
        v = int(np.argmax(self.vertex_violations.max(-1)))
        return {
            "vertices": [dict(c) for c in self.vertices],
            "vertex_violations": {rset.label(c): dict(zip(GROUPS, map(float, row)))
                                  for c, row in zip(self.vertices, self.vertex_violations)},
            "worst_vertex_violation_N": self.worst_vertex, "worst_vertex": rset.label(self.vertices[v]),
            "draws": self.draws, "seed": self.seed, "worst_draw_violation_N": self.worst_draw,
            "worst_draw_violation_by_group_N": dict(zip(GROUPS, map(float, self.draw_violations.max(0)))),
            "worst_violation_N": self.worst, "n_samples": N_SAMPLES, "binding": self.binding,
        }


def _binding(vertices, t, worst, rows) -> list[dict[str, Any]]:
    """Runs of :attr:`RobustCheck.binding` from the corners' worst rows (V, n) and their indices."""
    worst, rows, t = np.asarray(worst), np.asarray(rows), np.asarray(t)
    who = np.argmax(worst, 0)
    top = worst[who, np.arange(worst.shape[1])]
    row = rows[who, np.arange(worst.shape[1])]
    active = top > -ACTIVE_TOL
    out: list[dict[str, Any]] = []
    for j in range(len(t)):
        if not active[j]:
            continue
        key = (int(who[j]), int(row[j]))
        if out and out[-1]["_key"] == key and out[-1]["_end"] == j - 1:
            out[-1]["t_to"], out[-1]["_end"] = float(t[j]), j
            continue
        out.append(dict(_key=key, _end=j, vertex=key[0], realisation=rset.label(vertices[key[0]]),
                        row=friction.NO_SLIP_NAMES[key[1]], t_from=float(t[j]), t_to=float(t[j])))
    return [{k: v for k, v in r.items() if not k.startswith("_")} for r in out]


def check(scn: Scenario, spec: RobustSpec, t_e, x, u, draws: int = DRAWS, seed: int = 0) -> RobustCheck:
    """Re-check a plan (t_e, node states x, jerks u) on the fine grid at every corner of the
    set and at ``draws`` seeded random realisations of it."""
    corners = rset.vertices(spec, scn)
    t_e, x, u = jnp.asarray(t_e), jnp.asarray(x)[:, :6], jnp.asarray(u)
    gv, wv, iv, t = fine_grid(scn, rset.as_set(corners, scn), t_e, x, u, profile=True)
    pts = rset.draws(spec, scn, draws, seed)
    gd = fine_grid(scn, rset.as_set(pts, scn), t_e, x, u)[0] if draws else jnp.zeros((0, 4))
    return RobustCheck(vertices=corners, vertex_violations=np.asarray(gv), draws=draws, seed=seed,
                       draw_violations=np.asarray(gd), binding=_binding(corners, t, wv, iv),
                       t=np.asarray(t), profile=np.asarray(wv))


@dataclasses.dataclass(frozen=True)
class RobustPlan:
    """A robust plan (or why there is none) with its re-check."""

    spec: RobustSpec
    """The uncertainty set."""
    status: str
    """'converged' (and re-checked within tolerance at every corner and draw), 'converged_unverified',
    'infeasible', or the solver's status label."""
    message: str
    """One line: the status's reason (the realisation that makes a set infeasible)."""
    imposed: list[dict[str, float]]
    """The corners whose rows the OCP imposes (:func:`jaxgrasp.model.uncertainty.worst_vertices`)."""
    solution: Any = None
    """The :class:`jaxgrasp.planning.planner.Solution` (of the anchor scenario), None when certified infeasible."""
    check: RobustCheck | None = None
    """The fine-grid re-check over the set, None without a plan."""
    infeasible_realisation: dict[str, float] | None = None
    """The corner proven infeasible (static certificate or convex bound), if any."""
    solve_time_s: float = 0.0
    """s, wall time of the solve (its compilations included)."""

    def to_json(self) -> dict[str, Any]:
        """The ``"robust"`` key of a plan JSON."""
        rec: dict[str, Any] = {"set": self.spec.to_json(), "status": self.status, "message": self.message,
                               "imposed": [dict(c) for c in self.imposed],
                               "imposed_labels": [rset.label(c) for c in self.imposed]}
        if self.infeasible_realisation is not None:
            rec["infeasible_realisation"] = dict(self.infeasible_realisation)
        if self.check is not None:
            rec.update(self.check.to_json())
        return rec


def _infeasible_corner(scn: Scenario, corners, eps: float):
    """(corner, reason) of the first corner the static certificate proves infeasible, else None."""
    from jaxgrasp.model.certificate import static_certificate

    for c in corners:
        cert = static_certificate(_realisation(scn, c), eps)
        if cert.infeasible:
            return c, cert.reason
    return None


def _bound_infeasible(scn: Scenario, corners):
    """(corner, reason) of the first corner the convex bound proves infeasible at any speed."""
    from jaxgrasp import bound

    for c in corners:
        sc = _realisation(scn, c)
        mu_min, _ = bound.min_mu(sc)
        if float(sc.mu) < mu_min:
            return c, f"no motion on this path holds the box at any speed (convex bound: mu >= {mu_min:.4g})"
    return None


def _realisation(scn: Scenario, c: dict[str, float]) -> Scenario:
    return scn.replace(mu=c["mu"], mass=c["mass"], pad_radius=c["pad_radius"],
                       com_offset=[c["com_offset.0"], c["com_offset.1"]])


def solve_robust(scn: Scenario, spec: RobustSpec, opts: OCPOptions = OCPOptions(),
                 cfg: SolverConfig = SolverConfig(), draws: int = DRAWS, seed: int = 0) -> RobustPlan:
    """Plan the fastest motion that meets the contact rows at every realisation of ``spec``
    (module docstring); ``opts.robust`` is set here."""
    import time

    from jaxgrasp.planning import planner

    scn = arms.ensure_ik(scn)
    spec = rset.validate(spec, scn)
    corners = rset.vertices(spec, scn)
    imposed = rset.worst_vertices(spec, scn)
    bad = _infeasible_corner(scn, corners, opts.eps)
    if bad is not None:
        return RobustPlan(spec=spec, status="infeasible", imposed=imposed, infeasible_realisation=bad[0],
                          message=f"infeasible at the realisation {rset.label(bad[0])}: {bad[1]}")
    ropts = dataclasses.replace(opts, robust=len(imposed))
    t0 = time.perf_counter()
    sol = jax.block_until_ready(planner.solve_ocp(rset.anchor(spec, scn), ropts, cfg,
                                                  robust=rset.as_set(imposed, scn)))
    took = time.perf_counter() - t0
    if not sol.converged:
        why = _bound_infeasible(scn, imposed)
        if why is not None:
            return RobustPlan(spec=spec, status="infeasible", imposed=imposed, solution=sol, solve_time_s=took,
                              infeasible_realisation=why[0],
                              message=f"infeasible at the realisation {rset.label(why[0])}: {why[1]}")
        return RobustPlan(spec=spec, status=sol.status_enum.label, message=sol.message, imposed=imposed,
                          solution=sol, solve_time_s=took)
    chk = check(scn, spec, sol.t_e, sol.x, sol.u, draws, seed)
    status, msg = outcome.verified_status("converged", "", sol.verification)
    if not chk.within():
        status, msg = outcome.UNVERIFIED, (f"the solver converged but the fine-grid re-check over the set fails: "
                                           f"a contact row violated by {chk.worst:.3g} N")
    elif status == "converged":
        msg = (f"holds at all {len(corners)} corners and {draws} draws (worst fine-grid violation "
               f"{chk.worst:.3g} N)")
    return RobustPlan(spec=spec, status=status, message=msg, imposed=imposed, solution=sol, check=chk,
                      solve_time_s=took)


def format_report(rp: RobustPlan) -> str:
    """Lines for the terminal: the set, the corners imposed, the worst violations, the binding runs."""
    lines = ["robust set: " + ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, lo, hi in rp.spec.intervals),
             f"  status: {rp.status} ({rp.message})",
             f"  corners imposed ({len(rp.imposed)}): " + "; ".join(rset.label(c) for c in rp.imposed)]
    if rp.check is not None:
        c = rp.check
        lines.append(f"  worst fine-grid violation: {c.worst_vertex:.3g} N over {len(c.vertices)} corners, "
                     f"{c.worst_draw:.3g} N over {c.draws} draws (seed {c.seed})")
        for b in c.binding[:12]:
            lines.append(f"    binds: corner {b['vertex']} ({b['realisation']}) {b['row']} "
                         f"t = {b['t_from']:.3f}..{b['t_to']:.3f} s")
        if len(c.binding) > 12:
            lines.append(f"    ... {len(c.binding) - 12} more runs in the JSON")
    return "\n".join(lines)


def plot_robust(rp: RobustPlan, title: str, out) -> None:
    """Each corner's worst contact row on the fine grid against time (PNG): the plan holds the
    box at a corner where its curve stays below zero."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = rp.check
    fig, ax = plt.subplots(figsize=(8, 4))
    for v, row in zip(c.vertices, c.profile):
        ax.plot(c.t, row, lw=1, label=rset.label(v))
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("worst contact row (N, <= 0 holds)")
    ax.set_title(f"{title}: worst {c.worst_vertex:.3g} N at {len(c.vertices)} corners, "
                 f"{c.worst_draw:.3g} N at {c.draws} draws", fontsize=9)
    ax.legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


__all__ = ["DRAWS", "GROUPS", "N_SAMPLES", "RobustCheck", "RobustPlan", "check", "fine_grid", "format_report",
           "plot_robust", "solve_robust"]
