"""The arms along the object path: flange geometry, twists vs finite differences, the joint
path's derivative vs finite differences, the two routes to joint speeds (q'(s) s_dot and
J^-1 xi), resolve_ik on the bundled scenarios and on broken ones, vmap and jit."""

from __future__ import annotations

import copy
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.model import arms, frames, path
from jaxgrasp.model import kinematics as K
from jaxgrasp.model.scenario import BUNDLED, ScenarioError, bundled_path, load_scenario, scenario_from_dict

S = np.linspace(0.01, 0.99, 48)
"""Path parameters used by the jitted checks (one shape, one compilation each)."""


def _data(name: str) -> dict:
    return tomllib.loads(bundled_path(name).read_text())


@pytest.fixture(scope="module")
def scn():
    """6D2: position and orientation both vary; both arms cross +-pi in a raw IK angle."""
    return arms.resolve_ik(load_scenario(bundled_path("6D2")))


@jax.jit
def _everything(scn, s, s_dot):
    ql, qr = arms.joint_path(scn, s)
    dql, dqr = arms.joint_path_derivative(scn, s)
    return dict(
        q=jnp.stack([ql, qr]), dq=jnp.stack([dql, dqr]),
        speeds=arms.joint_speeds_path(scn, s, s_dot),
        velocities=arms.joint_velocities(scn, ql, qr, s, s_dot),
        T=jnp.stack(arms.flange_targets(scn, s)),
        xi=jnp.stack(arms.flange_twists(scn, s, s_dot)),
    )


@pytest.fixture(scope="module")
def ev(scn):
    sd = 0.3 + S
    return _everything(scn, jnp.asarray(S), jnp.asarray(sd)), sd


# ---------------------------------------------------------------------------------------
# Bundled scenarios
# ---------------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenarios_resolve(name):
    scn = arms.resolve_ik(load_scenario(bundled_path(name)))
    assert scn.ik_branch.dtype == jnp.int32 and scn.ik_branch.shape == (2,)
    assert scn.ik_wrap.shape == (2, 6)
    np.testing.assert_allclose(np.asarray(scn.ik_wrap) / (2 * np.pi),
                               np.round(np.asarray(scn.ik_wrap) / (2 * np.pi)), atol=1e-12)
    rep = arms.path_report(scn)
    # the seeds came from the same model: q(0) equals them
    assert np.abs(rep["q_left"][0] - np.asarray(scn.q0_left)).max() < 1e-6
    assert np.abs(rep["q_right"][0] - np.asarray(scn.q0_right)).max() < 1e-6
    for side in arms.SIDES:
        assert rep[f"sigma_min_{side}"].min() > 0.2          # far from singular (measured ~0.27)
        assert np.abs(rep[f"dq_{side}"]).max() < 30.0         # measured 11.6 .. 20.0 rad
        steps = np.abs(np.diff(rep[f"q_{side}"], axis=0)).max()
        assert steps < 0.03                                   # continuous, no 2 pi jumps


# ---------------------------------------------------------------------------------------
# Geometry, twists, joint path
# ---------------------------------------------------------------------------------------

@pytest.mark.slow
def test_flange_targets_geometry(scn, ev):
    """In F_0 the flanges face each other across the box: p_r - p_l = R [w + 2 pad, 0, 0],
    left z_tool = +x_b, right z_tool = -x_b, both x_tool = +z_b."""
    out, _ = ev
    r, R = (np.asarray(x) for x in jax.jit(path.object_pose)(scn, jnp.asarray(S)))
    W = []
    for j, (xyz, rpy) in enumerate(((scn.left_base_xyz, scn.left_base_rpy),
                                    (scn.right_base_xyz, scn.right_base_rpy))):
        W.append(np.asarray(frames.base_transform(xyz, rpy)) @ np.asarray(out["T"][j]))
    Wl, Wr = W
    gap = float(scn.width) + 2 * float(scn.pad_offset)
    np.testing.assert_allclose(Wr[:, :3, 3] - Wl[:, :3, 3], R @ np.array([gap, 0.0, 0.0]), atol=1e-12)
    np.testing.assert_allclose(Wl[:, :3, 2], R[:, :, 0], atol=1e-12)
    np.testing.assert_allclose(Wr[:, :3, 2], -R[:, :, 0], atol=1e-12)
    np.testing.assert_allclose(Wl[:, :3, 0], R[:, :, 2], atol=1e-12)
    np.testing.assert_allclose(Wr[:, :3, 0], R[:, :, 2], atol=1e-12)
    # contact point E_l = r + R [-w/2, -e_y, e_x] (eq. 16 through R_BL)
    ex, ey = np.asarray(scn.com_offset)
    E_l = r + R @ np.array([-float(scn.width) / 2, -ey, ex])
    np.testing.assert_allclose(Wl[:, :3, 3] + float(scn.pad_offset) * Wl[:, :3, 2], E_l, atol=1e-12)


