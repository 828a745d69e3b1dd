"""Attitude beside the rates: conventions against scipy, the inertial
angular momentum conserved without torque, and the torque case against an independent
scipy DOP853 integration of the same kinematics."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

import flatspin_jax as fs
from flatspin_jax.recovery.attitude import quaternion_to_matrix, simulate_attitude


def test_quaternion_matrix_matches_scipy():
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R_ref = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()  # scalar last
        np.testing.assert_allclose(np.asarray(quaternion_to_matrix(q)), R_ref, atol=1e-14)


def test_torque_free_inertial_momentum_is_constant(paper_craft):
    w0 = np.array([0.3, 0.05, 0.4])
    a = simulate_attitude(paper_craft, w0, np.zeros(3), t_end=200.0, n=401)
    assert bool(a.ok)
    H = np.asarray(a.H_inertial)
    np.testing.assert_allclose(H, np.broadcast_to(H[0], H.shape), rtol=0,
                               atol=1e-8 * np.linalg.norm(H[0]))
    np.testing.assert_allclose(np.linalg.norm(np.asarray(a.quats), axis=1), 1.0, atol=1e-12)


def _scipy_attitude(I, w0, T, ts):
    def f(t, y):
        w, q = y[:3], y[3:]
        A, B, C = I
        wd = [(T[0] - (C - B) * w[1] * w[2]) / A, (T[1] + (C - A) * w[0] * w[2]) / B,
              (T[2] - (B - A) * w[0] * w[1]) / C]
        q0, qv = q[0], q[1:]
        qd = 0.5 * np.concatenate([[-qv @ w], q0 * w + np.cross(qv, w)])
        return np.concatenate([wd, qd])

    y0 = np.concatenate([w0, [1.0, 0, 0, 0]])
    s = solve_ivp(f, (0, ts[-1]), y0, method="DOP853", rtol=1e-12, atol=1e-13, t_eval=ts)
    return s.y.T


def test_recovery_attitude_matches_scipy(paper_craft):
    w0 = np.asarray(fs.flat_spin(spin_rpm=5.0))
    T = np.array([10.0, -10.0, 0.0])
    a = simulate_attitude(paper_craft, w0, T, t_end=80.0, n=161)
    ref = _scipy_attitude((200.0, 300.0, 400.0), w0, T, np.asarray(a.ts))
    np.testing.assert_allclose(np.asarray(a.omegas), ref[:, :3], atol=1e-8)
    q_ref = ref[:, 3:] / np.linalg.norm(ref[:, 3:], axis=1, keepdims=True)
    np.testing.assert_allclose(np.asarray(a.quats), q_ref, atol=1e-7)
    # The spin axis x ends near the inertial momentum direction: recovered.
    h = np.asarray(a.H_inertial[-1])
    assert np.dot(np.asarray(a.x_axis[-1]), h / np.linalg.norm(h)) > 0.95


def test_cut_off_makes_the_motion_torque_free(paper_craft):
    w0 = np.asarray(fs.flat_spin(spin_rpm=5.0))
    a = simulate_attitude(paper_craft, w0, np.array([10.0, -10.0, 0.0]), t_end=80.0, n=161,
                          torque_off=50.0)
    H = np.asarray(a.H_inertial)
    after = np.asarray(a.ts) > 50.0
    np.testing.assert_allclose(H[after], np.broadcast_to(H[after][0], H[after].shape),
                               atol=1e-7 * np.linalg.norm(H[-1]))
    assert np.linalg.norm(H[-1] - H[0]) > 10.0  # the burn changed it


def test_rejects_bad_shapes(paper_craft):
    with pytest.raises(ValueError, match="omega0"):
        simulate_attitude(paper_craft, np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="q0"):
        simulate_attitude(paper_craft, np.ones(3), np.zeros(3), q0=np.ones(3))
