"""Static infeasibility certificate: can the pads hold the box at rest at the path's ends?

Both ends of every plan are at rest (s_dot = s_ddot = 0 by the boundary conditions), so if
holding the box still at s = 0 or s = 1 needs an internal force above fp_max, no motion is
feasible, whatever the solver. The check costs two evaluations of the no-slip rows and runs
before any NLP is built, on every back end.

Each contact row at rest is g_i(f_p) = A_i / mu* + B_i - f_p (friction.py: the rows are
affine in f_p with slope -1; the cone rows are |f_T|_eps / mu* - f_N, the torsion rows
|t_N| / ((2/3) R mu*) - f_N, the normal rows have A_i = 0). A_i and B_i come from the rows
at mu* and 2 mu*, which gives the smallest mu meeting f_p <= fp_max exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp.model import friction
from jaxgrasp.model.scenario import Scenario
from jaxgrasp.runtime import programs

_ROWS = friction.NO_SLIP_NAMES[: friction.N_SLIP]


@dataclasses.dataclass(frozen=True)
class StaticCertificate:
    """Outcome of :func:`static_certificate` (all forces in N)."""

    infeasible: bool
    """True when holding the box at rest at an end needs more than fp_max."""
    s: float
    """End of the path (0.0 or 1.0) with the larger static requirement."""
    row: str
    """No-slip row (friction.NO_SLIP_NAMES) that sets the requirement there."""
    required_fp: float
    """Smallest f_p meeting the contact rows at rest at ``s``."""
    fp_max: float
    """The scenario's upper bound on f_p."""
    mu: float
    """The scenario's raw friction coefficient."""
    mu_needed: float
    """Smallest raw mu for which both ends can be held at rest within fp_max (inf: none)."""

    @property
    def pad(self) -> str:
        """Pad of the binding row: "left" or "right"."""
        return "left" if "left" in self.row else "right"

    @property
    def reason(self) -> str:
        """One line for the user: which pad, which s, the f_p and the mu needed."""
        head = (f"holding the box at rest at s = {self.s:g} needs f_p >= {self.required_fp:.4g} N "
                f"({self.row.replace('_', ' ')}, {self.pad} pad)")
        if not self.infeasible:
            return head + f" <= fp_max = {self.fp_max:g} N"
        need = ("no mu suffices (a normal-force row binds)" if not math.isfinite(self.mu_needed)
                else f"it needs mu >= {self.mu_needed:.4g} (scenario mu = {self.mu:g})")
        return f"infeasible by the static certificate: {head} > fp_max = {self.fp_max:g} N; {need}"


def _rest_rows_of(scn, eps: float):
    """Contact rows at f_p = 0, at rest at s = 0 and 1, for mu and 2 mu: (2, 2, 8)."""
    s = jnp.array([0.0, 1.0])
    z = jnp.zeros(2)

    def rows(sc):
        return friction.no_slip_constraints(sc, s, z, z, z, eps)[..., : friction.N_SLIP]

    return jnp.stack([rows(scn), rows(dataclasses.replace(scn, mu=2.0 * scn.mu))])


@functools.lru_cache(maxsize=None)
def _rest_rows_program(eps: float):
    return jax.jit(functools.partial(_rest_rows_of, eps=eps))


def _stored_rest_rows(scn, eps: float):
    """:func:`_rest_rows_of` jitted, from the store of exported programs (a later process
    neither traces nor lowers it)."""
    plain = scn.unlabelled() if isinstance(scn, Scenario) else scn
    return programs.stored("rest_rows", _rest_rows_program(eps), (eps,), (plain,), (Scenario,))(plain)


def static_certificate(scn, eps: float = 1e-3) -> StaticCertificate:
    """The certificate of the module docstring for one (unbatched) scenario.

    ``eps`` is the cone smoothing of the NLP's rows (OCPOptions.eps), so the certificate
    answers for the same constraints the solvers see.
    """
    g = np.asarray(_stored_rest_rows(scn, float(eps)), dtype=float)  # (mu | 2mu, end, row)
    g1, g2 = g[0], g[1]
    fp_max = float(np.asarray(scn.fp_max))
    mu = float(np.asarray(scn.mu))
    mu_star = float(np.asarray(scn.mu_star))
    req = g1.max(-1)                                                 # (end,)
    end = int(np.argmax(req))
    row = _ROWS[int(np.argmax(g1[end]))]
    # g = A / mu* + B: A = 2 mu* (g(mu*) - g(2 mu*)), B = 2 g(2 mu*) - g(mu*)
    A = 2.0 * mu_star * (g1 - g2)
    B = 2.0 * g2 - g1
    slack = fp_max - B
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.where(A > 0, np.where(slack > 0, A / slack, np.inf),
                        np.where(slack >= 0, 0.0, np.inf))
    mu_needed = float(need.max()) * mu / mu_star
    return StaticCertificate(
        infeasible=bool(req[end] > fp_max), s=float(end), row=row, required_fp=float(req[end]),
        fp_max=fp_max, mu=mu, mu_needed=mu_needed,
    )


__all__ = ["StaticCertificate", "static_certificate"]
