"""Certify, then tighten: a plan whose certificate (:mod:`jaxgrasp.ocp.certify`) finds a point
row above its limit between the constraint points is solved again with that interval's rows
backed off by the excess, warm-started from the plan, until the certificate holds (a few
rounds); the price in t_e over the untightened plan is reported.

Backing off interval k's rows by its excess e_k (row + b_k <= 0 at the interval's points,
b_k accumulating over the rounds) moves the points down by e_k; where the peak between them
keeps its height above the points, the next plan's peak sits at the limit. Each round backs
off a little more than the excess (:data:`OVERSHOOT`, and the tolerance) and on the
neighbouring intervals too, so the rounds end on the safe side.
``benchmarks/certify.py`` measures the rounds and the price.
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp.model.scenario import Scenario
from jaxgrasp.nlp import SolverConfig
from jaxgrasp.ocp.certify import TOLERANCE, Certificate
from jaxgrasp.ocp.enclosure import FAMILY_ROWS, N_ROWS
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning import compiled, solution
from jaxgrasp.planning.solution import Solution

ROUNDS = 4
"""Re-solves at most (each plan's certificate decides whether another is needed)."""


class _Start(NamedTuple):
    """A primal start in SI units (the attributes :func:`compiled.core_args` reads of a guess)."""

    t_e: float
    x: np.ndarray
    u: np.ndarray


@dataclasses.dataclass(frozen=True)
class Tightening:
    """What tightening cost: rounds, t_e before and after, the backoff applied."""

    rounds: int
    """re-solves made (0: the first plan was certified, or tightening was off)."""
    t_e_untightened: float
    """s, t_e of the first (untightened) plan."""
    t_e: float
    """s, t_e of the plan returned."""
    certified: bool
    """whether the plan returned is certified."""
    backoff: np.ndarray
    """(N+1, 34) the final backoff in the rows' units (N; fraction of qdot_max)."""
    history: list[dict]
    """per plan (the first, then each re-solve): t_e, status, the certified bound per family."""
    solve_time_s: float = 0.0
    """s, the re-solves (the first solve not included)."""
    compile_time_s: float = 0.0
    """s, compiling or loading the backed-off solver program (first use per options only)."""

    @property
    def price(self) -> float:
        """Relative increase of t_e over the untightened plan."""
        return self.t_e / self.t_e_untightened - 1.0

    def to_json(self) -> dict:
        return {"rounds": self.rounds, "t_e_untightened": self.t_e_untightened, "t_e": self.t_e,
                "price": self.price, "certified": self.certified, "solve_time_s": self.solve_time_s,
                "compile_time_s": self.compile_time_s,
                "history": self.history}


def _row_scale(prm) -> np.ndarray:
    """(34,) what a row's physical unit is in the solver's scaled rows: 1/F for the no-slip
    rows (N), 1 for the joint-speed rows."""
    out = np.ones(N_ROWS)
    out[:10] = 1.0 / float(prm.scales.F)
    return out


OVERSHOOT = 1.5
"""Factor on each round's excess: the peak between the points rises a little as the points are
pushed down and the optimum moves along a saturated arc, so backing off by the bare excess on
its own interval takes many rounds (3D1 const: still uncertified after four); 1.5x, with the
neighbours', certifies every bundled and held-out problem in one or two
(``benchmarks/certify.py --overshoot 1 --no-neighbours`` against the default)."""

NEIGHBOURS = True
"""Whether an interval's excess also backs off its two neighbouring intervals."""


def step_backoff(backoff: np.ndarray, cert: Certificate) -> np.ndarray:
    """The next round's (N+1, 34) backoff (rows' units): each interval's stage raised by
    :data:`OVERSHOOT` times the largest excess of that row on it and (:data:`NEIGHBOURS`) its
    two neighbouring intervals (the peak moves to a neighbour as the arc shifts), plus the
    tolerance; the last node as the last interval."""
    tol = np.zeros(N_ROWS)
    for f, rows in FAMILY_ROWS.items():
        tol[list(rows)] = TOLERANCE[f]
    own = np.where(cert.rows > 0.0, OVERSHOOT * cert.rows + tol, 0.0)
    ex = own.copy()
    if NEIGHBOURS:
        ex[1:] = np.maximum(ex[1:], own[:-1])
        ex[:-1] = np.maximum(ex[:-1], own[1:])
    out = backoff.copy()
    out[:-1] += ex
    out[-1] += ex[-1]
    return out


def solve_backed_off(scn: Scenario, opts: OCPOptions, cfg: SolverConfig, backoff: np.ndarray,
                     start) -> tuple[Solution, float, float]:
    """One solve with the point rows tightened by ``backoff`` (N+1, 34; rows' units), from the
    primal ``start`` (t_e, x, u): (solution, seconds compiling or loading the backed-off
    solver program now (0 once kept: one per options), seconds solving)."""
    plain = scn.unlabelled()
    w0, p0, prm, cert, cfg_ = compiled.core_args(plain, opts, cfg, False, start)
    prm = dataclasses.replace(prm, backoff=jnp.asarray(backoff * _row_scale(prm)[None, :]))
    args = (w0, p0, prm, cert, cfg_)
    exe, t_compile = compiled.executable(compiled.solver_program(opts, cfg, False, args),
                                         ("core_backoff", opts, compiled.cfg_key(cfg)), args)
    t0 = time.perf_counter()
    sol = jax.block_until_ready(exe(*args))
    return solution.with_scenario(sol, scn), t_compile, time.perf_counter() - t0


def _record(sol: Solution) -> dict:
    ver = sol.verification
    return {"t_e": float(sol.t_e), "status": sol.status_enum.label,
            "bound": dict(ver.certificate.bound) if ver.certificate is not None else None}


def tighten(sol: Solution, cfg: SolverConfig | None = None, rounds: int = ROUNDS) -> tuple[Solution, Tightening]:
    """The plan ``sol`` certified by tightening: re-solved with backed-off rows until its
    certificate holds (at most ``rounds`` re-solves). A re-solve that does not converge ends
    the rounds and the last converged plan is returned. The nominal problem's reduced or full
    form (not a robust one)."""
    if sol.options.robust:
        raise ValueError("tighten: a robust problem's rows are not certified (OCPOptions.robust > 0)")
    cfg = SolverConfig() if cfg is None else cfg
    scn, opts = sol.params.scn, sol.options
    first_t = float(sol.t_e)
    backoff = np.zeros((opts.N + 1, N_ROWS))
    history = [_record(sol)]
    best, done, spent, compiling = sol, 0, 0.0, 0.0
    while done < rounds and best.converged and not best.verification.certified:
        cert = best.verification.certificate
        trial = step_backoff(backoff, cert)
        nxt, t_c, t_s = solve_backed_off(scn, opts, cfg, trial, _Start(float(best.t_e), np.asarray(best.x)[:, :6],
                                                                        np.asarray(best.u)))
        spent, compiling = spent + t_s, compiling + t_c
        done += 1
        history.append(_record(nxt))
        if not nxt.converged:
            break
        best, backoff = nxt, trial
    return best, Tightening(rounds=done, t_e_untightened=first_t, t_e=float(best.t_e),
                            certified=bool(best.converged and best.verification.certified), backoff=backoff,
                            history=history, solve_time_s=spent, compile_time_s=compiling)


__all__ = ["ROUNDS", "Tightening", "solve_backed_off", "step_backoff", "tighten"]
