"""Finite burn (design/burn.py) checked against an independent scipy DOP853 integration.

Thruster r = (0, 0, 0.8) m, F = 20 N, nominal (-1, -1, 0)/sqrt(2) (T(0) = 16 N m at alpha
= -45 deg), 30 deg cone, Isp 220 s, nu_max = 5 deg, horizon 200 s, paper craft, 5 rpm flat
spin. The coast after the cut-off is integrated torque-free with scipy and its largest
nutation (angle between H and the x axis) measured numerically on a dense grid.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import ATOL, RTOL, euler_rhs
from scipy.integrate import solve_ivp

import flatspin_jax as fs
from flatspin_jax.design.burn import burn_metrics, burn_search, burn_trajectory
from flatspin_jax.physics.torque import Thruster

INERTIA = (200.0, 300.0, 400.0)
NU_MAX = 5.0  # deg
F, ISP = 20.0, 220.0
BATCH = 16


@pytest.fixture(scope="module")
def w0():
    return fs.flat_spin(spin_rpm=5.0)


@pytest.fixture(scope="module")
def thruster():
    return Thruster((0.0, 0.0, 0.8), F, (-1.0, -1.0, 0.0), cone_half_angle_deg=30.0, isp=ISP)


@pytest.fixture(scope="module")
def result(paper_craft, w0, thruster):
    return burn_search(paper_craft, w0, thruster, nu_max_deg=NU_MAX, n_grid=7, n_starts=2,
                       max_steps=30, tol_deg=1e-2)


@pytest.fixture(scope="module")
def t_off_and_grad(paper_craft, w0, thruster):
    """(t_off [s], d t_off / d tilt [s/deg]) at tilts (k, 2) [deg], public burn_metrics,
    one compiled batch of BATCH lanes."""
    def t_off(tilt_deg):
        T = thruster.torque(jnp.deg2rad(tilt_deg))
        return burn_metrics(paper_craft, w0, T, nu_max=math.radians(NU_MAX)).t_off

    f = jax.jit(jax.vmap(jax.value_and_grad(t_off)))

    def run(tilts):
        tilts = np.asarray(tilts, float)
        pad = np.concatenate([tilts, np.repeat(tilts[:1], BATCH - len(tilts), axis=0)])
        v, g = f(jnp.asarray(pad))
        return np.asarray(v)[: len(tilts)], np.asarray(g)[: len(tilts)]

    return run


def _scipy_burn(omega0, torque, t_off, coast=120.0, n=240_001):
    """scipy states: burn solution (dense) and coast samples (t, w) after t_off."""
    args = (*INERTIA, *torque)
    burn = solve_ivp(euler_rhs, (0.0, t_off), np.asarray(omega0, float), method="DOP853",
                     rtol=RTOL, atol=ATOL, args=args, dense_output=True)
    free = solve_ivp(euler_rhs, (t_off, t_off + coast), burn.y[:, -1], method="DOP853",
                     rtol=RTOL, atol=ATOL, args=(*INERTIA, 0.0, 0.0, 0.0), dense_output=True)
    ts = np.linspace(t_off, t_off + coast, n)
    return burn, ts, free.sol(ts).T


def _nutation_deg(w):
    """Angle between H and the x axis (either end) [deg], numerically from the states."""
    h = np.asarray(INERTIA) * w
    return np.degrees(np.arccos(np.clip(np.abs(h[..., 0]) / np.linalg.norm(h, axis=-1), 0, 1)))


def _coast_nutation_closed_form_deg(w):
    A, B, C = INERTIA
    dEmax = (B * (B - A) * w[..., 1] ** 2 + C * (C - A) * w[..., 2] ** 2) / (2 * A)
    H2 = np.sum((np.asarray(INERTIA) * w) ** 2, axis=-1)
    return np.degrees(np.arcsin(np.sqrt(np.clip(2 * A * B * dEmax / ((B - A) * H2), 0, 1))))


def test_cut_off_gives_nu_max_on_the_scipy_coast(result, w0):
    burn, ts, w = _scipy_burn(w0, result.torque, result.t_off)
    nut = _nutation_deg(w)
    assert nut.max() == pytest.approx(NU_MAX, abs=1e-4)
    assert result.nu_final_deg == pytest.approx(NU_MAX, abs=1e-9)
    assert result.sep_margin == pytest.approx(math.cos(math.radians(NU_MAX)) ** 2, abs=1e-9)
    # The spin about x at cut-off, from scipy.
    assert result.spin_rate_x_rpm == pytest.approx(burn.y[0, -1] * 60 / (2 * math.pi),
                                                   rel=1e-6)
    # Cutting earlier (between the crossing and t_off) leaves more nutation.
    assert 0 < result.t_sep < result.t_off
    early = np.linspace(result.t_sep + 0.05, result.t_off - 1e-3, 4001)
    nu_early = _coast_nutation_closed_form_deg(burn.sol(early).T)
    assert np.all(nu_early > NU_MAX)
    # ... checked numerically too for three early cut-offs.
    for t_cut in early[[0, 2000, 3600]]:
        _, _, w_c = _scipy_burn(w0, result.torque, t_cut, coast=80.0, n=80_001)
        assert _nutation_deg(w_c).max() > NU_MAX + 1e-3


def test_propellant_and_search_beats_a_scan(result, t_off_and_grad):
    assert result.propellant_kg == pytest.approx(F * result.t_off / (ISP * 9.80665),
                                                 rel=1e-12)
    assert math.hypot(*result.tilt_deg) <= 30.0 + 1e-9
    assert result.t_off <= result.grid_best_t_off
    # A small scan over the cone (7.5 deg spacing, in batches), unlike the search grid.
    g = np.arange(-30.0, 30.01, 7.5)
    pts = np.array([(a, b) for a in g for b in g if math.hypot(a, b) <= 30 + 1e-9])
    t_scan = np.concatenate([t_off_and_grad(pts[k:k + BATCH])[0]
                             for k in range(0, len(pts), BATCH)])
    t_scan = np.where(np.isfinite(t_scan), t_scan, np.inf)
    assert result.t_off <= t_scan.min() + 1e-6


def test_t_off_gradient_matches_finite_differences(t_off_and_grad):
    x0, h = np.array([-6.0, 2.0]), 1e-3
    pts = np.array([x0, x0 + [h, 0], x0 - [h, 0], x0 + [0, h], x0 - [0, h]])
    v, g = t_off_and_grad(pts)
    fd = np.array([(v[1] - v[2]) / (2 * h), (v[3] - v[4]) / (2 * h)])
    assert np.all(np.isfinite(v))
    np.testing.assert_allclose(g[0], fd, rtol=1e-4, atol=1e-6)
    assert np.linalg.norm(g[0]) > 1e-3  # not a trivially flat point


def test_burn_trajectory_coasts_at_nu_max(paper_craft, w0, result):
    tr = burn_trajectory(paper_craft, w0, result.torque, result.t_off,
                         t_end=result.t_off + 60.0, n=3000)
    after = tr["times"] > result.t_off
    assert tr["nutation_x_deg"][after].max() == pytest.approx(NU_MAX, abs=2e-3)
    assert np.all(tr["nutation_x_deg"][after] <= NU_MAX + 1e-6)
    _, _, w = _scipy_burn(w0, result.torque, result.t_off, coast=60.0, n=11)
    np.testing.assert_allclose(tr["omegas"][-1], w[-1], atol=1e-7)


def test_bad_inputs_raise(paper_craft, w0, thruster):
    T = thruster.torque()
    with pytest.raises(ValueError, match="nu_max"):
        burn_metrics(paper_craft, w0, T, nu_max=2.0)
    with pytest.raises(ValueError, match="nu_max"):
        burn_metrics(paper_craft, w0, T, nu_max=-0.1)
    with pytest.raises(ValueError, match="nu_max_deg"):
        burn_search(paper_craft, w0, thruster, nu_max_deg=95.0)
    with pytest.raises(ValueError, match="t_off"):
        burn_trajectory(paper_craft, w0, T, 250.0, t_end=200.0)
    with pytest.raises(ValueError, match="Thruster"):
        burn_search(paper_craft, w0, "thruster")
    with pytest.raises(ValueError, match="n_grid"):
        burn_search(paper_craft, w0, thruster, n_grid=0)
