"""The residual of the Taylor batch engine (flatspin_jax.batch.taylor.residual_batch):
dE_max(inf) and t_s with their error bounds, t(w3 = 0), t(w2 = 0), against the diffrax path
(recovery/converge.py evaluate_converged, the same estimator and horizon rule), the 3000 s
scipy references of tests/test_converge.py, and 001 Tables 1-2 (paper craft, 5 rpm flat
spin about +z, t_end = 200 s).

One Taylor batch and one diffrax batch serve the whole module (each size is a compilation).
The diffrax batch is capped at 200 s (one step buffer, one compilation), the Taylor batch
runs to the default cap of 3200 s: where both stop at 200 s they read the same window of the
same trajectory, so they agree to the integrators' accuracy; elsewhere both estimate the same
limit, each within its own bound of it, so they differ by at most the sum of the bounds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference import PAPER_INERTIA, first_zero_dense, reference_events

from flatspin_jax.analytic.published import TABLE1_001
from flatspin_jax.batch.taylor import residual_batch
from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.physics.states import flat_spin
from flatspin_jax.recovery.classify import FAST_RECOVERY, NO_RECOVERY, SLOW_RECOVERY
from flatspin_jax.recovery.converge import RESOLUTION, evaluate_converged

try:  # works whether or not tests/ becomes a package
    from .test_converge import REF_3000, polar16
except ImportError:
    from test_converge import REF_3000, polar16

CRAFT = Spacecraft(200.0, 300.0, 400.0)
OMEGA0 = np.asarray(flat_spin(spin_rpm=5.0))
ALPHAS = tuple(sorted(REF_3000))  # the ten rows of 001 Table 2
TABLE1 = {key: tuple(float(v) for v in col["T"]) for key, col in TABLE1_001.items()}
N_RANDOM = 20
#: t_s [s] of 001 Table 1's columns from scipy runs of 1500-3000 s (ERRATA.md E-001-T1-ts).
T_S_CONVERGED = {"T*": 49.1402, "10,-10": 31.3657}


def random_torques(n, seed):
    """|T| in [14, 40] N m at -alpha in [0, 80] deg: the fourth quadrant of 001 Fig. 2,
    mostly recovering, fast and slow (some may not cross within the horizon)."""
    rng = np.random.default_rng(seed)
    mag, ang = rng.uniform(14.0, 40.0, n), np.radians(rng.uniform(0.0, 80.0, n))
    return np.stack([mag * np.cos(ang), -mag * np.sin(ang), np.zeros(n)], -1)


def torque3(T12):
    return (T12[0], T12[1], 0.0)


@pytest.fixture(scope="module")
def cases():
    """Rows: N_RANDOM random torques, 001 Table 1 (T*, (10, -10)), 001 Table 2, T = (10, 0)
    N m (below T*: periodic, never crosses) and the mirror of Table 1's (10, -10)."""
    rows = [*random_torques(N_RANDOM, 7), torque3(TABLE1["T*"]), torque3(TABLE1["10,-10"]),
            *(torque3(polar16(a)) for a in ALPHAS), (10.0, 0.0, 0.0), (-10.0, 10.0, 0.0)]
    return np.array(rows, dtype=float)


@pytest.fixture(scope="module")
def taylor(cases):
    return residual_batch(CRAFT, OMEGA0, cases)


@pytest.fixture(scope="module")
def diffrax_ref(cases):
    # the first 32 rows (one chunk of the evaluator): random torques, Table 1, Table 2
    return evaluate_converged(CRAFT, OMEGA0, cases[:N_RANDOM + 2 + len(ALPHAS)], t_cap=200.0)


