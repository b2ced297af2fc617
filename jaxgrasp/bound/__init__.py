"""Convex lower bound on t_e* and J* on the fixed path, with the jerk limits dropped.

Verscheure et al. (2009): in b(s) = s_dot^2 and a(s) = s_ddot = b'(s)/2 every pad wrench
component is affine in (b, a, 1, f_p) (:func:`jaxgrasp.model.friction.local_coefficients`), so

* the friction cones |f_T| <= mu* |f_N| are second-order cones,
* the torsion rows |t_N| <= (2/3) mu* R |f_N| and the f_p bounds are linear,
* the joint speeds |q'(s)| sqrt(b) <= qdot_max are the bounds q'(s)^2 b <= qdot_max^2,
* the travel time t_e = int ds / sqrt(b) is SOCP-representable,

and the problem is a second-order cone program, solved here by clarabel. Every plan of the
NLP (:mod:`jaxgrasp.ocp.problem`) is feasible for it: the NLP has the same mu* = safety * mu,
its cone rows are the eps-smoothed ones, which lie inside the exact cones used here, and
its jerk limits and the k2 u'u cost are dropped. Its optimum is therefore a lower bound on
the NLP's t_e* and J*, and its primal infeasibility (with clarabel's Farkas certificate,
re-checked here: A'y = 0, rhs'y < 0, y in K*) says that no plan exists on this path at any
speed, exactly when the certificate rests on the rows at the two ends at rest (b = a = 0,
met exactly by every plan), up to the discretisation below otherwise.

Discretisation (``grid`` = n cosine-spaced nodes s_k, :func:`make_grid`): b is piecewise linear in s, so a is
constant on each segment and the segment time 2 ds / (sqrt(b_k) + sqrt(b_k+1)) is exact for
it; the contact rows are imposed at the segment midpoints (b_k + b_k+1)/2, a_k and at the
two ends at rest (b = a = 0, the NLP's boundary conditions), the joint speeds at nodes and
midpoints. This is a consistent discretisation, **not** a certified bound at finite n: its
t_e converges to the continuous bound from above, at second order on the cosine grid
(tests/test_bound.py::test_bound_converges); at the default n = 500 it is ~2e-4 above the
limit (3D1), far below the 15-25 % that the dropped jerk limits are worth.

The J bound (weighted cost 1 + k1 f_p; the k2 u'u term is dropped, so it is a lower bound
only) is not a convex function of (b, f_p): f_p t is bilinear. Two valid relaxations:

* ``const``: J = t_e (1 + k1 f_p) with one f_p; T*(f_p), the SOCP's minimal time at fixed
  f_p, is non-increasing and convex in f_p, which bounds J from below on every bracket of
  f_p values solved (:func:`_const_objective`); a one-dimensional branch and bound refines
  the brackets until the bound is within ``j_rtol`` of the best value found. The result is
  a valid lower bound at any ``j_rtol``.
* ``vary``: the McCormick envelope of f_p tau (tau = dt/ds = 1/sqrt(b)) with f_p >= fp_min
  and tau >= tau* of the minimum-time profile (:func:`_vary_objective`), itself an SOCP.
  It is exact only where f_p = fp_min or the plan runs at minimum time, so it is looser.

Modules: :mod:`~jaxgrasp.bound.grid` (the s-grid and its model data),
:mod:`~jaxgrasp.bound.program` (the SOCP's rows), :mod:`~jaxgrasp.bound.socp` (clarabel,
the certificate), :mod:`~jaxgrasp.bound.objective` (the J relaxations),
:mod:`~jaxgrasp.bound.result` (:func:`bound`), :mod:`~jaxgrasp.bound.mu` (the minimal mu),
:mod:`~jaxgrasp.bound.pareto` (the bound's front), :mod:`~jaxgrasp.bound.report` (text and
plots), :mod:`~jaxgrasp.cli.bound` (``python -m jaxgrasp.bound``). This file re-exports
their public names.
"""

from __future__ import annotations

from jaxgrasp.bound.grid import DEFAULT_GRID, FEATURE_BATCH, REACH_TOL, Grid, grid_features, make_grid
from jaxgrasp.bound.mu import min_mu, sweep_min_mu
from jaxgrasp.bound.pareto import FrontPoint, front
from jaxgrasp.bound.program import Variant
from jaxgrasp.bound.report import format_gap, format_result, gap_record, plot_bound
from jaxgrasp.bound.result import BoundResult, bound
from jaxgrasp.bound.socp import CLARABEL_TOL, Certificate, feasible, min_time

__all__ = [
    "DEFAULT_GRID",
    "BoundResult",
    "CLARABEL_TOL",
    "Certificate",
    "FrontPoint",
    "Grid",
    "bound",
    "feasible",
    "format_gap",
    "format_result",
    "front",
    "gap_record",
    "make_grid",
    "min_mu",
    "min_time",
    "plot_bound",
    "sweep_min_mu",
]