def test_joint_path_reaches_targets(ev):
    out, _ = ev
    T = K.forward_kinematics(np.asarray(out["q"]), xp=np)
    err = np.abs(T - np.asarray(out["T"])).max()
    assert err < 1e-10, err


def test_flange_twists_vs_finite_differences(scn, ev):
    out, sd = ev
    h = 1e-6
    zero = jnp.zeros(len(S))
    Tp = np.asarray(_everything(scn, jnp.asarray(S + h), zero)["T"])
    Tm = np.asarray(_everything(scn, jnp.asarray(S - h), zero)["T"])
    T = np.asarray(out["T"])
    v = (Tp[..., :3, 3] - Tm[..., :3, 3]) / (2 * h) * sd[:, None]
    Wm = (Tp[..., :3, :3] - Tm[..., :3, :3]) / (2 * h) @ np.swapaxes(T[..., :3, :3], -1, -2)
    w = np.stack([Wm[..., 2, 1], Wm[..., 0, 2], Wm[..., 1, 0]], -1) * sd[:, None]
    xi = np.asarray(out["xi"])
    assert np.abs(xi[..., :3] - v).max() < 1e-7
    assert np.abs(xi[..., 3:] - w).max() < 1e-7
    assert np.abs(w).max() > 0.05                          # the path does rotate the box


def test_joint_path_derivative_vs_finite_differences(scn, ev):
    out, _ = ev
    h = 1e-6
    zero = jnp.zeros(len(S))
    qp = np.asarray(_everything(scn, jnp.asarray(S + h), zero)["q"])
    qm = np.asarray(_everything(scn, jnp.asarray(S - h), zero)["q"])
    fd = (qp - qm) / (2 * h)
    dq = np.asarray(out["dq"])
    assert np.all(np.isfinite(dq))
    err = np.abs(dq - fd).max() / np.abs(dq).max()
    assert err < 1e-7, err


def test_two_routes_to_joint_speeds(ev):
    """Reduced q'(s) s_dot (derivative of the IK) vs full J(q)^-1 xi at q = q(s)."""
    out, _ = ev
    a, b = np.asarray(out["speeds"]), np.asarray(out["velocities"])
    assert a.shape == (len(S), 12)
    err = np.abs(a - b).max()
    assert err < 1e-8, err
    np.testing.assert_allclose(a[:, :6] / (0.3 + S)[:, None], np.asarray(out["dq"][0]), atol=1e-12)


def test_joint_path_is_continuous_across_pi(scn):
    """The raw IK angles of 6D2 wrap across +-pi; the joint path does not, and it equals
    the unwrapped IK branch plus ik_wrap."""
    s = np.linspace(0.0, 1.0, 1001)
    T = np.asarray(arms._grid_targets(arms._canonical(scn), jnp.asarray(s)))
    q_all, valid = K.inverse_kinematics(T, xp=np)
    rep = arms.path_report(scn)
    crossed = False
    for j, side in enumerate(arms.SIDES):
        raw = q_all[j][:, int(scn.ik_branch[j])]
        assert valid[j][:, int(scn.ik_branch[j])].all()
        crossed |= bool(np.abs(np.diff(raw, axis=0)).max() > np.pi)
        ref = np.unwrap(raw, axis=0) + np.asarray(scn.ik_wrap[j])
        np.testing.assert_allclose(rep[f"q_{side}"], ref, atol=1e-12)
    assert crossed
    # the JAX joint path agrees with the unwrapped reference at the test points
    ql, qr = jax.jit(arms.joint_path)(scn, jnp.asarray(s[::125]))
    np.testing.assert_allclose(np.asarray(ql), rep["q_left"][::125], atol=1e-10)
    np.testing.assert_allclose(np.asarray(qr), rep["q_right"][::125], atol=1e-10)


# ---------------------------------------------------------------------------------------
# vmap and jit
# ---------------------------------------------------------------------------------------

def _stack(scns):
    return jax.tree.map(lambda *x: jnp.stack(x), *scns)


