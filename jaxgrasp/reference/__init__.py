"""Independent CasADi + IPOPT reference of the time-optimal control problem (eqs. 17-30).

Everything here is written again with CasADi operations and shares no code with the JAX
model: the clamped B-spline (eq. 18: Cox-de Boor recursion, turned into per-span
polynomials for evaluation), the XYZ Euler kinematics (eqs. 19-22, with omega_dot from
CasADi's own derivative of A(theta) theta_dot, not a hand-written A_dot), the pad wrenches
(eq. 10 in docs/model.md's form), the no-slip rows (eqs. 12, 15), the UR10e standard-DH forward
kinematics, geometric Jacobian and closed-form inverse kinematics. Only the numbers of a
:class:`~jaxgrasp.model.scenario.Scenario` and the constant matrices of :mod:`jaxgrasp.model.frames`
are read (as numpy arrays). ``tests/test_casadi_ref.py`` compares it with the JAX model.

Modules, one job each: :mod:`.params` (the NLP parameters by name), :mod:`.path` (spline and
object motion), :mod:`.kinematics` (UR10e, flange targets), :mod:`.model` (wrenches, no-slip
rows, IK branch, the model's Functions), :mod:`.layout` (where the variables and rows sit),
:mod:`.blocks` (one block: RK4, cost, rows, derivatives), :mod:`.build` (the NLP assembled),
:mod:`.bounds` (bounds, violation, best iterate), :mod:`.guess` (initial guess, plan read
back), :mod:`.solve` (IPOPT), :mod:`.benchmark` (``python -m jaxgrasp.reference``).

Public API: :func:`build_casadi_ocp` (build once), :func:`solve_casadi` (solve, reusing a
build) -> :class:`CasadiSolution` (``.to_plan(scn)``: the :class:`jaxgrasp.ocp.plan.Plan`),
:func:`casadi_model_functions` (numeric model functions for cross-checks),
:func:`initial_guess`, :func:`benchmark`.

The OCP (docs/model.md, "The optimal control problem")
-------------------------------------------------
Multiple shooting on N intervals of length h = t_e / N with piecewise-constant control
u = [s''', f_p'''] and ``substeps`` = M RK4 steps per interval. The (s, f_p) part is a
triple integrator, for which RK4 with constant u is exact. **Full** formulation: the joint
angles q_l, q_r are states with q_j' = J_j(q_j)^-1 xi_j(s, s_dot), integrated by the same
RK4 steps (stage slopes and sub-step states lifted, see :mod:`.blocks`); the
joint-speed bounds act on J(q)^-1 xi at the state q. **Reduced** formulation: q_j(s) is the
closed-form IK of the followed branch written in CasADi symbols and
q_dot_j = (d q_j / d s) s_dot, the derivative taken by CasADi (a route independent of
J^-1 xi; the two agree to 1e-9, see the tests).

Decision variables (:class:`~.layout.Layout`): t_e, the states X (at the nodes k = 0..N;
full with M > 1 also at the sub-step points), the controls U_k (k = 0..N-1), and for the
**const** variant one constant f_p (then the state is [s, s_dot, s_ddot] and u = [s''']:
the f_p jerk, rate and acceleration are identically zero, so the redundant end conditions
on them are not imposed). The running cost 1 + k1 f_p + k2 u'u is integrated exactly (f_p
is a cubic in t).

Constraints at every node k = 0..N and, for M > 1, at the M-1 interior RK4 points of every
interval ("dense" mode): the eight no-slip rows (N, <= 0), |q_dot_ji| <= qdot_max_i for
the 12 joints, fp_min <= f_p <= fp_max (vary: node values as variable bounds, interior
values as constraints); |u_i| <= jerk_max_i; s(0) = 0, s(t_e) = 1, s_dot = s_ddot = 0 at both
ends, for vary also f_p_dot = f_p_ddot = 0 at both ends; for full q(0) = IK(s = 0), q(t_e)
free; 0 <= s <= 1 at the state points (keeps the path in its domain; inactive at the
optimum) and 0.05 s <= t_e <= 500 s.

Numeric parameters. One built NLP is re-solved for new values of mass, size, com_offset,
mu, safety, pad_radius, pad_offset, k1, k2 (NLP parameters p, :data:`PARAM_NAMES`) and
fp_min, fp_max, jerk_max, qdot_max (bounds), so a loop over mu reuses one solver. Frozen
into the build: the path control points, degree, base placements, IK seeds and the IK
branch and angle-unwrapping centres chosen from them.

IK branch. At s = 0 the closed-form branch (of 8) nearest to each seed (after adding
multiples of 2 pi per joint) is chosen and followed along the whole path; each angle is
re-centred, c + atan2(sin(q - c), cos(q - c)), on the middle c of its unwrapped range over
the path, so the symbolic q(s) is continuous with no 2 pi jumps. Without seeds, the
branch maximising the smallest sigma_min(J) over the path is taken.

Initial guess: deterministic, no per-scenario tuning (:mod:`.guess`).
"""

from jaxgrasp.reference.benchmark import benchmark, mu_sweep
from jaxgrasp.reference.bounds import BestIterate, bounds, violation
from jaxgrasp.reference.build import IPOPT_TOL, CasadiOCP, build_casadi_ocp, ipopt_options
from jaxgrasp.reference.guess import initial_guess, unpack_solution
from jaxgrasp.reference.kinematics import (BRANCH_SIGNS, UR10E_A, UR10E_ALPHA, UR10E_D, fk_expr, ik_expr,
                                           jacobian_expr)
from jaxgrasp.reference.layout import FORMULATIONS, NO_SLIP_ROWS, VARIANTS, FamilyLayout, Layout, make_layout
from jaxgrasp.reference.model import (Model, Wrenches, build_model, casadi_model_functions, no_slip_expr,
                                      wrenches_expr)
from jaxgrasp.reference.params import PARAM_NAMES, R_BL, R_L_TOOL, Params, scenario_params
from jaxgrasp.reference.path import (bspline_basis_expr, clamped_knots_np, euler_rate_expr, motion_function,
                                     path_function, rotation_xyz_expr, span_polynomials)
from jaxgrasp.reference.solve import CasadiSolution, solve_casadi

__all__ = [
    "BRANCH_SIGNS", "BestIterate", "CasadiOCP", "CasadiSolution", "FORMULATIONS", "FamilyLayout",
    "IPOPT_TOL", "Layout", "Model", "NO_SLIP_ROWS", "PARAM_NAMES", "Params", "R_BL", "R_L_TOOL",
    "UR10E_A", "UR10E_ALPHA", "UR10E_D", "VARIANTS", "Wrenches", "benchmark", "bounds",
    "bspline_basis_expr", "build_casadi_ocp", "build_model", "casadi_model_functions",
    "clamped_knots_np", "euler_rate_expr", "fk_expr", "ik_expr", "initial_guess", "ipopt_options",
    "jacobian_expr", "make_layout", "motion_function", "mu_sweep", "no_slip_expr",
    "path_function", "rotation_xyz_expr", "scenario_params", "solve_casadi", "span_polynomials",
    "unpack_solution", "violation", "wrenches_expr",
]