def test_agrees_with_the_diffrax_path(taylor, diffrax_ref):
    n = N_RANDOM + 2 + len(ALPHAS)
    d = diffrax_ref
    m = d.evaluation.metrics
    both = np.asarray(m.recovered) & taylor.recovered[:n]
    assert both.sum() >= n - 4
    same = both & (taylor.t_end_used[:n] == 200.0)
    assert same.sum() >= 10
    # The same window of the same trajectory: the samples differ by the integrators'
    # errors (diffrax rtol 1e-10 on its dense interpolant, Taylor tol 1e-13), ~1e-8
    # relative in the rates; the fit amplifies them little (measured 1e-8 relative in
    # dE_max(inf), 1e-10 s in t_s). 1e-6 relative / 1e-6 s leaves two orders to spare.
    np.testing.assert_allclose(taylor.dE_max_final[:n][same], d.dE_max_final[same], rtol=1e-6)
    np.testing.assert_allclose(taylor.t_s[:n][same], d.t_s[same], rtol=0, atol=1e-6)
    assert np.array_equal(taylor.converged[:n][same], d.converged[same])
    # Where the Taylor lanes went on, the diffrax bound at 200 s did not meet the
    # tolerance either (the same rule on the same estimates). Its value there is no
    # reference: a bound read before the asymptotic regime can miss (001 Table 2 row 70
    # at 200 s: 0.0522 N m, bound 9.5e-4, against 0.0840), which is why the horizon grows.
    assert not d.converged[both & ~same].any()
    # The events up to the crossing and after it: the same times (refined to ~1e-12 s on
    # the step polynomial; diffrax bisects its interpolant, error ~1e-8 s measured).
    # (The engine counts the w1 minima up to the crossing only, as classify_batch does.)
    t_sep = np.asarray(m.t_sep)
    for field in ("t_sep", "t_first_min_w1", "t_second_min_w1", "t_w3_zero", "t_w2_zero"):
        b = np.asarray(getattr(m, field))
        if "min" in field:
            b = np.where(b > t_sep, np.nan, b)
        a, b = getattr(taylor, field)[:n][both], b[both]
        assert np.array_equal(np.isnan(a), np.isnan(b)), field
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-6, equal_nan=True, err_msg=field)
    assert np.array_equal(taylor.motion[:n][both], np.asarray(d.evaluation.code)[both])


def test_table2_residuals_within_one_percent(taylor):
    # 001 Table 2 against the 3000 s scipy references: every row within its bound and 1 %,
    # converged; the horizons those of evaluate_converged (tests/test_converge.py: the slow
    # rows 65 and 70 need 800 and 1600 s)
    i0 = N_RANDOM + 2
    rows = slice(i0, i0 + len(ALPHAS))
    assert taylor.converged[rows].all() and taylor.ok[rows].all()
    assert list(taylor.t_end_used[rows]) == [200.0, 200.0, 200.0, 400.0, 200.0, 400.0, 200.0,
                                             400.0, 800.0, 1600.0]
    for i, a in enumerate(ALPHAS):
        dE, ts = REF_3000[a]
        # the reference's own reduction error (~1/200 of the 200 s estimate's, its
        # docstring) is covered by the estimator's resolution floor, added once more
        err = abs(taylor.dE_max_final[i0 + i] - dE)
        assert err <= min(0.01 * dE, taylor.dE_max_final_bound[i0 + i] + RESOLUTION * dE), a
        assert abs(taylor.t_s[i0 + i] - ts) <= taylor.t_s_bound[i0 + i], a
    # slow from -alpha = 65 deg on (001 sec. 3, Table 2), fast before
    assert list(taylor.motion[rows]) == [FAST_RECOVERY] * 8 + [SLOW_RECOVERY] * 2


def test_table1_events(taylor):
    # 001 Table 1 prints its times to 3 decimals (1 for t_sep of (10, -10), "35.6"): half a
    # unit of the last digit
    for j, key in enumerate(("T*", "10,-10")):
        col = TABLE1_001[key]
        i = N_RANDOM + j
        got = (taylor.t_first_min_w1[i], taylor.t_sep[i], taylor.t_w3_zero[i],
               taylor.t_w2_zero[i])
        for g, printed in zip(got, col["times"], strict=True):
            digits = len(printed.split(".")[1])
            assert abs(g - float(printed)) <= 0.5 * 10.0**-digits + 1e-9, (key, g, printed)
        # t_s: the printed values look like finite-window fits (ERRATA.md E-001-T1-ts);
        # against the converged ones given there to 4 decimals (half a unit added)
        assert abs(taylor.t_s[i] - float(col["t_s"])) <= 0.01, key
        assert abs(taylor.t_s[i] - T_S_CONVERGED[key]) <= taylor.t_s_bound[i] + 5e-5, key
    i = N_RANDOM + 1
    assert abs(taylor.dE_max_final[i] - float(TABLE1_001["10,-10"]["dE"][1])) <= 5e-4