@pytest.mark.slow
def test_vmap_over_scenarios_and_jit_once(scn):
    """A batch of scenarios (varied mass and pad thickness) through one vmapped, jitted
    call; a second batch with other numbers (com_offset) reuses the compilation."""
    traces = []

    def speeds(scn, s, s_dot):
        traces.append(1)
        return arms.joint_speeds_path(scn, s, s_dot)

    f = jax.jit(jax.vmap(speeds, in_axes=(0, None, None)))
    batch = [scn.replace(mass=m, pad_offset=p) for m, p in ((1.0, 0.03), (2.0, 0.03), (3.0, 0.04))]
    s, sd = jnp.asarray(S), jnp.asarray(0.3 + S)
    out = np.asarray(f(_stack(batch), s, sd))
    assert out.shape == (3, len(S), 12)
    single = np.asarray(_everything(batch[2], s, sd)["speeds"])
    np.testing.assert_allclose(out[2], single, atol=1e-12)
    np.testing.assert_allclose(out[0], out[1], atol=1e-14)          # mass is not kinematic
    assert np.abs(out[2] - out[0]).max() > 1e-4                     # pad thickness is
    other = [x.replace(com_offset=jnp.array([0.02, 0.01])) for x in batch]
    out2 = np.asarray(f(_stack(other), s + 1e-3, sd))
    assert np.all(np.isfinite(out2)) and np.abs(out2 - out).max() > 1e-6
    assert len(traces) == 1


# ---------------------------------------------------------------------------------------
# resolve_ik: branch choice and errors
# ---------------------------------------------------------------------------------------

def test_no_seeds_picks_elbow_up_best_branch():
    d = _data("3D1")
    d.pop("ik")
    scn = arms.resolve_ik(scenario_from_dict(d, source="noseed.toml"))
    assert not scn.has_seeds
    s = np.linspace(0.0, 1.0, 1001)
    T = np.asarray(arms._grid_targets(arms._canonical(scn), jnp.asarray(s)))
    q_all, valid = K.inverse_kinematics(T, xp=np)
    for j, (xyz, rpy) in enumerate(((scn.left_base_xyz, scn.left_base_rpy),
                                    (scn.right_base_xyz, scn.right_base_rpy))):
        R_b = np.asarray(frames.rotation_rpy(rpy))
        up = K.elbow_up(q_all[j][0], R_b, xp=np)
        sig = K.sigma_min(K.jacobian(q_all[j], xp=np), xp=np).min(0)     # (8,)
        cand = [k for k in range(8) if up[k] and valid[j][:, k].all()]
        b = int(scn.ik_branch[j])
        assert b in cand
        assert sig[b] == pytest.approx(max(sig[k] for k in cand))
        # elbow up in F_0: the elbow lies above the shoulder-wrist line
        F = K.link_frames(q_all[j][0, b], xp=np)
        Fw = np.asarray(frames.base_transform(xyz, rpy)) @ F
        S_, E, W = Fw[1, :3, 3], Fw[2, :3, 3], Fw[3, :3, 3]
        u = (W - S_) / np.linalg.norm(W - S_)
        assert ((E - S_) - ((E - S_) @ u) * u)[2] > 0
    # for 3D1 the seeds were elbow-up too: same branches
    assert list(np.asarray(scn.ik_branch)) == list(np.asarray(arms.resolve_ik(load_scenario(bundled_path("3D1"))).ik_branch))


def test_seed_two_pi_offset():
    d = _data("3D1")
    d["ik"]["q0_left"][3] += 2 * np.pi          # 2.42 + 2 pi = 8.7 rad, beyond +-2 pi
    with pytest.raises(ScenarioError) as err:
        arms.resolve_ik(scenario_from_dict(d, source="wrap.toml"))
    assert err.value.key == "ik.q0_left" and "limit" in err.value.reason
    d = _data("3D1")
    d["ik"]["q0_left"][0] -= 2 * np.pi          # 2.11 - 2 pi = -4.17; the path stays in limits
    scn = arms.resolve_ik(scenario_from_dict(d, source="wrap.toml"))
    np.testing.assert_allclose(np.asarray(scn.ik_wrap[0]), [-2 * np.pi, 0, 0, 0, 0, 0], atol=1e-12)
    q0 = arms.path_report(scn)["q_left"][0]
    assert abs(q0[0] - d["ik"]["q0_left"][0]) < 1e-6
    # moving the right seed by -2 pi takes joint 1 beyond -2 pi later on the path
    d = _data("3D1")
    d["ik"]["q0_right"][0] -= 2 * np.pi
    with pytest.raises(ScenarioError) as err:
        arms.resolve_ik(scenario_from_dict(d, source="wrap.toml"))
    assert err.value.key == "path.position" and "joint 1" in err.value.reason


