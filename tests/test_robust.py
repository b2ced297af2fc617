"""Robust plans: the uncertainty set, its exact worst-case corners, the robust OCP
inside the project's solver and its fine-grid re-check over the set.

Two solver programs besides the nominal one (R = 1 and R = 4 realisations, N = 20)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.model import arms, friction, path, uncertainty as robust
from jaxgrasp.planning import planner, robust as robust_plan
from jaxgrasp.cli import solve
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import load_scenario

OPTS = OCPOptions(N=20)
SET = ["mu=0.40:0.50", "mass=1.82:2.22", "com_offset.0=0.02:0.04"]


@pytest.fixture(scope="module")
def scn():
    return arms.resolve_ik(load_scenario("3D1"))


@pytest.fixture(scope="module")
def robust_3d1(scn):
    return robust_plan.solve_robust(scn, robust.parse_spec(SET, scn), OPTS, draws=1000, seed=3)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["3D1", "6D1"])
def test_realised_wrench_components_are_the_models(name):
    """The realisation's pad wrench from the anchor's (mass scaling, COM shift) equals the model's."""
    scn = load_scenario(name)
    s = jnp.linspace(0.03, 0.97, 9)
    basis = jnp.array([0.8, -0.4, 1.0, 21.0])
    geo = path.path_geometry(scn, s)
    other = scn.replace(mass=2.41, com_offset=[-0.012, 0.017])
    want = friction.local_coefficients(other, path.path_geometry(other, s)) @ basis
    got = robust.realise_local(scn, friction.local_coefficients(scn, geo) @ basis, basis[3], other.mass,
                               other.com_offset)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * float(jnp.max(jnp.abs(want))))
    assert float(jnp.max(jnp.abs(got - friction.local_coefficients(scn, geo) @ basis))) > 0.01


@pytest.mark.slow
@pytest.mark.parametrize("name", ["3D1", "6D1"])
def test_worst_corners_bound_every_realisation(name):
    """Each contact condition's worst value over 500 random realisations is at most its worst
    over the corners the OCP imposes (mu_lo, R_lo, mass and COM corners), at random motion states."""
    scn = load_scenario(name)
    spec = robust.parse_spec(["mu=0.35:0.55", "mass=1.6:2.4", "com_offset.0=-0.02:0.04",
                              "com_offset.1=-0.01:0.02", "pad_radius=0.03:0.06"], scn)
    imposed = robust.as_set(robust.worst_vertices(spec, scn), scn)
    sampled = robust.as_set(robust.draws(spec, scn, 500, seed=1), scn)
    key = jax.random.split(jax.random.PRNGKey(0), 4)
    n = 64
    z = (jax.random.uniform(key[0], (n,)), jax.random.uniform(key[1], (n,), minval=0.0, maxval=0.4),
         jax.random.uniform(key[2], (n,), minval=-2.0, maxval=2.0), jax.random.uniform(key[3], (n,), minval=5.0, maxval=50.0))

    @jax.jit
    def rows(rs):
        return jax.vmap(lambda a, b, c, d: robust.contact_rows_direct(scn, rs, a, b, c, d, 1e-3))(*z)

    def worst(rs):
        # per pad: normal, cone, torsion (the pair's max |t_N|/c - f_N: one row of a pair alone may grow with c)
        g = np.asarray(rows(rs))[:, :-2].reshape(n, -1, friction.N_SLIP)
        pairs = [g[..., 0], g[..., 1], g[..., 2], g[..., 3], g[..., 4:6].max(-1), g[..., 6:8].max(-1)]
        return np.stack(pairs, -1).max(1)

    g_imp, g_smp = worst(imposed), worst(sampled)
    assert len(robust.worst_vertices(spec, scn)) == 8 and len(robust.vertices(spec, scn)) == 32
    assert np.all(g_smp <= g_imp + 1e-9)
    assert np.mean(g_imp - g_smp) > 1e-3        # the draws do not all sit on the corners


