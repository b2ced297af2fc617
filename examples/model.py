"""The model as pure JAX functions: the no-slip rows and joint speeds at one path state, and a
derivative with respect to a scenario field.

    python examples/model.py
"""

import jax
import jaxgrasp
from jaxgrasp.model import arms, friction

scn = jaxgrasp.load_scenario("6D1")               # bundled name or TOML path; validated only
scn = arms.resolve_ik(scn)                        # IK branches chosen, path checked (for arms.*)
s, s_dot, s_ddot, f_p = 0.3, 0.2, 0.1, 25.0       # a path state and a squeeze force (N)
g = friction.no_slip_constraints(scn, s, s_dot, s_ddot, f_p)     # 10 rows, <= 0 when satisfied (N)
qd = arms.joint_speeds_path(scn, s, s_dot)                       # 12 joint speeds (rad/s)
dg_dmu = jax.grad(lambda mu: friction.no_slip_constraints(scn.replace(mu=mu), s, s_dot, s_ddot, f_p)[2])(scn.mu)
for name, v in zip(friction.NO_SLIP_NAMES, g):
    print(f"  {name:16s} {float(v):9.3f} N")
print("joint speeds [rad/s]:", qd.round(3))
print(f"d({friction.NO_SLIP_NAMES[2]})/dmu = {float(dg_dmu):.3f} N")
batch = jax.vmap(lambda s: friction.no_slip_constraints(scn, s, s_dot, s_ddot, f_p))(jax.numpy.linspace(0, 1, 5))
print("rows at 5 values of s:", batch.shape)
