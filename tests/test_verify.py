"""The fine-grid re-check (:mod:`jaxgrasp.ocp.verify`) on plans built by hand, against quantities
computed here without it: the statics of the held box from the path pose alone, joint speeds
from finite differences of the IK path, jerks and f_p bounds in closed form."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import cubic_nodes, cubic_sample, ik_speeds_fd, joint_path, rest_to_rest
from jaxgrasp.model import frames, path
from jaxgrasp.ocp import outcome, verify
from jaxgrasp.model.friction import NO_SLIP_NAMES
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import GRAVITY

N = 8
N_SAMPLES = 4001
SLOW, FAST = 2000.0, 1.6
"""s, durations of a quasi-static plan (its dynamic loads change the pad forces by < 0.1 mN)
and of one that exceeds the joint-speed and jerk limits."""
CONST = OCPOptions(variant="const", N=N)
_pose = jax.jit(path.object_pose)


def _check(scn, x, u, t_e, opts=CONST, objective=1.0):
    return verify.verify_plan(scn, opts, t_e, x, u, objective, N_SAMPLES)


def _static_rows(scn, s, fp):
    """The eight contact rows (N) of the box at rest at s under prestress fp, from the pose alone:
    f_{l,r} = -m g / 2 +- fp z_l, t_{l,r} = -r_BE{l,r} x f_{l,r} (the net torque is zero at rest)."""
    r, R = (np.asarray(a) for a in _pose(scn, jnp.asarray(s)))
    R0l = R @ np.asarray(frames.R_BL)                                   # (n, 3, 3), F_l in F_0
    z = R0l[:, :, 2]
    f_b = float(scn.mass) * np.array([0.0, 0.0, GRAVITY])               # m (r_ddot - g) at rest
    ex, ey = (float(a) for a in scn.com_offset)
    half = 0.5 * float(scn.size[0])
    mu = float(scn.mu * scn.safety)
    c = 2.0 / 3.0 * mu * float(scn.pad_radius)
    out = []
    for sign, off in ((1.0, [ex, ey, -half]), (-1.0, [ex, ey, half])):
        f = 0.5 * f_b + sign * fp * z
        t = -np.cross(np.einsum("nij,j->ni", R0l, np.asarray(off)), f)
        fl, tl = np.einsum("nji,nj->ni", R0l, f), np.einsum("nji,nj->ni", R0l, t)
        out.append((fl, tl[:, 2]))
    (fl, tl), (fr, tr) = out
    fT = lambda f: np.hypot(f[:, 0], f[:, 1])  # noqa: E731
    rows = [-fl[:, 2], fr[:, 2], fT(fl) / mu - fl[:, 2], fT(fr) / mu + fr[:, 2],
            tl / c - fl[:, 2], -tl / c - fl[:, 2], tr / c + fr[:, 2], -tr / c + fr[:, 2]]
    return np.stack(rows, -1)


def _refine(x, u, t_e):
    """The same continuous plan on twice as many intervals (nodes at the midpoints, jerks repeated)."""
    n = u.shape[0]
    t = np.arange(2 * n + 1) * t_e / (2 * n)
    return np.concatenate([cubic_sample(x, u, t_e, t[:-1]), x[-1:]]), np.repeat(u, 2, axis=0)


@pytest.fixture(scope="module")
def scn(scn_3d1):
    return scn_3d1


@pytest.fixture(scope="module")
def grid_times():
    return lambda t_e: np.linspace(0.0, t_e, N_SAMPLES)


@pytest.fixture(scope="module")
def fp_ok(scn):
    """A constant f_p that holds the box along the slow plan, halfway to fp_max."""
    s = cubic_sample(*rest_to_rest(N, SLOW), SLOW, np.linspace(0, SLOW, 801))[:, 0]
    need = float(np.max(_static_rows(scn, s, 0.0)))                     # each row falls with f_p at slope 1
    assert need < float(scn.fp_max) - 2.0
    return 0.5 * (need + float(scn.fp_max))


@pytest.fixture(scope="module")
def slow_ok(scn, fp_ok):
    x, u = rest_to_rest(N, SLOW, fp=fp_ok)
    return x, u, _check(scn, x, u, SLOW, objective=123.0)


@pytest.mark.slow
def test_a_plan_within_the_constraints_passes(scn, fp_ok, slow_ok, grid_times):
    x, u, ver = slow_ok
    assert ver.within(), ver.violations
    v = ver.violations
    assert set(v) == set(verify.VIOLATION_UNITS)
    for k in ("normal_force", "friction_cone", "torsion", "fp_bounds", "joint_speed", "jerk", "joint_path"):
        assert v[k] == 0.0, (k, v[k])
    assert v["boundary"] <= 1e-12 and v["continuity"] <= 1e-12
    m = ver.metrics
    assert (m["t_e"], m["objective"], m["f_p0"]) == (SLOW, 123.0, fp_ok)
    assert m["f_p_max"] == pytest.approx(fp_ok, rel=1e-14)
    assert m["f_p_mean"] == pytest.approx(fp_ok, rel=1e-12)
    assert ver.n_samples == N_SAMPLES
    np.testing.assert_array_equal(ver.samples["t"], grid_times(SLOW))
    ratio = np.abs(ik_speeds_fd(scn, x, u, SLOW, grid_times(SLOW), dt=1e-3)) / np.tile(np.asarray(scn.qdot_max), 2)
    assert m["max_joint_speed_ratio"] == pytest.approx(ratio.max(), rel=1e-6)
    assert ver.worst()[1] == max(v.values())


def test_metrics_of_a_varying_squeeze(scn, fp_ok):
    """f_p rest to rest from fp to fp + dfp on the profile of s: its time average is fp + dfp / 2
    (the profile is point-symmetric about t_e / 2), its maximum fp + dfp."""
    dfp = -3.0
    x, u = rest_to_rest(N, SLOW, fp=fp_ok, dfp=dfp)
    ver = _check(scn, x, u, SLOW, OCPOptions(variant="vary", N=N))
    assert ver.metrics["f_p_mean"] == pytest.approx(fp_ok + dfp / 2, rel=1e-12)
    assert ver.metrics["f_p_max"] == pytest.approx(fp_ok, rel=1e-12)
    assert ver.violations["boundary"] <= 1e-12 and ver.within()


def test_a_weak_squeeze_is_reported_by_row_with_its_magnitude(scn, grid_times):
    """f_p below what the box needs: the contact groups' violations are the largest static rows
    (computed from the pose, no jaxgrasp statics), and the status names the worst group."""
    fp = float(scn.fp_min) + 1.0
    x, u = rest_to_rest(N, SLOW, fp=fp)
    ver = _check(scn, x, u, SLOW)
    t = grid_times(SLOW)
    rows = _static_rows(scn, cubic_sample(x, u, SLOW, t)[:, 0], fp)
    groups = {"normal_force": rows[:, 0:2], "friction_cone": rows[:, 2:4], "torsion": rows[:, 4:8]}
    for name, g in groups.items():
        assert ver.violations[name] == pytest.approx(max(0.0, g.max()), abs=1e-3), name
    worst = max(groups, key=lambda k: groups[k].max())
    assert groups[worst].max() > 1.0
    assert ver.worst() == (worst, ver.violations[worst])
    assert ver.violations["fp_bounds"] == 0.0 and not ver.within()
    # the worst row by name, in the samples the report keeps (the pose-only statics agree on it)
    row = NO_SLIP_NAMES[int(np.argmax(ver.samples["no_slip"].max(axis=0)))]
    assert rows[:, NO_SLIP_NAMES.index(row)].max() == pytest.approx(rows.max(), abs=1e-3), row
    status, message = outcome.verified_status("converged", "", ver)
    assert status == outcome.UNVERIFIED and worst in message


@pytest.mark.parametrize("side", ["fp_min", "fp_max"])
def test_f_p_outside_its_bounds_by_the_exact_amount(scn, fp_ok, side):
    excess = 0.375
    fp = float(scn.fp_min) - excess if side == "fp_min" else float(scn.fp_max) + excess
    x, u = rest_to_rest(N, SLOW, fp=fp)
    ver = _check(scn, x, u, SLOW)
    assert ver.violations["fp_bounds"] == pytest.approx(excess, rel=1e-12)
    assert int(np.argmax(ver.samples["no_slip"][:, 8:].max(axis=0))) == NO_SLIP_NAMES[8:].index(side)


@pytest.fixture(scope="module")
def fast(scn, fp_ok):
    x, u = rest_to_rest(N, FAST, fp=fp_ok)
    return x, u, _check(scn, x, u, FAST)


def test_a_fast_plan_reports_joint_speed_and_jerk_with_their_magnitudes(scn, fast, grid_times):
    x, u, ver = fast
    t = grid_times(FAST)
    ratio = np.abs(ik_speeds_fd(scn, x, u, FAST, t)) / np.tile(np.asarray(scn.qdot_max), 2)
    assert ratio.max() > 1.05                                            # the plan is too fast
    assert ver.violations["joint_speed"] == pytest.approx(ratio.max() - 1.0, rel=1e-6)
    assert ver.metrics["max_joint_speed_ratio"] == pytest.approx(ratio.max(), rel=1e-6)
    jerk = np.max(np.abs(u) / np.asarray(scn.jerk_max)) - 1.0
    assert jerk > 0 and ver.violations["jerk"] == pytest.approx(jerk, rel=1e-12)
    assert not ver.within()
    # the fine grid catches the speed between the nodes
    at_nodes = np.abs(ik_speeds_fd(scn, x, u, FAST, np.arange(N + 1) * FAST / N)) / np.tile(np.asarray(scn.qdot_max), 2)
    assert ver.violations["joint_speed"] > at_nodes.max() - 1.0 + 1e-3
    # the object's speed: central differences of r(s(t))
    dt = 1e-5
    r = [np.asarray(_pose(scn, jnp.asarray(cubic_sample(x, u, FAST, t + d)[:, 0]))[0]) for d in (dt, -dt)]
    speed = np.linalg.norm((r[0] - r[1]) / (2 * dt), axis=-1)
    assert ver.metrics["max_speed"] == pytest.approx(speed.max(), rel=1e-6)


@pytest.mark.slow
def test_the_fine_grid_does_not_depend_on_the_nodes(scn, fast):
    """The same continuous plan on 2N intervals: same instants, same violations and metrics."""
    x, u, ver = fast
    x2, u2 = _refine(x, u, FAST)
    np.testing.assert_allclose(x2[::2], x, rtol=1e-12, atol=1e-12)
    ver2 = _check(scn, x2, u2, FAST, OCPOptions(N=2 * N))
    np.testing.assert_array_equal(ver2.samples["t"], ver.samples["t"])
    for k in ver.violations:
        if k != "continuity":
            assert ver2.violations[k] == pytest.approx(ver.violations[k], rel=1e-9, abs=1e-12), k
    assert ver2.violations["continuity"] <= 1e-12
    for k in ver.metrics:
        assert ver2.metrics[k] == pytest.approx(ver.metrics[k], rel=1e-9), k
    for k in ("s", "f_p", "s_dot", "no_slip", "ratio"):
        np.testing.assert_allclose(ver2.samples[k], ver.samples[k], rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_batch_check_equals_the_single_ones(scn, fast, slow_ok):
    x_f, u_f, ver_f = fast
    x_s, u_s, ver_s = slow_ok
    vers = verify.verify_batch([scn, scn, scn], CONST, np.array([FAST, SLOW, FAST]), np.stack([x_f, x_s, x_f]),
                               np.stack([u_f, u_s, u_f]), np.array([1.0, 123.0, 1.0]), N_SAMPLES)
    for got, want in zip(vers, [ver_f, ver_s, ver_f]):
        for k in want.violations:
            assert got.violations[k] == pytest.approx(want.violations[k], rel=1e-12, abs=1e-15), k
        for k in want.metrics:
            assert got.metrics[k] == pytest.approx(want.metrics[k], rel=1e-12), k


def test_boundary_and_continuity_measure_a_moved_node(scn, slow_ok):
    x, u, _ = slow_ok
    bad = x.copy()
    bad[-1, 0] += 1e-3                                      # s at the last node: off the end and the cubic
    ver = _check(scn, bad, u, SLOW)
    assert ver.violations["boundary"] == pytest.approx(1e-3, rel=1e-9)
    assert ver.violations["continuity"] == pytest.approx(1e-3, rel=1e-9)
    assert ver.worst()[0] in ("boundary", "continuity") and not ver.within()
    # the f_p rates at the ends are boundary conditions of the vary variant only
    bad = x.copy()
    bad[0, 3] = 0.25
    bad[1:] = cubic_nodes(bad[0], u, SLOW / N)[1:]
    assert _check(scn, bad, u, SLOW).violations["boundary"] <= 1e-12
    assert _check(scn, bad, u, SLOW, OCPOptions(variant="vary", N=N)).violations["boundary"] == pytest.approx(0.25)


@pytest.mark.slow
def test_full_form_joint_angles_off_the_ik_path(scn, slow_ok):
    x, u, ver = slow_ok
    ql, qr = joint_path(scn, jnp.asarray(x[:, 0]))
    x18 = np.concatenate([x, np.asarray(ql), np.asarray(qr)], -1)
    full = OCPOptions(formulation="full", N=N)
    x18[:, 9] += 2 * np.pi                                  # a whole turn is the same pose
    assert _check(scn, x18, u, SLOW, full).violations["joint_path"] <= 1e-9
    x18[5, 10] += 0.01
    ver18 = _check(scn, x18, u, SLOW, full)
    assert ver18.violations["joint_path"] == pytest.approx(0.01, rel=1e-6)
    for k in ver.violations:                                # the fine grid reads only the (s, f_p) states
        if k != "joint_path":
            assert ver18.violations[k] == pytest.approx(ver.violations[k], rel=1e-12, abs=1e-15), k


@pytest.mark.parametrize("where", ["x", "u", "t_e"])
def test_a_non_finite_plan_is_refused(scn, slow_ok, where):
    x, u, _ = slow_ok
    x, u, t_e = x.copy(), u.copy(), SLOW
    if where == "x":
        x[3, 1] = np.nan
    elif where == "u":
        u[2, 0] = np.inf
    else:
        t_e = np.nan
    with pytest.raises(ValueError, match=rf"\b{where} has non-finite"):
        _check(scn, x, u, t_e)
    with pytest.raises(ValueError, match=rf"\b{where} has non-finite"):
        verify.verify_batch([scn], CONST, np.array([t_e]), x[None], u[None], np.array([1.0]), N_SAMPLES)


def test_a_coarse_grid_is_refused(scn, slow_ok):
    x, u, _ = slow_ok
    with pytest.raises(ValueError, match="n_samples"):
        verify.verify_plan(scn, CONST, SLOW, x, u, 1.0, n_samples=1000)