def test_no_crossing_and_mirror(cases, taylor):
    i = len(cases) - 2  # T = (10, 0): runs to the cap, never crosses
    assert taylor.motion[i] == NO_RECOVERY and taylor.ok[i] and not taylor.converged[i]
    assert taylor.t_end_used[i] == 3200.0
    for f in ("t_sep", "t_s", "dE_max_final", "dE_max_final_bound", "t_s_bound", "t_w3_zero",
              "t_w2_zero"):
        assert math.isnan(getattr(taylor, f)[i]), f
    # T1 < 0 runs as its mirror (10, -10): the same motion up to the rotation by pi about z
    j, k = len(cases) - 1, N_RANDOM + 1
    for f in ("t_sep", "t_w3_zero", "t_w2_zero", "t_s", "dE_max_final", "dE_max_final_bound",
              "t_end_used"):
        assert getattr(taylor, f)[j] == getattr(taylor, f)[k], f


def test_crossing_by_gives_the_classes_at_t_end(cases, diffrax_ref):
    # crossing_by = t_end stops the lanes without a crossing there: the classes and times
    # at t_end (the diffrax batch is capped there; the same events, ~1e-8 s). The same
    # batch size as the module's Taylor batch and dynamic options: no new compilation.
    r = residual_batch(CRAFT, OMEGA0, cases, t_cap=400.0, crossing_by=200.0)
    n = N_RANDOM + 2 + len(ALPHAS)
    m = diffrax_ref.evaluation.metrics
    assert np.array_equal(r.motion[:n], np.asarray(diffrax_ref.evaluation.code))
    np.testing.assert_allclose(r.t_sep[:n], m.t_sep, rtol=0, atol=1e-6, equal_nan=True)
    t2 = np.asarray(m.t_second_min_w1)  # the engine counts minima up to the crossing
    t2 = np.where(t2 > np.asarray(m.t_sep), np.nan, t2)
    np.testing.assert_allclose(r.t_second_min_w1[:n], t2, rtol=0, atol=1e-6, equal_nan=True)
    assert r.t_end_used[n] == 200.0 and r.motion[n] == NO_RECOVERY  # T = (10, 0)
    assert np.all(r.t_end_used <= 400.0)


def test_invalid_inputs():
    T = np.array([[10.0, -10.0, 0.0]])
    with pytest.raises(ValueError, match="power of two"):
        residual_batch(CRAFT, OMEGA0, T, t_end=200.0, t_cap=1000.0)
    with pytest.raises(ValueError, match="crossing_by"):
        residual_batch(CRAFT, OMEGA0, T, crossing_by=100.0)
    with pytest.raises(ValueError, match="rtol"):
        residual_batch(CRAFT, OMEGA0, T, rtol=0.0)


def test_a_few_hundred_random_torques_against_evaluate_converged():
    # 256 random torques, both engines with the cap 400 s (the diffrax path's long
    # horizons are what makes the 3200 s version below slow): where both converge, each
    # within its bound of the limit (their difference within the sum of the bounds); at
    # the same horizon the same window of the same trajectory, hence the same value to
    # the integrators' errors (see test_agrees_with_the_diffrax_path: 1e-6 relative)
    T = random_torques(256, 5)
    r = residual_batch(CRAFT, OMEGA0, T, t_cap=400.0)
    d = evaluate_converged(CRAFT, OMEGA0, T, t_cap=400.0)
    both = np.asarray(d.evaluation.metrics.recovered) & r.recovered
    assert both.sum() >= 200
    assert np.array_equal(r.motion[both], np.asarray(d.evaluation.code)[both])
    conv = both & r.converged & np.asarray(d.converged)
    assert conv.sum() >= 150
    err = np.abs(r.dE_max_final - d.dE_max_final)
    assert np.all(err[conv] <= r.dE_max_final_bound[conv] + d.dE_max_final_bound[conv])
    err_ts = np.abs(r.t_s - d.t_s)
    assert np.all(err_ts[conv] <= r.t_s_bound[conv] + d.t_s_bound[conv] + 1e-6)
    same = both & (r.t_end_used == d.t_end_used)
    assert same.sum() >= 200
    np.testing.assert_allclose(r.dE_max_final[same], d.dE_max_final[same], rtol=1e-6)
    np.testing.assert_allclose(r.t_s[same], d.t_s[same], rtol=0, atol=1e-5)


