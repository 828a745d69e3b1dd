"""The one batch evaluator (recovery/evaluate.py) against the single-case public API:
per-case craft, state and torque, padding, chunking, broadcasting."""

import numpy as np
import pytest

import flatspin_jax as fs
from flatspin_jax.recovery.evaluate import BUCKETS, evaluate

W0 = fs.flat_spin(spin_rpm=5.0)
# Three different crafts, states and torques: a fast recovery (001 Table 1, T = (10, -10)),
# a slower one and a torque too weak to recover within 200 s.
INERTIA = np.array([[200.0, 300.0, 400.0], [210.0, 290.0, 405.0], [200.0, 300.0, 400.0]])
TORQUE = np.array([[10.0, -10.0, 0.0], [12.0, -14.0, 0.5], [2.0, 0.0, 0.0]])


@pytest.fixture(scope="module")
def batch():
    omega0 = np.stack([np.asarray(W0), np.asarray(W0) * 1.02, np.asarray(W0)])
    return omega0, evaluate(INERTIA, omega0, TORQUE)


def test_matches_single_cases(batch):
    omega0, ev = batch
    for i in range(3):
        m = fs.recovery_metrics(fs.Spacecraft(*INERTIA[i]), omega0[i], TORQUE[i])
        assert int(ev.code[i]) == int(fs.motion_code(m))
        assert bool(ev.fast[i]) == (int(fs.motion_code(m)) == fs.FAST_RECOVERY)
        # The batch and the single solve take the same steps up to rounding in the order
        # of operations; should a step decision flip, they still agree to the solver's
        # global error: rtol 1e-10 per step over ~900 steps is ~1e-7 relative at worst;
        # allow ten times that.
        for name in ("t_sep", "dE_max_final", "t_first_min_w1"):
            a, b = float(getattr(ev.metrics, name)[i]), float(getattr(m, name))
            if np.isnan(b):
                assert np.isnan(a), (name, i)  # an event that did not occur stays NaN
            else:
                assert a == pytest.approx(b, rel=1e-6), (name, i)
    assert ev.fast[0] and not ev.metrics.recovered[2]
    # 001 Table 1, T = (10, -10) N m: dE_max(inf) = 4.8753 N m
    assert float(ev.dE_max_final[0]) == pytest.approx(4.8753, abs=5e-4)
    assert ev.fast_margin is None  # margins only when asked for


def test_chunks_and_broadcasting(batch):
    omega0, ev = batch
    n = BUCKETS[-1] + 3  # more than one chunk
    T = np.tile(TORQUE, (n // 3 + 1, 1))[:n]
    big = evaluate(INERTIA[0], omega0[0], T)  # craft and state broadcast over the torques
    assert big.dE_max_final.shape == (n,) and big.torque.shape == (n, 3)
    # case 0 of every chunk is the same recovery as in the small batch; lanes are solved
    # independently, but a lane's place in the vectorised loop may change rounding and so
    # a step decision: the same global-error bound as above.
    np.testing.assert_allclose(big.dE_max_final[0::3], ev.dE_max_final[0], rtol=1e-6)
    np.testing.assert_array_equal(big.code[0::3], ev.code[0])
    with pytest.raises(ValueError, match="3 components"):
        evaluate(INERTIA[0], omega0[0], np.zeros((2, 4)))


def test_samples_come_from_the_same_solve(batch):
    omega0, ev = batch
    sampled = evaluate(INERTIA, omega0, TORQUE, samples=5)
    # the same kernel's metrics, with the rates at 5 times and at the events beside them
    np.testing.assert_allclose(sampled.dE_max_final, ev.dE_max_final, rtol=1e-6)
    assert sampled.w.shape == (3, 5, 3) and sampled.w_events.shape[:2] == (3, 4)
    np.testing.assert_allclose(sampled.w[:, 0], omega0, rtol=1e-12, atol=1e-15)  # t = 0: the state
    assert np.all(np.isnan(sampled.w_events[2, 1]))  # no crossing: no rates at t_sep
    with pytest.raises(ValueError):
        evaluate(INERTIA, omega0, TORQUE, samples=5, margins=True)


def test_a_torque_with_t1_below_zero_gives_its_mirrors_metrics():
    # (w1, w2, T1, T2) -> -(w1, w2, T1, T2) maps solutions of the Euler equations onto
    # solutions (000 eq. 1), and a flat spin (0, 0, W) onto itself: T = (-10, 10) N m is
    # 001 Table 1's (10, -10) turned by pi about z. Every floating-point operation of the
    # field maps onto itself up to sign, so both solves take the same steps and their
    # events and estimates agree to rounding (1e-9 relative leaves orders to spare; the
    # estimator's old w1 > 0 test was off by 1.7e-3 relative here and gave t_s = NaN).
    # The w1 minima of the mirror are the minima of sign(T1) w1 (events.spin_up_side).
    ev = evaluate(INERTIA[0], W0, np.array([[10.0, -10.0, 0.0], [-10.0, 10.0, 0.0]]),
                  margins=True)
    m = ev.metrics
    for name in ("t_sep", "t_first_min_w1", "t_w3_zero", "t_w2_zero", "t_s", "dE_max_final",
                 "dE_max_final_spread", "dE_max_initial", "dE_max_end"):
        a, b = np.asarray(getattr(m, name))
        assert np.isfinite(a), name
        assert b == pytest.approx(a, rel=1e-9), name
    for name in ("w1_at_sep", "w1_first_min"):  # the rates as they are: w1 < 0 for T1 < 0
        a, b = np.asarray(getattr(m, name))
        assert b == pytest.approx(-a, rel=1e-9), name
    assert np.isnan(m.t_second_min_w1).all()
    a, b = np.asarray(ev.fast_margin)
    assert a > 0 and b == pytest.approx(a, rel=1e-9)
    assert ev.code[0] == ev.code[1] == fs.FAST_RECOVERY