@pytest.mark.slow
def test_degenerate_set_is_the_nominal_plan(scn):
    """mu_lo = mu_hi (= 0.5, not the scenario's), no mass or COM spread: the nominal plan at mu = 0.5."""
    spec = robust.parse_spec(["mu=0.5:0.5", f"mass={float(scn.mass)}:{float(scn.mass)}"], scn)
    rp = robust_plan.solve_robust(scn, spec, OPTS, draws=100)
    nom = planner.solve_ocp(scn.replace(mu=0.5), OPTS)
    sol = rp.solution
    assert sol.converged and nom.converged and len(rp.imposed) == 1
    assert abs(float(sol.t_e) - float(nom.t_e)) <= 1e-6 * float(nom.t_e)
    np.testing.assert_allclose(np.asarray(sol.x), np.asarray(nom.x), atol=1e-5)
    assert rp.check.worst <= robust_plan.FRICTION_TOL


@pytest.mark.slow
def test_robust_plan_holds_over_the_set(scn, robust_3d1):
    rp = robust_3d1
    assert rp.solution.converged, rp.message
    assert len(rp.imposed) == 4 and len(rp.check.vertices) == 8 and rp.check.draws == 1000
    assert rp.check.vertex_violations.shape == (8, 4) and rp.check.draw_violations.shape == (1000, 4)
    assert rp.check.within(), rp.check.to_json()["vertex_violations"]
    assert rp.check.binding and all(b["row"] in friction.NO_SLIP_NAMES for b in rp.check.binding)
    # the re-check can fail: the nominal plan (mu = 0.5, the scenario's mass and COM) fails over the set
    nom = planner.solve_ocp(scn.replace(mu=0.5), OPTS)
    chk = robust_plan.check(scn, rp.spec, nom.t_e, nom.x, nom.u, draws=1000, seed=3)
    assert not chk.within() and chk.worst > 10 * rp.check.worst


def test_set_with_an_infeasible_realisation_names_it(scn):
    spec = robust.parse_spec(["mu=0.1:0.5", "mass=1.9:2.1"], scn)
    rp = robust_plan.solve_robust(scn, spec, OPTS)
    assert rp.status == "infeasible" and rp.solution is None
    assert rp.infeasible_realisation["mu"] == 0.1
    assert "mu=0.1 " in rp.message and "static certificate" in rp.message


@pytest.mark.parametrize("item, words", [
    ("mu=0.5:0.4", ["mu", "0.5", "0.4", "lo"]),
    ("name=1:2", ["name", "not a numeric scenario field"]),
    ("fp_max=40:50", ["fp_max", "cannot span"]),
    ("mass=-1:2", ["mass", "-1", "> 0"]),
    ("mu=abc:0.5", ["mu", "'abc'", "not a number"]),
    ("com_offset.1=0.05:0.07", ["com_offset", "0.07", "box face"]),
    ("mu", ["mu", "KEY=LO:HI"]),
])
def test_bad_specs_name_field_and_value(scn, item, words, capsys):
    with pytest.raises(robust.RobustError) as exc:
        robust.parse_spec([item], scn)
    msg = str(exc.value)
    assert "\n" not in msg and all(w in msg for w in words), msg
    assert solve.main(["3D1", "--N", "20", "--robust", item]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error:") and words[0] in err


@pytest.mark.slow
def test_cli_writes_the_robust_key(robust_3d1, tmp_path, capsys):
    out = tmp_path / "plan.json"
    rc = solve.main(["3D1", "--N", "20", *[a for s in SET for a in ("--robust", s)], "--robust-seed", "3",
                     "--json", str(out)])
    rec = json.loads(out.read_text())
    r = rec["robust"]
    assert rc == (0 if rec["status"] == "converged" else 1)
    assert r["set"] == {"mu": [0.4, 0.5], "mass": [1.82, 2.22], "com_offset.0": [0.02, 0.04]}
    assert r["draws"] == 1000 and len(r["vertices"]) == 8
    assert r["worst_vertex_violation_N"] == pytest.approx(robust_3d1.check.worst_vertex, abs=1e-9)
    assert r["worst_violation_N"] <= robust_plan.FRICTION_TOL and r["binding"]
    assert rec["t_e"] == pytest.approx(float(robust_3d1.solution.t_e), rel=1e-9)
