"""The enclosure of the point rows between the nodes (jaxgrasp.ocp.enclosure, certify): it
contains dense samples of the tabulated model (evaluated independently, through the
solver's own Hermite evaluation and no-slip rows in JAX) on random intervals of every
bundled path, it is tight where it matters, it matches hand-derived bounds, and it catches
a narrow peak that the 4,001-instant check misses."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import resolved

from jaxgrasp.model import arms, friction, hermite
from jaxgrasp.ocp import certify, enclosure, verify
from jaxgrasp.ocp.certify import GAP, TOLERANCE
from jaxgrasp.ocp.enclosure import FAMILY_ROWS
from jaxgrasp.ocp.options import OCPOptions

# ---------------------------------------------------------------------------------------
# Polynomial bounds against hand-derived ones
# ---------------------------------------------------------------------------------------


def test_bernstein_range_of_hand_derived_polynomials():
    # t - t^2: Bernstein coefficients (degree 2) 0, 1/2, 0; the true range is [0, 1/4]
    lo, hi = enclosure.bernstein_range(np.array([0.0, 1.0, -1.0]))
    assert lo == 0.0 and hi == pytest.approx(0.5)
    # (2t - 1)^3 = -1 + 6t - 12t^2 + 8t^3 is monotone: its hull is exactly [-1, 1]
    lo, hi = enclosure.bernstein_range(np.array([-1.0, 6.0, -12.0, 8.0]))
    assert (lo, hi) == (pytest.approx(-1.0), pytest.approx(1.0))


def test_bernstein_range_contains_random_polynomials():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(200, 20)) / np.arange(1, 21) ** 0.5
    lo, hi = enclosure.bernstein_range(a)
    t = np.linspace(0.0, 1.0, 20001)
    vals = enclosure.polyval(a[:, None, :], t[None, :])
    assert np.all(vals.max(1) <= hi + 1e-12) and np.all(vals.min(1) >= lo - 1e-12)


def test_compose_and_polymul_against_numpy():
    rng = np.random.default_rng(1)
    c, t = rng.normal(size=(3, 2, 6)), rng.normal(size=(3, 4))
    out = enclosure.compose(c, t)
    z = np.linspace(0, 1, 7)
    ref = np.polynomial.polynomial.polyval(np.polynomial.polynomial.polyval(z, t[1]), c[1, 0])
    np.testing.assert_allclose(enclosure.polyval(out[1, 0], z), ref, rtol=1e-12)
    assert out.shape == (3, 2, 16)


def test_cone_bound_hand_derived():
    # f_T = (t, 1 - t), f_N = 0, mu = 1: |f_T| peaks at 1 at both ends; the AM-GM bound with
    # x = |f_T(1/2)| = sqrt(1/2) is (1/2 + 1)/(2 sqrt(1/2)) at the ends, above 1, and the
    # interval bound sqrt(1 + 1) = sqrt 2: the smaller, 1.0607, is the answer
    fx, fy, fn = np.array([[0.0, 1.0]]), np.array([[1.0, -1.0]]), np.array([[0.0]])
    ub = enclosure._cone_upper(fx, fy, fn, fx * 0, fy * 0, fn * 0, 1.0)
    assert ub[0] == pytest.approx(1.5 / (2 * np.sqrt(0.5)), rel=1e-12) and ub[0] >= 1.0


# ---------------------------------------------------------------------------------------
# Containment on random intervals of every bundled path
# ---------------------------------------------------------------------------------------

N_DENSE = 100_000


def _random_plan(seed: int):
    """Six unrelated intervals (each from its own start state: the enclosure reads each
    interval alone): four inside the path, one running past s = 1, one below s = 0."""
    rng = np.random.default_rng(seed)
    N, h = 6, 0.1
    x = np.zeros((N + 1, 6))
    x[:, 0] = rng.uniform(0.03, 0.9, N + 1)
    x[:, 1] = rng.uniform(15.0, 40.0, N + 1)
    x[:, 2] = rng.uniform(0.05, 0.4, N + 1)
    x[:, 3] = rng.uniform(-20.0, 20.0, N + 1)
    x[:, 4] = rng.uniform(-2.0, 2.0, N + 1)
    x[:, 5] = rng.uniform(-100.0, 100.0, N + 1)
    u = np.stack([rng.uniform(-30.0, 30.0, N), rng.uniform(-2000.0, 2000.0, N)], -1)
    x[4, 0], x[4, 2] = 0.985, 0.4             # past s = 1
    x[5, 0], x[5, 2], x[5, 4] = 0.004, -0.2, 0.5   # below s = 0
    return N * h, x, u


@jax.jit
def _dense_rows(scn, table, pieces, x6, uk, tau):
    """The 34 point rows of the tabulated model at tau in one interval, as the solver's point
    rows compute them (hermite.evaluate, friction.no_slip_from_local), exact norms, s clipped."""
    from jaxgrasp.ocp.problem import propagate

    xs = jax.vmap(lambda t: propagate(x6, uk, t))(tau)
    s, fp, sd, sdd = jnp.clip(xs[:, 0], 0.0, 1.0), xs[:, 1], xs[:, 2], xs[:, 4]
    phi = jax.vmap(lambda s_: hermite.evaluate(table, s_, pieces))(s)
    local = jnp.einsum("nij,jn->ni", phi[:, 12:].reshape(-1, 8, 4), jnp.stack([sd * sd, sdd, jnp.ones_like(sd), fp]))
    ns = friction.no_slip_from_local(scn, local, fp, eps=0.0)
    r = phi[:, :12] * sd[:, None] / jnp.concatenate([scn.qdot_max, scn.qdot_max])
    return jnp.concatenate([ns, r - 1.0, -r - 1.0], -1)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["3D1", "3D2", "6D1", "6D2"])
def test_enclosure_contains_dense_samples(name):
    scn = resolved(name)
    table, pieces = certify.feature_table(scn)
    t_e, x, u = _random_plan(hash(name) % 1000)
    cert = certify.certify_plan(scn, t_e, x, u)
    h = t_e / u.shape[0]
    tau = jnp.linspace(0.0, h, N_DENSE)
    for k in range(u.shape[0]):
        dense = np.asarray(_dense_rows(scn.unlabelled(), jnp.asarray(table), pieces, jnp.asarray(x[k]),
                                       jnp.asarray(u[k]), tau))
        top = dense.max(0)
        # every row on every interval: the dense maximum is below the bound (to the
        # reference's own rounding, 1e-12 of the row's size)
        slack = 1e-12 * (1.0 + np.abs(dense).max(0))
        assert np.all(top <= cert.rows[k] + slack), (name, k, np.max(top - cert.rows[k]))
    for f in FAMILY_ROWS:
        assert cert.bound[f] >= cert.sampled[f] - 1e-12


@pytest.mark.slow
def test_enclosure_is_tight_on_smooth_intervals():
    """Per family, the certified worst value is within twice the stopping gap of the densest
    sampled maximum: GAP (1e-5 N, 1e-6 of qdot_max) or REL_GAP (1e-4) of the value, the larger."""
    scn = resolved("6D1")
    table, pieces = certify.feature_table(scn)
    t_e, x, u = _random_plan(7)
    x, u = x[:4], u[:3]                      # interior intervals
    t_e = 0.3
    cert = certify.certify_plan(scn, t_e, x, u)
    tau = jnp.linspace(0.0, 0.1, N_DENSE)
    dense = np.max([np.asarray(_dense_rows(scn.unlabelled(), jnp.asarray(table), pieces, jnp.asarray(x[k]),
                                           jnp.asarray(u[k]), tau)).max(0) for k in range(3)], 0)
    for f, rows in FAMILY_ROWS.items():
        top = dense[list(rows)].max()
        assert top <= cert.bound[f] <= top + 2 * max(GAP[f], enclosure.REL_GAP * abs(top)), (f, cert.bound[f] - top)


@pytest.mark.slow
def test_enclosure_contains_the_exact_kinematics_to_the_table_gap(scn_6d1):
    """Against the closed-form IK and path geometry (not the table): the dense exact rows stay
    below the bound plus the table's sampled gap (the part the certificate does not enclose)."""
    t_e, x, u = _random_plan(3)
    cert = certify.certify_plan(scn_6d1, t_e, x, u)
    t = np.linspace(0.0, t_e, 20001)
    xs = np.asarray(verify.sample_trajectory(t_e, jnp.asarray(x), jnp.asarray(u), jnp.asarray(t)))
    s = np.clip(xs[:, 0], 0.0, 1.0)
    ns = np.asarray(friction.no_slip_constraints(scn_6d1, s, xs[:, 2], xs[:, 4], xs[:, 1], eps=0.0))
    qd = np.asarray(arms.joint_speeds_path(scn_6d1, s, xs[:, 2]))
    ratio = np.abs(qd) / np.concatenate([scn_6d1.qdot_max, scn_6d1.qdot_max])
    for f, rows in FAMILY_ROWS.items():
        exact = ratio.max() - 1.0 if f == "joint_speed" else ns[:, list(rows)].max()
        assert exact <= cert.bound[f] + 1e-7, (f, exact, cert.bound[f])


