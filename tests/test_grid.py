"""The design grids' evaluation on the Taylor engine (flatspin_jax.batch.grid) against the
diffrax evaluator (recovery/evaluate.py), which reads the same window of the same
trajectory with the same events and motion rule: a handful of cases covering every class,
the mirror T1 < 0 and per-case craft and states, in one batch of each engine."""

from __future__ import annotations

import numpy as np
import pytest

import flatspin_jax as fs
from flatspin_jax.batch.grid import grid_evaluation
from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.recovery.classify import FAST_RECOVERY, NO_RECOVERY, SLOW_RECOVERY
from flatspin_jax.recovery.evaluate import evaluate

W0 = np.asarray(fs.flat_spin(spin_rpm=5.0))
PAPER = (200.0, 300.0, 400.0)


def polar(mag, alpha_deg):
    a = np.radians(alpha_deg)
    return (mag * np.cos(a), mag * np.sin(a), 0.0)


#: (inertia [kg m^2], omega0 [rad/s], torque [N m], expected class)
CASES = (
    (PAPER, W0, (10.0, -10.0, 0.0), FAST_RECOVERY),  # 001 Table 1, second column
    (PAPER, W0, polar(16.0, -50.8), FAST_RECOVERY),  # the residual optimum at 16 N m
    (PAPER, W0, polar(16.0, -70.0), SLOW_RECOVERY),  # 001 Table 2, -alpha >= 65 deg
    (PAPER, W0, (10.0, 0.0, 0.0), NO_RECOVERY),  # below T1* = 16.22 N m: periodic
    (PAPER, W0, (-10.0, 10.0, 0.0), FAST_RECOVERY),  # the mirror of (10, -10)
    (PAPER, W0, (-16.0, 0.0, 0.0), NO_RECOVERY),  # below T1* on -x
    ((210.0, 290.0, 415.0), (0.004, -0.003, 0.52), (20.0, -12.0, 1.5), FAST_RECOVERY),
    ((190.0, 310.0, 395.0), W0, (-15.0, 8.0, -0.5), FAST_RECOVERY),
)


def mirror(v):
    """The rotation by pi about z, (v1, v2, v3) -> (-v1, -v2, v3) (taylor.half_plane)."""
    return np.asarray(v, float) * np.array([-1.0, -1.0, 1.0])


INERTIA = np.array([c[0] for c in CASES])
OMEGA0 = np.array([c[1] for c in CASES])
TORQUE = np.array([c[2] for c in CASES])
NEG = TORQUE[:, 0] < 0  # the rows with T1 < 0


@pytest.fixture(scope="module")
def both():
    """The engine on CASES; the diffrax evaluator on CASES and, after them, on the mirrors
    of the rows with T1 < 0 (one batch of 32 lanes either way)."""
    d = evaluate(np.concatenate([INERTIA, INERTIA[NEG]]),
                 np.concatenate([OMEGA0, mirror(OMEGA0[NEG])]),
                 np.concatenate([TORQUE, mirror(TORQUE[NEG])]))
    return grid_evaluation(INERTIA, OMEGA0, TORQUE), d


def reference(d, field):
    """The diffrax evaluator's ``field`` per case of CASES. For T1 < 0 both engines give
    the mirror's times and residuals (recovery/events.py spin_up_side): checked here
    against the diffrax evaluator's own runs of the mirrors (rows after CASES), which
    take the same steps (the field maps onto itself up to sign), to rounding."""
    v = np.asarray(getattr(d.metrics, field))
    n = len(CASES)
    np.testing.assert_allclose(v[n:], v[:n][NEG], rtol=1e-9, atol=0, equal_nan=True,
                               err_msg=field)
    return v[:n]


def test_classes_and_events_agree_with_the_diffrax_evaluator(both):
    g, d = both
    n = len(CASES)
    assert g.code.tolist() == [c[3] for c in CASES]
    assert np.array_equal(g.code, d.code[:n]) and np.array_equal(g.fast, d.fast[:n])
    assert np.array_equal(d.code[n:], d.code[:n][NEG])  # the class is the mirror's
    assert g.ok.all()
    # Event times: both refine their roots to full precision on their own trajectory; the
    # trajectories differ by the integrators' errors (diffrax rtol 1e-10 on its dense
    # interpolant, Taylor tol 1e-13), ~1e-8 relative in the rates over 200 s, and a root's
    # time moves by that error over the condition's slope: ~1e-8 s measured
    # (tests/test_taylor_residual.py). 1e-6 s leaves two orders. For T1 < 0 the engine's
    # w1 minima are those of -w1 (the rate about the axis the torque recovers to, as the
    # motion rule reads them): the minima of w1 on the mirror.
    t_sep = reference(d, "t_sep")
    for field in ("t_sep", "t_first_min_w1", "t_second_min_w1", "t_w3_zero", "t_w2_zero"):
        ref = reference(d, field)
        if "min" in field:  # the engine counts the minima up to the crossing only
            ref = np.where(ref > t_sep, np.nan, ref)
        np.testing.assert_allclose(getattr(g, field), ref, rtol=0, atol=1e-6, equal_nan=True,
                                   err_msg=field)


