"""Augmented-Lagrangian solver for stage-structured NLPs (direct collocation / shooting).

It imports nothing from the grasp model: a problem is a :class:`StagewiseNLP` of stage
functions.

The problem
-----------
Stage vectors w_0..w_N (each of width n) and global variables p (width n_p):

    min   sum_k node_cost_k(w_k, p) + sum_k link_cost_k(w_k, w_{k+1}, p)
    s.t.  node_eq_k(w_k, p) = 0,            node_ineq_k(w_k, p) <= 0            k = 0..N
          link_eq_k(w_k, w_{k+1}, p) = 0,   link_ineq_k(w_k, w_{k+1}, p) <= 0   k = 0..N-1
          w_ki fixed where ``fixed_w`` is True (boundary conditions, eliminated controls)

Multipliers are y (equalities) and z >= 0 (inequalities), in :class:`Multipliers`.

The method
----------
* Outer loop (:mod:`.outer`): augmented Lagrangian with one penalty rho and ALGENCAN-style
  safeguards (multipliers clipped, rho grown when the infeasibility did not fall enough, the
  inner tolerance tightened with the outer progress). Inequalities are treated in two
  phases (:mod:`.penalty`): PBM first (a C2 penalty/barrier term, multiplicative multiplier
  updates: tens of Newton steps on the campaign problems), then, if that phase fails twice,
  PHR from the initial point (hundreds to thousands).
* Inner loop (:mod:`.newton`): Levenberg-Marquardt trust-region Newton on L_A with a
  piecewise model that knows the kinks of the linearised inequality rows (:mod:`.model`).
  The Hessian is assembled from per-stage Hessians (:mod:`.stages`, vmapped over stages)
  into an arrowhead block-tridiagonal system factorised by a block Cholesky sweep
  (:mod:`.blocktri`).
* Termination on the KKT residuals of the original problem (:mod:`.kkt`): primal
  feasibility, stationarity of the Lagrangian over the free variables, complementarity; or,
  as IPOPT's acceptable termination, ``acceptable_iter`` outer iterations in a row feasible
  and complementary to tolerance and stationary within 100 tol_dual.
* ``init`` / ``step`` / ``terminate`` over a named state in one ``lax.while_loop`` per
  level: everything jit-compiles once and vmaps over any batch of parameters.

Statuses: CONVERGED, MAX_ITERATIONS, INFEASIBLE (the penalty reached its maximum with the
infeasibility stalled: a stationary point of the infeasibility), NONFINITE.
"""

from jaxgrasp.nlp.config import SolverConfig, Status
from jaxgrasp.nlp.implicit import ActiveSet, ImplicitConfig, implicit_point
from jaxgrasp.nlp.outer import solve_nlp
from jaxgrasp.nlp.types import Multipliers, NLPResult, Residuals, StagewiseNLP

__all__ = ["ActiveSet", "ImplicitConfig", "Multipliers", "NLPResult", "Residuals", "SolverConfig", "StagewiseNLP",
           "Status", "implicit_point", "solve_nlp"]
