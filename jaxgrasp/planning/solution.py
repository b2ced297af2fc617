"""The plan the JAX solver returns: :class:`Solution`, a pytree of the trajectory in SI
units, t_e, multipliers, KKT residuals and the status, built from the scaled NLP's result."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxgrasp.model.scenario import Scenario
from jaxgrasp.nlp import Multipliers, Residuals, SolverConfig, Status
from jaxgrasp.ocp import problem
from jaxgrasp.ocp.problem import OCPOptions, Params


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Solution:
    """An optimal plan (or the solver's last iterate) with everything needed to check it.

    Arrays may carry a leading batch axis (from :func:`solve_ocp_batch`).
    """

    t_e: jax.Array
    """s, final time."""
    objective: jax.Array
    """cost integral of 1 + k1 f_p + k2 u'u (SI)."""
    x: Float[Array, "*b nodes nx"]
    """node states [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot (, q_l, q_r)]."""
    u: Float[Array, "*b nodes-1 2"]
    """piecewise-constant jerks [s, f_p] on each interval (time derivatives, 1/s^3, N/s^3)."""
    multipliers: Multipliers
    """multipliers of the scaled NLP (see problem.unscale_multipliers for SI)."""
    residuals: Residuals
    """KKT residuals (primal, dual, complementarity) of the scaled NLP."""
    status: jax.Array
    """int code of :class:`jaxgrasp.nlp.Status`."""
    outer_iterations: jax.Array
    inner_iterations: jax.Array
    rho: jax.Array
    """final penalty."""
    pbm: jax.Array
    """True when the plan came from the penalty/barrier (PBM) phase, False from PHR (the
    fallback, or the only phase with ``SolverConfig(pbm_first=0)``)."""
    params: Params
    """scenario and scales the plan was computed for."""
    static_infeasible: jax.Array
    """True when holding the box at rest at an end of the path needs more than fp_max."""
    options: OCPOptions = dataclasses.field(metadata=dict(static=True))

    @property
    def scenario(self) -> Scenario:
        return self.params.scn

    @property
    def t(self) -> jax.Array:
        """Node times."""
        N = self.options.N
        return self.t_e[..., None] * jnp.arange(N + 1) / N

    @property
    def status_enum(self) -> Status:
        return Status(int(self.status))

    @property
    def message(self) -> str:
        st = self.status_enum
        if st == Status.INFEASIBLE and bool(self.static_infeasible):
            return ("infeasible: holding the box at rest at an end of the path needs more than "
                    "fp_max (static friction requirement m g / (2 mu*) exceeds the bound)")
        return st.message

    @property
    def converged(self) -> bool:
        return self.status_enum == Status.CONVERGED

    def multipliers_si(self) -> Multipliers:
        return problem.unscale_multipliers(self.multipliers, self.params, self.options)

    @functools.cached_property
    def verification(self):
        """The fine-grid re-check of this (unbatched) plan: :class:`jaxgrasp.ocp.verify.Verification`,
        computed on first access from the plan alone (4001 instants)."""
        from jaxgrasp.ocp.verify import verify

        if jnp.ndim(self.t_e) != 0:
            raise ValueError("verification: a batched Solution; verify one plan at a time "
                             "(jax.tree_util.tree_map(lambda a: a[i], sol)) or use verify.verify_batch")
        return verify(self)

    @property
    def verified(self) -> bool:
        """Converged and within the fine-grid tolerances of :meth:`Verification.within`."""
        return self.converged and self.verification.within()

    @property
    def certified(self) -> bool:
        """Verified, and every point row is certified within its limit over the whole motion
        (:class:`jaxgrasp.ocp.certify.Certificate`): what the status ``converged`` means."""
        return self.verified and self.verification.certified

    def to_plan(self, cfg: SolverConfig | None = None, *, solve_time_s: float = 0.0, compile_time_s: float = 0.0):
        """This (unbatched) solution as the back-end-agnostic :class:`jaxgrasp.ocp.plan.Plan`
        (``cfg``: the SolverConfig it was solved with, recorded in the plan)."""
        from jaxgrasp.ocp.plan import Plan

        return Plan.from_solution(self, cfg, solve_time_s=solve_time_s, compile_time_s=compile_time_s)


def from_result(res, prm: Params, certificate, opts: OCPOptions) -> Solution:
    """The plan in SI units from the scaled NLP's result."""
    sc = prm.scales
    w = res.w * sc.w
    n_x = opts.n_x
    t_e = sc.T0 * jnp.exp(res.p[0])
    x, u = problem.to_physical(w[:, :n_x], w[:-1, n_x:], t_e)
    status = jnp.where(certificate, jnp.int32(Status.INFEASIBLE), res.status)
    return Solution(
        t_e=t_e, objective=res.objective * sc.J0, x=x, u=u,
        multipliers=res.mult, residuals=res.residuals, status=status,
        outer_iterations=res.outer_iterations, inner_iterations=res.inner_iterations,
        rho=res.rho, pbm=res.pbm, params=dataclasses.replace(prm, features=None, pieces=None),
        static_infeasible=certificate, options=opts,
    )


def with_scenario(sol: Solution, scn: Scenario) -> Solution:
    """The plan with the caller's scenario (labels and path) in its parameters."""
    return dataclasses.replace(sol, params=dataclasses.replace(sol.params, scn=scn))


def solution_to_numpy(sol: Solution) -> Solution:
    return jax.tree_util.tree_map(np.asarray, sol)
