"""flatspin_jax.app.studies: 000 Table 1 over phase, 001 Table 2 / eq. 48, 000 Fig. A.1."""

import json

import numpy as np
import pytest

from flatspin_jax.analytic.minor_axis import inor_curve
from flatspin_jax.app.studies import (
    TABLE1_T1_STAR,
    inertia_triangle,
    phase_sweep,
    polar_sweep,
    to_jsonable,
)
from flatspin_jax.physics.units import rpm_to_rad_s


@pytest.fixture(scope="module")
def phases(paper_craft):
    # 8 phases (every 45 deg), no threshold simulations beyond one phase, short fixed run
    return phase_sweep(paper_craft, n_phase=8, check_phases_deg=(90.0,), t_end=60.0,
                       check_t_end=120.0)


#: 000 Table 1 rows 2C/2D print T1* = 3.701 N m; eqs. (25)-(27) and a DOP853 threshold
#: bisection both give 3.6924 N m (ERRATA E-000-T1-CD).
T1_STAR_2CD = 3.6924


def test_phase_sweep_reproduces_table1(phases):
    for nu in phases["nu"]:
        paper = TABLE1_T1_STAR[nu["nu_deg"]]
        assert set(nu["table1"]) == {"0", "90", "180", "270"}
        for p, v in nu["table1"].items():
            assert v["paper"] == paper[float(p)]
            if nu["nu_deg"] == 60.0 and float(p) in (90.0, 270.0):
                assert v["T1_star"] == pytest.approx(T1_STAR_2CD, abs=5e-5)
            else:
                # printed to 4 significant figures: half a unit of the last digit
                assert v["T1_star"] == pytest.approx(paper[float(p)], abs=5e-3), (
                    nu["nu_deg"], p)


def test_phase_sweep_symmetry(phases):
    """T1* depends on w10 only through w10^2 (000 eq. 25): phase p and 360 - p (w1 -> -w1,
    w2 unchanged) give the same T1*; cases C (90) and D (270) are equal."""
    ph = phases["phase_deg"]
    for nu in phases["nu"]:
        T = nu["T1_star"]
        mirror = np.array([int(np.argmin(np.abs(ph - (360.0 - p) % 360.0))) for p in ph])
        np.testing.assert_allclose(T, T[mirror], rtol=1e-9)
        assert nu["table1"]["90"]["T1_star"] == pytest.approx(nu["table1"]["270"]["T1_star"],
                                                              rel=1e-12)
        # not symmetric about 180: A (0) and B (180) differ
        assert nu["table1"]["0"]["T1_star"] > nu["table1"]["180"]["T1_star"] + 1.0


def test_phase_sweep_threshold_simulation(phases):
    for nu in phases["nu"]:
        assert nu["checks_pass"], nu["checks"]
        assert {c["factor"] for c in nu["checks"]} == {0.99, 1.01}


def test_polar_sweep_points(paper_craft):
    res = polar_sweep(paper_craft, magnitudes=(16.0,), alphas_deg=[-50.5],
                      t1_values=(30.0,), t2_values=[-20.0])
    c16, c30 = res["curves"]
    # 001 Table 2 row 50.5 deg: long-run dE_max(inf) = 1.1303 (printed 1.135)
    assert c16["motion_name"] == ["fast_recovery"]
    assert c16["dE_num"][0] == pytest.approx(1.130, rel=0.01)
    # eq. 48 at T = (30, -20) N m, deep in the fast zone: within 5 % of the numerical value
    assert c30["eq48_applies"][0]
    assert c30["dE_fresnel"][0] == pytest.approx(c30["dE_num"][0], rel=0.05)
    json.dumps(to_jsonable(res))


def test_inertia_triangle(paper_craft):
    n = 41  # x step 0.025, y step 0.0125: (0.5, 0.75) is a grid node
    res = inertia_triangle(n=n, spin_rpm=5.0, C=400.0)
    x, y, inor, tn = res["x"], res["y"], res["I_nor"], res["T1_star_norm"]
    assert np.all(np.isnan(inor[~res["inside"]]))
    assert np.all(np.isfinite(inor[res["inside"]])) and np.all(tn[res["inside"]] > 0)
    # along constant-I_nor curves: the grid's I_nor at (x, y) lies on inor_curve(I_nor, x)
    rng = np.random.default_rng(0)
    ii, jj = np.nonzero(res["inside"])
    for k in rng.choice(len(ii), 8, replace=False):
        i, j = ii[k], jj[k]
        assert float(inor_curve(inor[i, j], x[j])) == pytest.approx(y[i], abs=1e-9)
    i = int(np.argmin(np.abs(y - 0.75)))
    j = int(np.argmin(np.abs(x - 0.5)))
    assert (x[j], y[i]) == (0.5, 0.75)
    Omega0 = rpm_to_rad_s(5.0)
    assert tn[i, j] == pytest.approx(16.2202 / (400.0 * Omega0**2), rel=1e-5)
    assert res["paper"]["T1_star"] == pytest.approx(16.2202, abs=1e-4)
    json.dumps(to_jsonable(res))