# ---------------------------------------------------------------------------------------
# A narrow peak between the fine grid's instants
# ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_planted_peak_is_caught_by_the_certificate_and_missed_by_the_fine_grid(scn_3d1):
    """s moves at constant speed (N = 2000 intervals: the 4,001 instants fall on tau = 0 and
    h/2 of each), except one interval whose s_dot is a parabola peaking 1 % higher at h/4 and
    back to the base speed at both instants; each joint's qdot_max is set so that the base
    speed uses at most 99.9 % of it, and exactly that at the interval of one joint's most
    interior peak. The fine grid sees 0.999; the peak is ~1.009."""
    N, t_e = 2000, 5.0
    h, base, A = t_e / N, 1.0 / t_e, 0.01 / t_e
    s_grid = np.linspace(0.0, 1.0, 20001)
    dq = np.abs(np.concatenate(arms.joint_path_derivative(scn_3d1, jnp.asarray(s_grid)), -1))
    need = dq * base / np.concatenate([scn_3d1.qdot_max, scn_3d1.qdot_max])
    per_joint = np.maximum(need[:, :6], need[:, 6:])             # (s, joint), qdot_max is per joint
    top = per_joint.max(0)
    where = s_grid[np.argmax(per_joint, 0)]
    jt = int(np.argmin(np.where(top > 0, np.abs(where - 0.5), np.inf)))   # the most interior peak
    k0 = int(where[jt] * N)
    qmax = np.where(top > 0, np.asarray(scn_3d1.qdot_max) * top / 0.999, np.asarray(scn_3d1.qdot_max))
    scn = dataclasses.replace(scn_3d1, qdot_max=jnp.asarray(qmax))
    x = np.zeros((N + 1, 6))
    x[:, 0], x[:, 1], x[:, 2] = np.arange(N + 1) / N, 30.0, base
    u = np.zeros((N, 2))
    jmag = 32 * A / h**2                     # s_dot(tau) = base + A - jmag/2 (tau - h/4)^2
    x[k0, 2], x[k0, 4], u[k0, 0] = base + A - jmag * h**2 / 32, jmag * h / 4, -jmag
    ver = verify.verify_plan(scn, OCPOptions(N=N), t_e, x, u, 0.0)
    assert ver.violations["joint_speed"] == 0.0            # missed by the 4,001 instants
    cert = ver.certificate
    assert cert.bound["joint_speed"] > 0.005 and not cert.certified
    assert cert.interval["joint_speed"] == k0
    # the true peak (dense exact kinematics on the interval) is inside the bound
    t = k0 * h + np.linspace(0.0, h, 10001)
    xs = np.asarray(verify.sample_trajectory(t_e, jnp.asarray(x), jnp.asarray(u), jnp.asarray(t)))
    qd = np.asarray(arms.joint_speeds_path(scn, jnp.asarray(xs[:, 0]), jnp.asarray(xs[:, 2])))
    true_peak = np.max(np.abs(qd) / np.concatenate([qmax, qmax])) - 1.0
    assert 0.005 < true_peak <= cert.bound["joint_speed"] + 1e-7
    assert cert.bound["joint_speed"] <= true_peak + 2 * GAP["joint_speed"] + TOLERANCE["joint_speed"]
