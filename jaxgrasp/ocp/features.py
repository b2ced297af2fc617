"""What the solver program reads of the path: the point features (q'(s) or the flange
twists per unit s', the pad wrench coefficients), their quintic Hermite table built once
per solve by the set-up program, and the parameters the solver program takes."""

from __future__ import annotations
import dataclasses
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float
from jaxgrasp.model import arms, friction, hermite, path
from jaxgrasp.model.scenario import Scenario
from jaxgrasp.ocp.options import OCPOptions, Params


def point_features(scn: Scenario, s) -> Float[Array, "44"]:
    """Everything the point rows need from s alone (44,): q'(s) of both arms (the joint
    speeds are q'(s) s_dot), then the (8, 4) coefficients of the pad wrench components in
    [s_dot^2, s_ddot, 1, f_p] (:func:`friction.local_coefficients`), row-major."""
    dql, dqr = arms.joint_path_derivative(scn, s)
    coef = friction.local_coefficients(scn, path.path_geometry(scn, s))
    return jnp.concatenate([dql, dqr, coef.reshape(-1)])


def full_point_features(scn: Scenario, s) -> Float[Array, "44"]:
    """The full formulation's s-only features (44,): the flange twists per unit s' of both arms
    in their base frames (xi_j(s, s_dot) = this times s_dot, :func:`arms.flange_twists`), then
    the pad wrench coefficients as in :func:`point_features`."""
    xl, xr = arms.flange_twists(scn, s, jnp.ones_like(s))
    coef = friction.local_coefficients(scn, path.path_geometry(scn, s))
    return jnp.concatenate([xl, xr, coef.reshape(-1)])


FEATURE_ORDER = 32
"""Degree of the per-span Chebyshev interpolant the feature table is read from: at 32 the
table's error is the quintic's own on every bundled path (24 left 3D2's 20x above it)."""


def feature_pieces(n_ctrl: int, degree: int, opts: OCPOptions) -> tuple[int, int]:
    """(pieces, rows) of the feature table for a path of ``n_ctrl`` control points: a whole
    number of pieces per B-spline span, at most ``opts.feature_pieces`` rows (more only when
    the path has more spans than that)."""
    spans = n_ctrl - degree
    per_span = max(1, opts.feature_pieces // spans)
    return spans * per_span, max(opts.feature_pieces, spans)


def feature_table(scn: Scenario, opts: OCPOptions) -> tuple[Float[Array, "R 6 44"], jax.Array] | None:
    """The Hermite table of the s-only point features (:func:`point_features`, or
    :func:`full_point_features` for the full form) and its piece count (None for
    ``feature_pieces = 0``)."""
    if opts.feature_pieces == 0:
        return None
    pieces, rows = feature_pieces(scn.n_ctrl, scn.degree, opts)
    spans = scn.n_ctrl - scn.degree
    fn = full_point_features if opts.formulation == "full" else point_features
    table = hermite.tabulate_spans(lambda s: fn(scn, s), spans, pieces // spans,
                                   FEATURE_ORDER, rows=rows)
    return table, jnp.asarray(pieces, dtype=jnp.float64)


def solver_params(prm: Params, opts: OCPOptions) -> Params:
    """The parameters as the solver program takes them: with a feature table (the reduced
    form) the stage functions never evaluate the path, so its control points are dropped and
    problems on paths of every shape share one program (their set-up programs differ)."""
    if prm.features is None:
        return prm
    scn = prm.scn
    core = dataclasses.replace(scn, position=scn.position[..., :0, :], euler_xyz=scn.euler_xyz[..., :0, :],
                               degree=0, has_seeds=False, name="", source="")
    return dataclasses.replace(prm, scn=core)