def test_resolve_memo_keys_on_the_numbers():
    """A second resolve of the same numbers reuses the choice (an array of its own); a seed
    moved by -2 pi, the same path otherwise, is resolved anew (its own wrap)."""
    d = _data("3D1")
    a = arms.resolve_ik(scenario_from_dict(d, source="a.toml"))
    b = arms.resolve_ik(scenario_from_dict(copy.deepcopy(d), source="b.toml"))
    assert list(np.asarray(a.ik_branch)) == list(np.asarray(b.ik_branch)) and b.source == "b.toml"
    np.testing.assert_array_equal(np.asarray(a.ik_wrap), np.asarray(b.ik_wrap))
    assert b.ik_wrap is not a.ik_wrap
    d["ik"]["q0_left"][0] -= 2 * np.pi
    c = arms.resolve_ik(scenario_from_dict(d, source="c.toml"))
    np.testing.assert_allclose(np.asarray(c.ik_wrap[0]) - np.asarray(a.ik_wrap[0]),
                               [-2 * np.pi, 0, 0, 0, 0, 0], atol=1e-12)


def test_a_later_process_recalls_the_branch_choice_and_checks_it(monkeypatch, tmp_path):
    """The choice is stored as a record (the compile cache on): resolved again without the
    in-process memo it is read back, the same; a record that is not a choice is ignored."""
    from jaxgrasp.runtime import programs

    monkeypatch.setenv(programs.CACHE_ENV, str(tmp_path))
    d = _data("3D1")
    d["ik"]["q0_left"][0] -= 2 * np.pi          # numbers no other test resolves here
    monkeypatch.setattr(arms, "_IK_MEMO", type(arms._IK_MEMO)())
    a = arms.resolve_ik(scenario_from_dict(d, source="a.toml"))
    (record,) = (tmp_path / "records").glob("ik_branches-*.json")
    monkeypatch.setattr(arms, "_IK_MEMO", type(arms._IK_MEMO)())
    n = programs.STATS["recalled"]
    monkeypatch.setattr(arms, "choose_ik_branches", lambda *a, **k: pytest.fail("recomputed"))
    b = arms.resolve_ik(scenario_from_dict(copy.deepcopy(d), source="b.toml"))
    assert programs.STATS["recalled"] == n + 1
    assert list(np.asarray(b.ik_branch)) == list(np.asarray(a.ik_branch))
    np.testing.assert_array_equal(np.asarray(b.ik_wrap), np.asarray(a.ik_wrap))
    monkeypatch.undo()
    monkeypatch.setenv(programs.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(arms, "_IK_MEMO", type(arms._IK_MEMO)())
    record.write_text('{"branch": [9, 0], "wrap": [[0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0]], "notes": ["x", "y"]}')
    c = arms.resolve_ik(scenario_from_dict(copy.deepcopy(d), source="c.toml"))
    assert list(np.asarray(c.ik_branch)) == list(np.asarray(a.ik_branch))
    np.testing.assert_array_equal(np.asarray(c.ik_wrap), np.asarray(a.ik_wrap))


def _moved(dy: float) -> dict:
    d = _data("3D1")
    for k in (4, 5):
        d["path"]["position"][k][1] += dy
    return d


def test_out_of_reach_raises_naming_s():
    with pytest.raises(ScenarioError) as err:
        arms.resolve_ik(scenario_from_dict(_moved(1.5), source="moved.toml"))
    e = err.value
    assert e.source == "moved.toml" and e.key == "path.position"
    assert e.value.startswith("s = ") and "unreachable" in e.reason
    assert "moved.toml" in str(e) and e.value in str(e)
    s_bad = float(e.value.split("=")[1])
    assert 0.0 < s_bad < 1.0
    # independent look: the followed branch is valid just before s_bad and not at s_bad
    scn = scenario_from_dict(_moved(1.5), source="moved.toml")
    side = 0 if e.reason.startswith("left") else 1
    seed = np.asarray((scn.q0_left, scn.q0_right)[side])
    T = np.asarray(arms._grid_targets(arms._canonical(scn), jnp.asarray(np.linspace(0, 1, 1001))))
    q, valid = K.inverse_kinematics(T[side], xp=np)
    b = int(np.argmin(np.where(valid[0], np.linalg.norm(K.wrap_angle(q[0] - seed, xp=np), axis=-1), 9)))
    i = int(round(s_bad * 1000))
    assert valid[:i, b].all() and not valid[i, b]


def test_start_out_of_reach():
    d = _data("3D1")
    for p in d["path"]["position"]:
        p[2] += 1.2
    with pytest.raises(ScenarioError) as err:
        arms.resolve_ik(scenario_from_dict(d, source="up.toml"))
    assert err.value.key == "path.position" and err.value.value == "s = 0.0000"
    assert "start pose" in err.value.reason


def test_wrist_singularity_raises():
    """Moving the box along -x brings the left flange to x = d4 + d6 in its base frame with
    z_tool along x: sin q5 = 0 there (the seeded branch passes through it)."""
    d = _data("3D1")
    n = len(d["path"]["position"])
    d["path"]["position"] = [[-0.45 * i / (n - 1), -0.3, 0.6] for i in range(n)]
    with pytest.raises(ScenarioError) as err:
        arms.resolve_ik(scenario_from_dict(d, source="sing.toml"))
    e = err.value
    assert e.key == "path.position" and "singular" in e.reason and "wrist" in e.reason
    assert e.reason.startswith("left arm")
    s_bad = float(e.value.split("=")[1])
    scn = scenario_from_dict(d, source="sing.toml")
    r, R = path.object_pose(scn, s_bad)
    # left flange x in the left base frame is within a few cm of d4 + d6 = 0.2907 m
    x_flange = float(r[0]) - 0.5 * float(scn.width) - float(scn.pad_offset) + 0.75
    assert abs(x_flange - (K.UR10E_D[3] + K.UR10E_D[5])) < 0.03


def test_branch_label():
    assert arms.branch_label(0) == "branch 0 (shoulder +, wrist +, elbow +)"
    assert arms.branch_label(7) == "branch 7 (shoulder -, wrist -, elbow -)"


def test_scenario_copy_untouched():
    d = _data("3D1")
    d0 = copy.deepcopy(d)
    scenario_from_dict(d)
    assert d == d0


@pytest.mark.slow
def test_solve_small_matches_lapack_with_pivoting():
    """frames.solve_small (the LAPACK-free 6x6 solve behind joint_velocities) against numpy,
    on random systems, systems whose leading pivot is zero, and its gradient by central
    differences."""
    import jax
    import jax.numpy as jnp

    from jaxgrasp.model.frames import solve_small

    rng = np.random.default_rng(1)
    A = rng.normal(size=(40, 6, 6))
    b = rng.normal(size=(40, 6))
    A[:10, 0, 0] = 0.0                     # needs a row swap at the first column
    ref = np.linalg.solve(A, b[..., None])[..., 0]
    np.testing.assert_allclose(np.asarray(solve_small(A, b)), ref, rtol=1e-10, atol=1e-11)
    g = np.asarray(jax.grad(lambda a: jnp.sum(solve_small(a, b[0]) ** 2))(jnp.asarray(A[0])))
    E = np.zeros((6, 6))
    E[2, 3] = 1e-6
    fd = (np.sum(np.linalg.solve(A[0] + E, b[0]) ** 2) - np.sum(np.linalg.solve(A[0] - E, b[0]) ** 2)) / 2e-6
    assert abs(g[2, 3] - fd) <= 1e-6 * max(1.0, abs(fd))


@pytest.mark.slow
def test_solve_small_second_derivatives_match_lapack_solve():
    """solve_small's custom JVP (dx = A^-1 (db - dA x), reusing the factors) gives the same
    Jacobians and Hessians, forward and reverse, as jnp.linalg.solve's own rule."""
    import jax
    import jax.numpy as jnp

    from jaxgrasp.model.frames import solve_small

    rng = np.random.default_rng(7)
    A = jnp.asarray(rng.normal(size=(6, 6)))
    A = A.at[0, 0].set(0.0)                      # a pivot swap in the first column
    b = jnp.asarray(rng.normal(size=6))

    def mine(a, bb):
        return jnp.sum(jnp.sin(solve_small(a, bb)))

    def lapack(a, bb):
        return jnp.sum(jnp.sin(jnp.linalg.solve(a, bb)))

    for arg in (0, 1):
        np.testing.assert_allclose(jax.grad(mine, arg)(A, b), jax.grad(lapack, arg)(A, b), rtol=1e-10, atol=1e-11)
        np.testing.assert_allclose(jax.hessian(mine, arg)(A, b), jax.hessian(lapack, arg)(A, b),
                                   rtol=1e-9, atol=1e-10)
    jf = jax.jacfwd(lambda a: solve_small(a, b))(A)
    jr = jax.jacrev(lambda a: solve_small(a, b))(A)
    np.testing.assert_allclose(jf, jr, rtol=1e-12, atol=1e-13)
    Ab = jnp.asarray(rng.normal(size=(5, 6, 6)))
    np.testing.assert_allclose(jax.vmap(solve_small, (0, None))(Ab, b),
                               np.linalg.solve(np.asarray(Ab), np.asarray(b)[None, :, None])[..., 0], rtol=1e-10)