def test_residual_agrees_on_the_same_window(both):
    g, d = both
    ref = reference(d, "dE_max_final")
    # NaN exactly where there is no crossing (no event, no metric)
    assert np.array_equal(np.isnan(g.dE_max_final), np.isnan(ref))
    assert np.array_equal(np.isnan(g.dE_max_final), g.code == NO_RECOVERY)
    # dE_max(inf) = H^2/2A - E is the window mean of a difference of energies of order
    # H^2/2A ~ 100 N m here, so a relative error ~1e-8 in the rates (the two integrators,
    # above) is ~2e-6 N m in each sample; both take the same 768 samples of the same window
    # [0.7 t_end, t_end] and fit them alike, which does not amplify it. 1e-5 N m (and 1e-6
    # relative on the larger residuals) bounds it (measured: 2e-8 relative); t_s (the
    # secular line's zero, a mean over the same samples): 1e-6 s (measured 1e-10 s).
    np.testing.assert_allclose(g.dE_max_final, ref, rtol=1e-6, atol=1e-5, equal_nan=True)
    np.testing.assert_allclose(g.t_s, reference(d, "t_s"), rtol=0, atol=1e-6, equal_nan=True)
    # For T1 < 0 the engine runs the mirror, whose E and H^2 are those of the original
    # motion at every instant: the residual of (10, -10) exactly. The diffrax estimator
    # applies its correction of the periodic term only where w1 > 0 (events.py), so on the
    # original T1 < 0 rows it returns the uncorrected window mean, which is no reference.
    assert g.dE_max_final[4] == pytest.approx(g.dE_max_final[0], rel=1e-12)


def test_broadcasting_and_take(both):
    g, _ = both
    # One craft (a Spacecraft) and one state shared by torques (2, 2, 2) (T3 = 0): the
    # cases 0, 2, 3 and 1 of CASES, the same numbers (the engine runs every case as its
    # own row, so this is also the fixture's compilation)
    T = np.array([[CASES[0][2][:2], CASES[2][2][:2]], [CASES[3][2][:2], CASES[1][2][:2]]])
    s = grid_evaluation(Spacecraft(*PAPER), W0, T)
    assert s.dE_max_final.shape == (2, 2) and s.torque.shape == (2, 2, 3)
    rows = [0, 2, 3, 1]
    np.testing.assert_allclose(s.dE_max_final.ravel(), g.dE_max_final[rows], rtol=1e-12,
                               equal_nan=True)
    assert s.code.ravel().tolist() == g.code[rows].tolist()
    # inertia (2, 1, 3) against states (1, 2, 3): a (2, 2) batch
    b = grid_evaluation(np.array([[PAPER], [PAPER]]), np.array([[W0, W0]]), T)
    np.testing.assert_array_equal(b.dE_max_final, s.dE_max_final)
    one = s.take((0, 1))
    assert one.code == SLOW_RECOVERY and one.torque.shape == (3,) and one.torque[2] == 0.0


def test_invalid_inputs():
    with pytest.raises(ValueError, match="torque needs 3 components"):
        grid_evaluation(Spacecraft(*PAPER), W0, np.ones((2, 4)))
    with pytest.raises(ValueError, match="omega0 needs 3"):
        grid_evaluation(Spacecraft(*PAPER), W0[:2], (10.0, -10.0))
    with pytest.raises(ValueError, match="do not broadcast"):
        grid_evaluation(np.tile(PAPER, (3, 1)), W0, np.ones((2, 3)))
    with pytest.raises(ValueError, match="t_end"):
        grid_evaluation(Spacecraft(*PAPER), W0, (10.0, -10.0), t_end=0.0)
    with pytest.raises(ValueError, match="empty"):
        grid_evaluation(Spacecraft(*PAPER), W0, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="A < B < C"):
        grid_evaluation(np.array([[300.0, 200.0, 400.0]]), W0, (10.0, -10.0))
    with pytest.raises(ValueError, match="finite"):
        grid_evaluation(Spacecraft(*PAPER), W0, (np.nan, -10.0))
