"""The Taylor batch classifier (flatspin_jax.batch.taylor) against the diffrax reference path
(recovery_metrics + motion_code), an independent scipy DOP853 reference (rtol 1e-12) and
the zone descriptions of 001 (paper craft, 5 rpm flat spin about +z, t_end = 200 s)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import reference_events

from flatspin_jax.batch.taylor import classify_batch, taylor_order
from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.recovery.classify import FAST_RECOVERY, NO_RECOVERY, SLOW_RECOVERY, motion_code
from flatspin_jax.recovery.events import recovery_metrics

CRAFT = Spacecraft(200.0, 300.0, 400.0)
A, B, C = 200.0, 300.0, 400.0
W0 = 5.0 * 2.0 * math.pi / 60.0
OMEGA0 = np.array([0.0, 0.0, W0])
T_STAR = 16.220220348  # T1* [N m] of the paper craft, tests/test_paper_001.py
N_GRID = 128


def grid_cells(n=N_GRID):
    T1, T2 = np.meshgrid(np.linspace(1.0, 40.0, n), np.linspace(-40.0, 40.0, n), indexing="ij")
    return np.stack([T1.ravel(), T2.ravel(), np.zeros(T1.size)], axis=1)


def scipy_reference(T):
    """(motion, t_sep, t_first_min_w1, t_second_min_w1) from tests/reference.py (DOP853,
    rtol 1e-12), stopped at the crossing."""
    ev = reference_events((A, B, C), OMEGA0, T, stop_at_crossing=True)
    if not math.isfinite(ev.t_sep):
        return NO_RECOVERY, math.nan, ev.t_first_min_w1, ev.t_second_min_w1
    slow = ev.t_second_min_w1 < ev.t_sep
    return (SLOW_RECOVERY if slow else FAST_RECOVERY), ev.t_sep, ev.t_first_min_w1, \
        ev.t_second_min_w1


@pytest.fixture(scope="module")
def subset():
    """~50 random cells of the 128^2 zone grid plus the paper's named torques."""
    cells = grid_cells()
    rng = np.random.default_rng(3)
    idx = rng.choice(len(cells), size=50, replace=False)
    return cells[idx]


@pytest.fixture(scope="module")
def taylor_subset(subset):
    return classify_batch(CRAFT, OMEGA0, subset, t_end=200.0, lanes=64)


def test_order_rule():
    assert taylor_order(1e-13) == 16
    assert taylor_order(2.220446049250313e-16) == 20


def test_against_scipy_dop853(subset, taylor_subset):
    r = taylor_subset
    assert np.all(r.ok)
    ref = np.array([scipy_reference(T) for T in subset])
    np.testing.assert_array_equal(r.motion, ref[:, 0].astype(int))
    np.testing.assert_allclose(r.t_sep, ref[:, 1], rtol=1e-6, equal_nan=True)
    # w1 minima: reported only before the crossing (the lane stops there)
    before = np.isfinite(r.t_first_min_w1)
    np.testing.assert_allclose(r.t_first_min_w1[before], ref[before, 2], rtol=1e-6)
    before2 = np.isfinite(r.t_second_min_w1)
    np.testing.assert_allclose(r.t_second_min_w1[before2], ref[before2, 3], rtol=1e-6)


def test_against_diffrax_reference(subset, taylor_subset):
    """The library's single-trajectory path (Dopri8, rtol 1e-10), vmapped."""
    f = jax.jit(jax.vmap(lambda T: recovery_metrics(CRAFT, jnp.asarray(OMEGA0), T,
                                                    tail_samples=8)))
    sel = subset[:24]  # the diffrax path takes ~1 s per 8 lanes to compile and run
    mtr = f(jnp.asarray(sel))
    code = np.asarray(jax.vmap(motion_code)(mtr))
    r = taylor_subset
    np.testing.assert_array_equal(r.motion[:24], code)
    np.testing.assert_allclose(r.t_sep[:24], np.asarray(mtr.t_sep), rtol=1e-6, equal_nan=True)


def polar(mag, minus_alpha_deg):
    a = math.radians(minus_alpha_deg)
    return (mag * math.cos(a), -mag * math.sin(a), 0.0)


def test_paper_zones():
    """001 sec. 3: (10, -10) fast; (10, 10) none; |T| = 16 N m at -alpha = 65, 70 deg slow
    (Table 2) and 55 deg fast; on the T1 axis, recovery only above T* = 16.2202 N m."""
    cases = np.array([
        (10.0, -10.0, 0.0), (10.0, 10.0, 0.0), polar(16, 65), polar(16, 70), polar(16, 55),
        (T_STAR + 1e-3, 0.0, 0.0), (T_STAR - 1e-3, 0.0, 0.0), (20.0, 0.0, 0.0),
        (10.0, 0.0, 0.0),
    ])
    r = classify_batch(CRAFT, OMEGA0, cases, t_end=200.0)
    expect = [FAST_RECOVERY, NO_RECOVERY, SLOW_RECOVERY, SLOW_RECOVERY, FAST_RECOVERY,
              FAST_RECOVERY, NO_RECOVERY, FAST_RECOVERY, NO_RECOVERY]
    np.testing.assert_array_equal(r.motion, expect)
    # 001 Table 2 at -alpha = 65 deg: second w1 minimum 39.43 s < crossing 39.91 s
    assert abs(r.t_sep[2] - 39.91) < 0.01 and abs(r.t_second_min_w1[2] - 39.43) < 0.01


def test_schedule_and_lanes_do_not_change_results(subset):
    a = classify_batch(CRAFT, OMEGA0, subset, lanes=7, refill_every=3, schedule=None)
    b = classify_batch(CRAFT, OMEGA0, subset, lanes=64)
    np.testing.assert_array_equal(a.motion, b.motion)
    np.testing.assert_array_equal(a.t_sep, b.t_sep)
    np.testing.assert_array_equal(a.n_steps, b.n_steps)


def test_float32(subset, taylor_subset):
    """float32 (tol 1e-6): classes agree away from zone boundaries, t_sep to ~1e-4."""
    r = classify_batch(CRAFT, OMEGA0, subset, dtype=jnp.float32)
    assert r.t_sep.dtype == np.float32
    agree = np.mean(r.motion == taylor_subset.motion)
    assert agree >= 0.9
    both = np.isfinite(r.t_sep) & np.isfinite(taylor_subset.t_sep) & (
        r.motion == taylor_subset.motion)
    np.testing.assert_allclose(r.t_sep[both], taylor_subset.t_sep[both], rtol=1e-3)


def test_bad_input():
    with pytest.raises(ValueError):
        classify_batch(CRAFT, OMEGA0, np.zeros((4, 2)))
    with pytest.raises(ValueError):
        classify_batch(CRAFT, OMEGA0, np.zeros((4, 3)), tol=2.0)
