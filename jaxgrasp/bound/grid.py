"""The path sampled for the SOCP: the cosine s-grid and the model data on it (q'(s), the
pad-wrench coefficients), evaluated once by one jitted program per batch of points."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp.model import arms, kinematics
from jaxgrasp.ocp import problem
from jaxgrasp.model.scenario import Scenario

DEFAULT_GRID = 500
"""Nodes of the s-grid; the t_e bound's discretisation error there is ~2e-4 relative (3D1)."""
FEATURE_BATCH = 1024
"""Points per call of the feature program: every grid size shares one compiled program (the
default grid's 1001 points take one call)."""
_JOINTS = tuple(f"joint_{arm}_{i}" for arm in ("left", "right") for i in range(1, 7))


REACH_TOL = 1e-6
"""m: a flange farther than this from its target after FK(IK) is an unreachable pose."""


def _point_data(scn: Scenario, s: jax.Array) -> jax.Array:
    """(45,) point_features at s, then the worst flange position error |FK(q(s)) - target|:
    the closed-form IK clips out-of-reach poses to finite angles, so only FK shows them."""
    ql, qr = arms.joint_path(scn, s)
    Tl, Tr = arms.flange_targets(scn, s)
    err = jnp.maximum(jnp.linalg.norm(kinematics.forward_kinematics(ql)[:3, 3] - Tl[:3, 3]),
                      jnp.linalg.norm(kinematics.forward_kinematics(qr)[:3, 3] - Tr[:3, 3]))
    return jnp.concatenate([problem.point_features(scn, s), err[None]])


@jax.jit
def _features_batch(scn: Scenario, s: jax.Array) -> jax.Array:
    """(B, 45) :func:`_point_data` at every s (one vmapped program)."""
    return jax.vmap(_point_data, in_axes=(None, 0))(scn, s)


def grid_features(scn: Scenario, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q'(s) (B, 12) and the pad-wrench coefficients (B, 8, 4) in [b, a, 1, f_p] at ``s``.

    Calls of one jitted, vmapped program on batches of :data:`FEATURE_BATCH` points (the last
    one padded), so no grid size compiles another. Raises ValueError where a pose is out of
    reach or the model is not finite.
    """
    from jaxgrasp.runtime import programs

    s = np.asarray(s, dtype=float)
    size = -(-len(s) // FEATURE_BATCH) * FEATURE_BATCH
    padded = np.concatenate([s, np.full(size - len(s), s[-1])]).reshape(-1, FEATURE_BATCH)
    # labels stripped: scenarios that differ in name or source share the program; stored
    # exported, so a later process skips its trace (~1 s per path shape)
    plain = scn.unlabelled()
    first = (plain, jnp.asarray(padded[0]))
    if programs.enable_persistent_cache() is None:
        call = _features_batch
    else:
        programs.register_pytree_types(Scenario)
        call, _ = programs.exported("bound_features", _features_batch, (), first)
    phi = np.concatenate([np.asarray(call(plain, jnp.asarray(c))) for c in padded])[: len(s)]
    bad = ~np.isfinite(phi).all(-1) | ~(phi[:, -1] <= REACH_TOL)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{scn.source}: path.position = s = {s[i]:.4g}: pose unreachable (flange "
                         f"{phi[i, -1]:.3g} m from its target after IK)")
    return phi[:, :12], phi[:, 12:44].reshape(-1, 8, 4)


_NOT_IN_FEATURES = ("mu", "safety", "fp_min", "fp_max", "jerk_max", "k1", "k2", "qdot_max")
"""Scenario fields the grid's model data do not depend on: a grid serves every value of them
(a bisection on mu evaluates the model once)."""


def _model_key(scn: Scenario) -> tuple:
    """The values of every other field, to refuse a grid made for another scenario."""
    out = []
    for f in dataclasses.fields(scn):
        if f.name not in _NOT_IN_FEATURES:
            v = getattr(scn, f.name)
            out.append((f.name, np.asarray(v).tobytes() if hasattr(v, "shape") else v))
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class Grid:
    """The path sampled for the SOCP: nodes, constraint points and their model data."""

    s: np.ndarray
    """(n,) nodes s_k = (1 - cos(pi k / (n - 1))) / 2, clustered at the ends (see make_grid)."""
    s_points: np.ndarray
    """(n + 1,) contact constraint points: s = 0 (rest), the n - 1 midpoints, s = 1 (rest)."""
    dq_nodes: np.ndarray
    """(n, 12) q'(s) of both arms at the nodes (rad per unit s)."""
    dq_points: np.ndarray
    """(n + 1, 12) q'(s) at the constraint points."""
    coef: np.ndarray
    """(n + 1, 8, 4) pad wrench components (friction.LOCAL_NAMES) in [b, a, 1, f_p]."""
    made_for: tuple
    """The scenario values the model data depend on (:func:`_model_key`)."""

    @property
    def n(self) -> int:
        return len(self.s)

    @property
    def ds(self) -> np.ndarray:
        """(n - 1,) segment lengths."""
        return np.diff(self.s)


def make_grid(scn: Scenario, n: int = DEFAULT_GRID) -> Grid:
    """Evaluate the model on n nodes and the n + 1 constraint points (one JAX call).

    The nodes are cosine-spaced: the joint-speed ceiling is low at the ends (3D1: s_dot <=
    0.05 at s = 0) and the first segment starts at b = 0, so its time 2 ds_0 / sqrt(b_1) is
    an O(ds_0) over-estimate; with ds_0 ~ ds^2 the whole bound converges at second order.
    """
    if not isinstance(n, (int, np.integer)) or n < 3:
        raise ValueError(f"grid = {n!r}: expected an integer >= 3")
    scn = arms.ensure_ik(scn)
    s = 0.5 * (1.0 - np.cos(np.pi * np.arange(int(n)) / (int(n) - 1)))
    s[0], s[-1] = 0.0, 1.0
    pts = np.concatenate([[0.0], 0.5 * (s[1:] + s[:-1]), [1.0]])
    dq, coef = grid_features(scn, np.concatenate([s, pts]))
    return Grid(s=s, s_points=pts, dq_nodes=dq[:n], dq_points=dq[n:], coef=coef[n:], made_for=_model_key(scn))


def _grid_for(scn: Scenario, grid: int | Grid) -> Grid:
    """``grid`` itself when it was made for ``scn``'s model data, a new grid for an int."""
    scn = arms.ensure_ik(scn)
    if not isinstance(grid, Grid):
        return make_grid(scn, grid)
    if grid.made_for != _model_key(scn):
        diff = next(a[0] for a, b in zip(grid.made_for, _model_key(scn)) if a != b)
        raise ValueError(f"{scn.source}: {diff}: differs from the scenario the grid was made for "
                         "(make a new grid: only mu, safety and the limits and weights may change)")
    return grid