def test_a_grazing_w3_zero_is_found():
    # After this slow recovery (crossing 131.3 s) w3 dips 1.34e-7 rad/s below zero near
    # t = 501.39 s, inside one Taylor step, and comes back; the next zero is 2.4 s later.
    # The reference samples the dense DOP853 solution (rtol 1e-12) inside every step.
    # Conditioning: w3' there is 1.1e-4 rad/s^2, so an error of 1e-9 rad/s in w3 (far
    # above either integrator's) moves the root by 1e-5 s.
    T = np.array([(3.294117647058824, -9.254901960784313, 0.0)])
    ref = reference_events(PAPER_INERTIA, OMEGA0, T[0], t_end=510.0)
    t3 = first_zero_dense(ref.sol, 2)
    assert 501.0 < t3 < 502.0 and ref.t_w3_zero > t3 + 2.0  # scipy's sign test misses it
    r = residual_batch(CRAFT, OMEGA0, T)
    assert r.t_w3_zero[0] == pytest.approx(t3, abs=1e-5)
    assert r.t_w2_zero[0] == pytest.approx(first_zero_dense(ref.sol, 1, t3), abs=1e-5)


def test_two_passes_give_the_one_pass_results(monkeypatch):
    # The second pass re-runs the long cases from t = 0 on lanes of their own; a lane's
    # arithmetic is independent of the others, so every field is bit for bit that of one
    # pass to t_cap (001 Table 2 rows 65 and 70 need 800 and 1600 s, row 45 200 s).
    from flatspin_jax.batch import taylor

    T = np.array([torque3(polar16(a)) for a in (45.0, 65.0, 70.0)] + [(10.0, 0.0, 0.0)])
    two = residual_batch(CRAFT, OMEGA0, T)
    assert two.t_end_used[2] > 4 * 200.0  # row 70 went through the second pass
    monkeypatch.setattr(taylor, "_FIRST_PASS_HORIZONS", 16)
    one = residual_batch(CRAFT, OMEGA0, T)
    for f in ("motion", "t_sep", "t_w3_zero", "t_w2_zero", "t_s", "dE_max_final",
              "dE_max_final_bound", "t_s_bound", "t_end_used", "converged", "n_steps", "ok"):
        np.testing.assert_array_equal(getattr(two, f), getattr(one, f), err_msg=f)


@pytest.mark.slow
def test_random_torques_against_evaluate_converged():
    # a few hundred random torques, both engines with the default cap of 3200 s: where both
    # converge, each within its bound of the limit; where the horizons agree, the same value
    T = random_torques(320, 11)
    r = residual_batch(CRAFT, OMEGA0, T)
    d = evaluate_converged(CRAFT, OMEGA0, T)
    both = np.asarray(d.evaluation.metrics.recovered) & r.recovered
    assert both.sum() >= 250
    assert np.array_equal(r.motion[both], np.asarray(d.evaluation.code)[both])
    err = np.abs(r.dE_max_final - d.dE_max_final)
    assert np.all(err[both] <= r.dE_max_final_bound[both] + d.dE_max_final_bound[both])
    same = both & (r.t_end_used == d.t_end_used)
    np.testing.assert_allclose(r.dE_max_final[same], d.dE_max_final[same], rtol=1e-6)
    err_ts = np.abs(r.t_s - d.t_s)
    assert np.all(err_ts[both] <= r.t_s_bound[both] + d.t_s_bound[both] + 1e-6)


@pytest.mark.slow
def test_per_case_craft_and_state():
    # per-case inertias and states ride in the lanes: the same craft per case gives the
    # shared path's numbers bit for bit; a craft twice as large under twice the torque has
    # the same rates (000 eq. 1), so twice the energies and the same times
    T = np.array([[10.0, -10.0, 0.0], [13.71, -8.25, 0.0], [6.76, -14.5, 0.0]])
    a = residual_batch(CRAFT, OMEGA0, T, t_cap=800.0)
    one = np.ones(3)
    b = residual_batch(Spacecraft(200.0 * one, 300.0 * one, 400.0 * one),
                       np.tile(OMEGA0, (3, 1)), T, t_cap=800.0)
    for f in ("dE_max_final", "t_s", "dE_max_final_bound", "t_w3_zero", "t_w2_zero",
              "t_end_used", "motion"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    s = np.array([1.0, 2.0, 1.0])
    c = residual_batch(Spacecraft(200.0 * s, 300.0 * s, 400.0 * s), OMEGA0, T * s[:, None],
                       t_cap=800.0)
    assert c.dE_max_final[1] == pytest.approx(2.0 * a.dE_max_final[1], rel=1e-12)
    assert c.t_s[1] == pytest.approx(a.t_s[1], abs=1e-9)
