"""Min-torque search: the smallest |T| with a fast recovery, checked against a
fine (|T|, alpha) scan with the project's own classifier (taylor.classify_batch, the rule
of classify.py) and the diffrax metrics."""

import jax.numpy as jnp
import numpy as np
import pytest

import flatspin_jax as fs
from flatspin_jax.batch.taylor import classify_batch
from flatspin_jax.design import min_torque_search
from flatspin_jax.recovery.classify import FAST_RECOVERY

W0 = fs.flat_spin(spin_rpm=5.0)


@pytest.fixture(scope="module")
def result(paper_craft):
    return min_torque_search(paper_craft, W0)


def _torques(mags, alphas_deg):
    M, A = np.meshgrid(mags, np.deg2rad(alphas_deg), indexing="ij")
    return np.stack([M * np.cos(A), M * np.sin(A), 0 * M], -1).reshape(-1, 3)


def test_result_is_fast_and_below_t1_star(paper_craft, result):
    assert result.converged
    assert result.motion == "fast_recovery"
    assert result.fast_margin >= 0
    m = fs.recovery_metrics(paper_craft, W0, jnp.asarray(result.torque))
    assert int(fs.motion_code(m)) == FAST_RECOVERY
    # 001 sec. 4: fast below T* = 16.22 N m with T2 < 0; the fast set closes near 12.4 N m
    assert 12.0 < result.magnitude < 12.6
    assert -45.0 < result.alpha_deg < -25.0
    assert result.bracket[1] - result.bracket[0] < 1e-3


def test_agrees_with_fine_scan(paper_craft, result):
    # Scan resolution: 0.01 N m in |T|, 0.1 deg in alpha (the whole 4th quadrant).
    mags = np.round(np.arange(12.30, 12.5001, 0.01), 6)
    alphas = np.arange(-90.0, 0.0001, 0.1)
    r = classify_batch(paper_craft, W0, _torques(mags, alphas))
    fast = (np.asarray(r.motion) == FAST_RECOVERY).reshape(len(mags), len(alphas))
    rows = np.where(fast.any(axis=1))[0]
    assert len(rows) and rows[0] > 0  # the scan brackets the minimum
    m_scan = mags[rows[0]]
    assert m_scan - 0.01 <= result.magnitude <= m_scan + 1e-9
    a_fast = alphas[fast[rows[0]]]
    assert a_fast.min() - 0.5 <= result.alpha_deg <= a_fast.max() + 0.5


def test_one_percent_less_has_no_fast_direction(paper_craft, result):
    mag = 0.99 * result.magnitude
    alphas = np.arange(-90.0, 0.0001, 0.05)
    r = classify_batch(paper_craft, W0, _torques([mag], alphas))
    assert not np.any(np.asarray(r.motion) == FAST_RECOVERY)
    # The infeasible end of the final bracket (1e-3 N m below) is not checked with the
    # step-end event detector: within |fast_margin| < ~1e-5 rad/s^2 a dip of w1' below
    # zero can fall between two saved solver steps and go unseen by the classifier.


def test_rejects_bad_arguments(paper_craft):
    with pytest.raises(ValueError, match="alpha_range"):
        min_torque_search(paper_craft, W0, alpha_range_deg=(0.0, -90.0))
    with pytest.raises(ValueError, match="magnitude_bracket"):
        min_torque_search(paper_craft, W0, magnitude_bracket=(5.0, 1.0))
