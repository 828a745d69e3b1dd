"""design/monte_carlo.py: the samples, the Wilson interval, and the Monte-Carlo judged by
the batch engine against the diffrax path on the same samples."""

import math

import numpy as np
import pytest

import flatspin_jax as fs
from flatspin_jax.design.monte_carlo import (
    MonteCarloSpec,
    monte_carlo,
    monte_carlo_samples,
    sample_torques,
    wilson_interval,
)
from flatspin_jax.recovery.classify import FAST_RECOVERY, SLOW_RECOVERY

CRAFT = fs.Spacecraft(200.0, 300.0, 400.0)
H0 = 400.0 * 5.0 * math.pi / 30.0  # C x 5 rpm [N m s]
POS, FORCE = (0.0, 0.0, 0.8), 20.0
# The design job's recommended direction on the paper craft: T = r x F d = (10.07, -12.43, 0)
# N m, |T| = 16 N m at alpha = -51 deg.
DIRECTION = (-0.77715, -0.62932, 0.0)


@pytest.fixture(scope="module")
def samples():
    return monte_carlo_samples(CRAFT, MonteCarloSpec(n=64, seed=3), H0=H0)


def test_wilson_interval_textbook_values():
    # Brown, Cai & DasGupta (2001) / Wilson (1927), 95 %: 0 of 10 -> [0, 0.2775]; 10 of 10
    # -> [0.7225, 1]; 5 of 10 -> [0.2366, 0.7634] (printed to 4 digits in the literature).
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.27753), abs=5e-5)
    assert wilson_interval(10, 10) == pytest.approx((0.72247, 1.0), abs=5e-5)
    assert wilson_interval(5, 10) == pytest.approx((0.23659, 0.76341), abs=5e-5)
    lo, hi = wilson_interval(9000, 10_000)  # large n: the normal interval, +-1.96 sqrt(pq/n)
    assert (hi - lo) / 2 == pytest.approx(1.96 * math.sqrt(0.09 / 10_000), rel=2e-3)


def test_samples_respect_the_body_and_the_momentum(samples):
    I = samples.inertia
    assert np.all((I[:, 0] < I[:, 1]) & (I[:, 1] < I[:, 2]) & (I[:, 2] <= I[:, 0] + I[:, 1]))
    assert np.all(np.abs(I / np.array([200.0, 300.0, 400.0]) - 1.0) <= 0.05 + 1e-15)
    H = np.linalg.norm(I * samples.omega0, axis=1)
    np.testing.assert_allclose(H, H0, rtol=1e-13)
    # Maximum nutation angle from the energy, 000 eq. (30a): E0 = H0^2/2 (s^2/B + c^2/C).
    E = 0.5 * np.sum(I * samples.omega0**2, axis=1)
    B, C = I[:, 1], I[:, 2]
    s2 = (2 * E / H0**2 - 1 / C) / (1 / B - 1 / C)
    nu = np.degrees(np.arcsin(np.sqrt(np.clip(s2, 0, 1))))
    np.testing.assert_allclose(nu, samples.nutation_deg, atol=1e-6)
    assert 0.0 <= samples.nutation_deg.min() and samples.nutation_deg.max() <= 1.0


def test_sample_torques_scale_and_tilt(samples):
    T = sample_torques(POS, FORCE, DIRECTION, samples)
    d = np.asarray(DIRECTION) / np.linalg.norm(DIRECTION)
    # |T| = |r| F s when r is normal to d (here r = 0.8 z, d in the x-y plane) up to the tilt
    # (which only changes the angle between r and d by at most the tilt: cos-factor below).
    Fi = np.cross(np.asarray(POS), FORCE * samples.thrust_scale[:, None] * d)
    tilt = np.hypot(samples.tilt[:, 0], samples.tilt[:, 1])
    ratio = np.linalg.norm(T, axis=1) / np.linalg.norm(Fi, axis=1)
    assert np.all((ratio <= 1 + 1e-12) & (ratio >= np.cos(tilt) - 1e-12))
    # No error at all: the nominal torque, exactly.
    exact = samples._replace(thrust_scale=np.ones(64), tilt=np.zeros((64, 2)))
    np.testing.assert_allclose(sample_torques(POS, FORCE, DIRECTION, exact),
                               np.broadcast_to(np.cross(POS, FORCE * d), (64, 3)), atol=1e-14)


@pytest.mark.slow  # two compiles (engine, diffrax); the design-job test runs the Monte-Carlo
# through the engine in the default suite, tests/test_taylor_residual.py checks the engine
def test_monte_carlo_matches_the_diffrax_path(samples):
    from flatspin_jax.recovery.converge import evaluate_converged

    # evaluate_converged's tolerance (1e-3 relative), so that both bounds are alike
    r = monte_carlo(samples, POS, FORCE, DIRECTION, t_end=200.0, t_cap=3200.0, rtol=1e-3)
    assert r.n == 64 and 0 < r.n_fast <= r.n_recovered <= 64
    lo, hi = r.p_fast_interval
    assert lo <= r.p_fast <= hi
    # An independent path on 8 of the samples: vmapped diffrax with its own horizon rule.
    idx = np.arange(8)
    T = sample_torques(POS, FORCE, DIRECTION, samples)[idx]
    ref = evaluate_converged(samples.inertia[idx], samples.omega0[idx], T, t_end=200.0,
                             t_cap=3200.0)
    m = ref.evaluation.metrics
    fast = np.asarray(m.recovered) & (np.asarray(ref.evaluation.code) == FAST_RECOVERY)
    np.testing.assert_array_equal(r.motion[idx] == FAST_RECOVERY, fast)
    rec = np.isin(r.motion[idx], (FAST_RECOVERY, SLOW_RECOVERY))
    # Both estimates are within their own bounds of the same limit: they differ by at most
    # the sum of the bounds (each at most max(1e-3 |dE|, 1e-4 N m) when converged).
    tol = 2 * np.maximum(1e-3 * np.abs(m.dE_max_final[rec]), 1e-4) + 1e-9
    assert np.all(np.abs(r.dE[idx][rec] - m.dE_max_final[rec]) <= tol)


def test_sample_torques_of_many_directions_are_the_single_ones(samples):
    # (m, 3) directions under the same samples: column j is the single-direction call.
    dirs = np.array([[-1.0, -1.0, 0.0], [1.0, 0.0, 0.2], [0.0, 0.3, -1.0]])
    T = sample_torques(POS, FORCE, dirs, samples)
    assert T.shape == (64, 3, 3)
    for j, d in enumerate(dirs):
        np.testing.assert_allclose(T[:, j], sample_torques(POS, FORCE, d, samples),
                                   rtol=0, atol=1e-13)


def test_robustness_keys_rank_within_the_tolerance_by_the_residual():
    from flatspin_jax.design.monte_carlo import P_FAST_TOLERANCE, robustness_keys

    p = np.array([0.90, 0.95, 0.945, 0.80])
    dE = np.array([1.0, 9.0, 7.0, np.nan])
    kf, ko = robustness_keys(p, dE, p.max() - P_FAST_TOLERANCE)
    # 0.95 and 0.945 are within 1 point of the best: the smaller residual first; then
    # P(fast) decides; NaN (nothing recovered) sorts as +inf.
    assert list(np.lexsort((ko, kf))) == [2, 1, 0, 3]
    assert ko[3] == np.inf
