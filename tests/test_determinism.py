"""Determinism on the CPU: the same JAX solve run twice gives the same bits.

Uses test_planner's options (3D1 const, reduced, N = 20, node-only), so in a full run the
compilation is shared with that module. The two solves are separate calls of the compiled
program on separately loaded scenarios. (The CasADi reference's twin test is in
test_casadi_ref.py.)
"""

import pytest
import jax
import numpy as np

from jaxgrasp.planning import planner
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import bundled_path, load_scenario

OPTS = OCPOptions(variant="const", formulation="reduced", N=20, constraint_points=1)


@pytest.mark.slow
def test_jax_solve_twice_is_bit_identical():
    sols = [jax.tree_util.tree_map(np.asarray, jax.block_until_ready(
        planner.solve_ocp(load_scenario(bundled_path("3D1")), OPTS))) for _ in range(2)]
    a, b = sols
    assert a.status_enum == b.status_enum and a.converged
    assert int(a.inner_iterations) == int(b.inner_iterations)
    for name in ("t_e", "objective", "x", "u"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    la, lb = jax.tree_util.tree_leaves(a.multipliers), jax.tree_util.tree_leaves(b.multipliers)
    assert all(np.array_equal(p, q) for p, q in zip(la, lb))
