"""A plan and its check: plan 3D1 with f_p(t) optimised, then read the fine-grid re-check and
the certificate (the plan is tightened until its rows are proven within their limits).

    python examples/plan.py
"""

import jaxgrasp

sol = jaxgrasp.plan("3D1", "vary")                  # JAX solver: N = 100, 4 constraint points per interval
print(f"t_e = {float(sol.t_e):.4f} s, J = {float(sol.objective):.4f}, status {sol.status_enum.label}")
print(f"outer/inner iterations: {int(sol.outer_iterations)}/{int(sol.inner_iterations)}")
ver = sol.verification                              # the fine-grid re-check: 4001 instants
for group, v in ver.violations.items():
    print(f"  {group:15s} worst violation {v:.3g}")
print("verified:", sol.verified, "| worst:", ver.worst())
cert = ver.certificate                              # bounds of every point row over the whole motion
for family, bound in cert.bound.items():
    print(f"  {family:15s} certified bound {bound:.3g} (sampled {cert.sampled[family]:.3g})")
print("certified:", sol.certified)
print("f_p(0) = {f_p0:.2f} N, f_p,max = {f_p_max:.2f} N, max joint-speed ratio {max_joint_speed_ratio:.3f}"
      .format(**ver.metrics))
rec = sol.to_plan().to_json()                       # what `solve --json` writes
print("JSON keys:", ", ".join(sorted(rec)[:12]), "...")

coarse = jaxgrasp.plan("3D1", "vary", N=20, constraint_points=1)   # a coarse grid, the nodes only
print(f"nodes only: status {coarse.status_enum.label}, verified {coarse.verified}, worst {coarse.verification.worst()}, "
      f"certified {coarse.certified}")
