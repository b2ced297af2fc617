"""UR10e kinematics: FK vs an independent DH product and known poses, Jacobian vs autodiff,
closed-form IK round trips (hypothesis), NaN-free values and derivatives."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxgrasp.model import kinematics as K

A = np.array([0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0])
D = np.array([0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655])
ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])


def _dh_reference(q: np.ndarray) -> np.ndarray:
    """Rz(q) Tz(d) Tx(a) Rx(alpha) as a product of elementary numpy transforms."""
    def rz(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def rx(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])

    def tr(x, z):
        T = np.eye(4)
        T[0, 3], T[2, 3] = x, z
        return T

    T = np.eye(4)
    for i in range(6):
        T = T @ rz(q[i]) @ tr(0.0, D[i]) @ tr(A[i], 0.0) @ rx(ALPHA[i])
    return T


# Module-level jitted functions: each compiles once per input shape (eager JAX would
# compile every primitive separately, which is slow on this machine).
_ik_jit = jax.jit(K.inverse_kinematics)
_fk_jit = jax.jit(K.forward_kinematics)
_ind_jit = jax.jit(K.ik_indicators)
_jac_jit = jax.jit(K.jacobian)
_ik_dT = jax.jit(jax.jacfwd(lambda T: K.inverse_kinematics(T)[0]))
_ik_grad = jax.jit(jax.grad(lambda T: jnp.sum(jnp.where(K.inverse_kinematics(T)[1][..., None],
                                                        K.inverse_kinematics(T)[0], 0.0))))


@jax.jit
def _ik_along(q, dq):
    """d/de of all 8 IK branches of FK(q + e dq) at e = 0."""
    return jax.jacfwd(lambda e: K.inverse_kinematics(K.forward_kinematics(q + e * dq))[0])(0.0)


def test_constants():
    np.testing.assert_array_equal(K.UR10E_A, A)
    np.testing.assert_array_equal(K.UR10E_D, D)
    np.testing.assert_array_equal(K.UR10E_ALPHA, ALPHA)


def test_fk_matches_reference_product():
    rng = np.random.default_rng(0)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (50, 6))
    T = np.asarray(_fk_jit(q))
    ref = np.stack([_dh_reference(x) for x in q])
    assert np.abs(T - ref).max() < 1e-12


def test_fk_known_poses():
    # q = 0: arm stretched along -x; y = -(d4 + d6), z = d1 - d5; tool z along -y.
    T = K.forward_kinematics(np.zeros(6), xp=np)
    np.testing.assert_allclose(T[:3, 3], [A[1] + A[2], -(D[3] + D[5]), D[0] - D[4]], atol=1e-15)
    np.testing.assert_allclose(T[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)
    # turning joint 1 by pi/2 rotates the whole pose about z_0
    q = np.array([np.pi / 2, 0, 0, 0, 0, 0])
    T1 = K.forward_kinematics(q, xp=np)
    Rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    np.testing.assert_allclose(T1[:3, 3], Rz @ T[:3, 3], atol=1e-15)


@pytest.mark.parametrize("batch", [(), (3,), (2, 4)])
def test_batch_shapes(batch):
    q = jax.ShapeDtypeStruct(batch + (6,), jnp.float64)
    T = jax.ShapeDtypeStruct(batch + (4, 4), jnp.float64)
    assert jax.eval_shape(K.forward_kinematics, q).shape == batch + (4, 4)
    assert jax.eval_shape(K.link_frames, q).shape == batch + (7, 4, 4)
    assert jax.eval_shape(K.jacobian, q).shape == batch + (6, 6)
    assert jax.eval_shape(K.sigma_min, jax.ShapeDtypeStruct(batch + (6, 6), jnp.float64)).shape == batch
    qs, valid = jax.eval_shape(K.inverse_kinematics, T)
    assert qs.shape == batch + (8, 6) and valid.shape == batch + (8,)
    assert qs.dtype == jnp.float64 and valid.dtype == jnp.bool_


def test_link_frames_consistent():
    q = np.random.default_rng(1).uniform(-3, 3, (2, 4, 6))
    F = np.asarray(jax.jit(K.link_frames)(q))
    np.testing.assert_allclose(F[..., 0, :, :], np.broadcast_to(np.eye(4), (2, 4, 4, 4)))
    np.testing.assert_allclose(F[..., 6, :, :], np.asarray(_fk_jit(q)), atol=1e-15)
    ref = np.stack([_dh_reference(x) for x in q.reshape(-1, 6)]).reshape(2, 4, 4, 4)
    np.testing.assert_allclose(F[..., 6, :, :], ref, atol=1e-12)


def test_jacobian_vs_autodiff():
    """Linear rows vs d p / dq, angular rows vs vee(dR/dq_i R^T), over random q."""
    q = jnp.asarray(np.random.default_rng(2).uniform(-np.pi, np.pi, (64, 6)))
    J = _jac_jit(q)
    dT = jax.jit(jax.vmap(jax.jacfwd(K.forward_kinematics)))(q)  # (b, 4, 4, 6)
    R = _fk_jit(q)[:, :3, :3]
    W = jnp.einsum("bijk,blj->bkil", dT[:, :3, :3, :], R)          # dR/dq_k R^T
    w = jnp.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], -1)  # (b, 6, 3)
    err_v = float(jnp.abs(J[:, :3, :] - dT[:, :3, 3, :]).max())
    err_w = float(jnp.abs(J[:, 3:, :] - jnp.swapaxes(w, -1, -2)).max())
    assert err_v < 1e-13 and err_w < 1e-13, (err_v, err_w)


def test_sigma_min_and_manipulability():
    q = np.random.default_rng(3).uniform(-3, 3, (64, 6))
    J = np.asarray(_jac_jit(q))
    sig = np.asarray(jax.jit(K.sigma_min)(J))
    np.testing.assert_allclose(sig, np.linalg.svd(J, compute_uv=False)[:, -1], rtol=1e-10)
    np.testing.assert_allclose(jax.jit(K.manipulability)(J), np.abs(np.linalg.det(J)), rtol=1e-10)
    # at the wrist singularity (q5 = 0) the Jacobian loses rank
    q0 = np.array([0.3, -1.0, 1.2, 0.4, 0.0, 0.5])
    assert float(K.sigma_min(K.jacobian(q0, xp=np), xp=np)) < 1e-12


def test_wrap_angle_range():
    x = np.array([-3 * np.pi, -np.pi, -1e-3, 0.0, np.pi, np.pi + 1e-9, 7.0])
    w = np.asarray(jax.jit(K.wrap_angle)(x))
    np.testing.assert_array_equal(w, K.wrap_angle(x, xp=np))
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(x), atol=1e-12)
    assert w[1] == pytest.approx(np.pi) and w[4] == pytest.approx(np.pi)


@pytest.mark.slow
def test_ik_round_trip_batch():
    """2000 random configurations: valid branches reproduce the pose, one equals q."""
    q = np.random.default_rng(4).uniform(-np.pi, np.pi, (2000, 6))
    T = _fk_jit(q)
    qs, valid = _ik_jit(T)
    qs, valid = np.asarray(qs), np.asarray(valid)
    assert np.all(np.abs(qs) <= np.pi + 1e-15)
    err = np.abs(np.asarray(_fk_jit(qs)) - np.asarray(T)[:, None]).max(axis=(-1, -2))
    assert valid.sum(-1).min() >= 2                      # generic poses: 4 or 8 solutions
    assert err[valid].max() < 1e-10, err[valid].max()
    dist = np.abs(K.wrap_angle(qs - q[:, None], xp=np)).max(-1)
    assert np.where(valid, dist, np.inf).min(-1).max() < 1e-9


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.floats(-math.pi, math.pi, allow_nan=False), min_size=6, max_size=6))
def test_ik_round_trip_property(qlist):
    q = np.asarray(qlist)
    # keep away from the singular sets where branches merge (checked separately)
    if abs(math.sin(q[4])) < 1e-3 or abs(math.sin(q[2])) < 1e-3:
        return
    T = np.asarray(_fk_jit(q))
    qs, valid = (np.asarray(x) for x in _ik_jit(T))
    ind = {k: np.asarray(v) for k, v in _ind_jit(T).items()}
    if np.sqrt(-ind["shoulder"].max()) < 1e-3:            # shoulder singularity
        return
    assert valid.any()
    for k in np.flatnonzero(valid):
        Tk = np.asarray(_fk_jit(qs[k]))
        assert np.abs(Tk - T).max() < 1e-9
        s1, s5, s3 = K.branch_signs(int(k))               # fixed, documented branch order
        assert np.sign(qs[k, 4]) == s5 and np.sign(qs[k, 2]) == s3
    dist = np.abs(K.wrap_angle(qs - q, xp=np)).max(-1)
    assert np.where(valid, dist, np.inf).min() < 1e-8


def test_branch_order_shoulder_bit():
    """Bit 0 flips only the shoulder sign: q1 = atan2(p5) + sigma_1 acos(d4/rho) + pi/2."""
    q = np.array([0.7, -1.1, 1.3, -0.6, 0.9, 0.2])
    T = np.asarray(_fk_jit(q))
    p5 = T[:3, 3] - D[5] * T[:3, 2]
    psi, phi = math.atan2(p5[1], p5[0]), math.acos(D[3] / math.hypot(p5[0], p5[1]))
    qs, valid = (np.asarray(x) for x in _ik_jit(T))
    for k in range(8):
        s1 = K.branch_signs(k)[0]
        assert math.cos(qs[k, 0] - (psi + s1 * phi + np.pi / 2)) == pytest.approx(1.0)


def test_ik_derivative_along_a_motion():
    """d/de IK_k(FK(q + e dq)) = dq for the branch k that contains q (forward mode)."""
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.uniform(-2.5, 2.5, 6)
        dq = rng.normal(size=6)
        qs, valid = (np.asarray(x) for x in _ik_jit(_fk_jit(q)))
        k = int(np.argmin(np.where(valid, np.abs(K.wrap_angle(qs - q, xp=np)).max(-1), 9.0)))
        g = np.asarray(_ik_along(q, dq))
        assert np.abs(g[k] - dq).max() < 1e-8


def test_ik_derivative_wrt_pose_vs_finite_differences():
    """Chain rule through jacfwd w.r.t. T, against central differences of the IK."""
    q = np.array([0.4, -1.2, 1.5, -0.8, 1.1, -0.3])
    T = np.asarray(_fk_jit(q))
    G = np.asarray(_ik_dT(T))                                        # (8, 6, 4, 4)
    assert np.all(np.isfinite(G))
    dq = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.7])
    h = 1e-6
    qs_p, _ = K.inverse_kinematics(K.forward_kinematics(q + h * dq, xp=np), xp=np)
    qs_m, _ = K.inverse_kinematics(K.forward_kinematics(q - h * dq, xp=np), xp=np)
    fd = K.wrap_angle(qs_p - qs_m, xp=np) / (2 * h)
    dT = (K.forward_kinematics(q + h * dq, xp=np) - K.forward_kinematics(q - h * dq, xp=np)) / (2 * h)
    ad = np.einsum("kjab,ab->kj", G, dT)
    _, valid = K.inverse_kinematics(T, xp=np)
    err = np.abs(ad - fd)[valid].max()
    assert err < 1e-6, err


def _far():
    T = np.eye(4)
    T[0, 3] = 3.0
    return T


@pytest.mark.parametrize(
    "T",
    [
        K.forward_kinematics(np.array([0.3, -1.0, 1.2, 0.4, 0.0, 0.5]), xp=np),    # q5 = 0
        K.forward_kinematics(np.array([0.3, -1.0, 1.2, 0.4, np.pi, 0.5]), xp=np),  # q5 = pi
        K.forward_kinematics(np.zeros(6), xp=np),                                 # elbow + wrist
        _far(),                                                                   # out of reach
        np.eye(4),                                                                # on the base axis
    ],
    ids=["wrist0", "wrist_pi", "zero", "far", "base_axis"],
)
def test_ik_nan_free_at_singularities_and_out_of_reach(T):
    qs, valid = _ik_jit(T)
    assert np.all(np.isfinite(np.asarray(qs)))
    assert np.all(np.isfinite(np.asarray(_ik_dT(T))))
    assert np.all(np.isfinite(np.asarray(_ik_grad(T))))


def test_wrist_singularity_flagged_invalid():
    T = K.forward_kinematics(np.array([0.3, -1.0, 1.2, 0.4, 0.0, 0.5]), xp=np)
    qs, valid = (np.asarray(x) for x in _ik_jit(T))
    wrist = np.asarray(_ind_jit(T)["wrist"])
    # the four branches whose wrist solves sin q5 = 0 are invalid, the others are fine
    assert np.array_equal(valid, wrist < -K.SINGULAR_EPS**2)
    assert (~valid).sum() == 4
    assert not np.asarray(_ik_jit(_far())[1]).any()


def test_numpy_backend_matches_jax():
    q = np.random.default_rng(6).uniform(-3, 3, (64, 6))
    T_np = K.forward_kinematics(q, xp=np)
    assert isinstance(T_np, np.ndarray)
    np.testing.assert_allclose(T_np, _fk_jit(q), atol=1e-14)
    qn, vn = K.inverse_kinematics(T_np, xp=np)
    qj, vj = _ik_jit(T_np)
    assert np.array_equal(vn, np.asarray(vj))
    np.testing.assert_allclose(qn[vn], np.asarray(qj)[vn], atol=1e-10)
    np.testing.assert_allclose(K.jacobian(q, xp=np), _jac_jit(q), atol=1e-14)


def test_elbow_up():
    """Elbow branches of one pose get opposite labels, matching the vertical-plane geometry."""
    q = np.array([0.2, -0.9, 1.4, -0.7, 0.6, 0.1])
    qs, valid = K.inverse_kinematics(K.forward_kinematics(q, xp=np), xp=np)
    up = K.elbow_up(qs, xp=np)
    np.testing.assert_array_equal(up, np.asarray(jax.jit(K.elbow_up)(qs)))
    F = K.link_frames(qs, xp=np)
    for k in np.flatnonzero(np.asarray(valid)):
        S, E, W = F[k, 1, :3, 3], F[k, 2, :3, 3], F[k, 3, :3, 3]
        x1 = F[k, 1, :3, 0]                      # horizontal axis of the (vertical) arm plane
        h = lambda p: float(p @ x1)              # noqa: E731
        z_line = S[2] + (W[2] - S[2]) * (h(E) - h(S)) / (h(W) - h(S))
        assert (E[2] > z_line) == bool(up[k])
        if valid[k ^ 4]:
            assert up[k] != up[k ^ 4]
