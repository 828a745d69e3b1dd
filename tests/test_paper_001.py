"""001 (Janssens & van der Ha, equatorial torque): Tables 1 and 2, motion classes, and the
dE_max(inf) estimator against long runs.

Paper craft A, B, C = 200, 300, 400 kg m^2 in a 5 rpm flat spin about +z (000 eq. 23-24).
Event times are compared with the tables to one unit of their last printed digit (the
paper rounds both its inputs and its outputs; the library agrees with the independent
scipy reference in ``tests/reference.py`` to ~1e-8 s, see the slow test at the end).

Rows that cannot match are listed in ``TABLE2_MISMATCHES`` with the numbers; for them the
test checks the library against the scipy reference (or a long scipy run) instead, and
checks that the paper value really is off, so the list cannot go stale silently.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flatspin_jax.analytic.published import (
    TABLE1_001,
    TABLE2_001,
    TABLE2_001_APPROXIMATE,
    TABLE2_001_MAGNITUDE,
    TEXT_000,
    TEXT_001,
)
from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.physics.states import flat_spin
from flatspin_jax.recovery.classify import motion_name
from flatspin_jax.recovery.events import recovery_metrics
from flatspin_jax.recovery.simulate import simulate

try:  # works whether or not tests/ becomes a package
    from . import reference as ref
except ImportError:
    import reference as ref

CRAFT = Spacecraft(200.0, 300.0, 400.0)
OMEGA0 = flat_spin(spin_rpm=5.0)
OMEGA0_NP = ref.flat_spin_state(5.0)

#: T1* [N m] of the paper craft in a 5 rpm flat spin: the root of 000 eqs. (26)-(27),
#: computed independently by brentq in ``reference.critical_torque_T1`` (checked below).
T1_STAR = 16.220220348

#: E-001-T1-Tstar: the T* column of 001 Table 1 uses T1 = 16.2203 N m, i.e. its printed
#: 6 digits, 8e-5 N m above T1*. The events near the saddle are extremely sensitive to it:
#: 000's rounded 16.22 N m lies *below* T1* and does not recover at all (test below).
T_STAR_COLUMN = (*(float(v) for v in TABLE1_001["T*"]["T"]), 0.0)
T_GREEN = (*(float(v) for v in TEXT_001["green_T"]), 0.0)  # 001 Fig. 6 green dot, Fig. 7b


def torque(T) -> jax.Array:
    # Always a float64 (3,) array: ints or Python tuples would retrace recovery_metrics.
    t = [float(v) for v in T] + [0.0] * (3 - len(T))
    return jnp.asarray(t, dtype=jnp.float64)


_CACHE: dict = {}


def metrics(T):
    """recovery_metrics of the paper craft (default options, t_end = 200 s), cached."""
    key = tuple(float(v) for v in T)
    if key not in _CACHE:
        m = recovery_metrics(CRAFT, OMEGA0, torque(key))
        _CACHE[key] = jax.tree_util.tree_map(np.asarray, m)
    return _CACHE[key]


def polar16(alpha_deg: float):
    """|T| = 16 N m at -alpha [deg] toward -y (001 Table 2)."""
    a = math.radians(alpha_deg)
    mag = float(TABLE2_001_MAGNITUDE)
    return (mag * math.cos(a), -mag * math.sin(a), 0.0)


def test_T1_star_reference():
    # 000: u* = 23.22 deg, T1* = 16.22 N m; 001 Table 1 prints 16.2203.
    ct = ref.critical_torque_T1(ref.PAPER_INERTIA, OMEGA0_NP)
    assert ct.T1 == pytest.approx(T1_STAR, abs=1e-9)
    assert math.degrees(ct.u_star) == pytest.approx(float(TEXT_000["u_star"]), abs=0.005)
    assert not ct.endpoint


# -- 001 Table 1 --------------------------------------------------------------------------

# 001 Table 1 as printed (analytic.published): times [s], w1 [rad/s] at the events (None =
# printed "≈0"), t_s [s], dE_max initial/final [N m], per column.
def _table1_column(spec, T):
    return dict(T=T, times=tuple(float(v) for v in spec["times"]),
                w1=tuple(None if v is None else float(v) for v in spec["w1"]),
                t_s=float(spec["t_s"]), dE=tuple(float(v) for v in spec["dE"]))


TABLE1 = {"T*": _table1_column(TABLE1_001["T*"], T_STAR_COLUMN),
          "10,-10": _table1_column(TABLE1_001["10,-10"], T_GREEN)}

# Reference event times from reference.reference_events (DOP853, rtol 1e-12): hand-checked.
TABLE1_SCIPY = {
    "T*": (32.8735, 53.1879, 55.5266, 61.2909),
    "10,-10": (20.1334, 35.6000, 43.2417, 47.3166),
}


def _table1_values(column):
    """Library event times and w1 there; w1 at w3 = 0 / w2 = 0 from the dense output."""
    T = TABLE1[column]["T"]
    m = metrics(T)
    times = (m.t_first_min_w1, m.t_sep, m.t_w3_zero, m.t_w2_zero)
    traj = simulate(CRAFT, OMEGA0, torque(T))
    w1 = [float(traj.evaluate(jnp.asarray(t))[0]) for t in times]
    return m, np.array(times, float), np.array(w1)


@pytest.mark.parametrize("column", list(TABLE1))
def test_table1_event_times(column):
    m, times, w1 = _table1_values(column)
    row = TABLE1[column]
    assert bool(m.ok) and bool(m.recovered)
    np.testing.assert_allclose(times, row["times"], atol=0.01, rtol=0)
    np.testing.assert_allclose(times, TABLE1_SCIPY[column], atol=6e-5, rtol=0)
    assert float(m.t_s) == pytest.approx(row["t_s"], abs=0.01)
    # w1 at the events to the printed digits (3 decimals: half a unit of the last one).
    for printed, got in zip(row["w1"], w1, strict=True):
        if printed is None:  # "~0": the first minimum just grazes zero at T1 = 16.2203
            assert 0.0 <= got < 0.005
        else:
            assert got == pytest.approx(printed, abs=0.0005 + 1e-9)
    assert float(m.w1_first_min) == pytest.approx(w1[0], abs=1e-9)
    assert float(m.w1_at_sep) == pytest.approx(w1[1], abs=1e-9)
    dE0, dEf = row["dE"]
    assert float(m.dE_max_initial) == pytest.approx(dE0, rel=0.01)
    assert float(m.dE_max_final) == pytest.approx(dEf, rel=0.01)


@pytest.mark.parametrize("column", list(TABLE1))
def test_table1_against_scipy(column):
    # The library's four events against the independent scipy solve, to 1e-6 s.
    ev = ref.reference_events(ref.PAPER_INERTIA, OMEGA0_NP, TABLE1[column]["T"])
    m = metrics(TABLE1[column]["T"])
    got = (m.t_first_min_w1, m.t_sep, m.t_w3_zero, m.t_w2_zero)
    want = (ev.t_first_min_w1, ev.t_sep, ev.t_w3_zero, ev.t_w2_zero)
    np.testing.assert_allclose(np.array(got, float), want, atol=1e-6, rtol=0)
    assert float(m.w1_at_sep) == pytest.approx(ev.w1(ev.t_sep), abs=1e-8)


def test_table1_T_star_sensitivity():
    # 000 prints T1* = 16.22 N m; 001's column needs its 16.2203: 16.22 < T1* = 16.22022
    # never recovers (periodic about z).
    T1_000 = float(TEXT_000["T1_star"])
    assert T1_000 < T1_STAR < T_STAR_COLUMN[0]
    assert motion_name(metrics((T1_000, 0.0, 0.0))) == "no_recovery"
    assert motion_name(metrics(T_STAR_COLUMN)) == "fast_recovery"


# -- 001 Table 2: |T| = 16 N m ------------------------------------------------------------

# -alpha [deg], printed (T1, T2) [N m], t(w1,min), t_sep, t(w3=0) [s], dE_max(inf) [N m]
# (analytic.published), and the tolerance the printed dE_max(inf) carries (one unit of its
# last digit; "~18" and "~8" count as integers).
def _unit(printed: str) -> float:
    return 10.0 ** -(len(printed.split(".")[1]) if "." in printed else 0)


TABLE2 = [
    (alpha, tuple(float(v) for v in T), float(t_min), float(t_sep), float(t_w3), float(dE),
     1.0 if alpha in TABLE2_001_APPROXIMATE else _unit(dE))
    for alpha, (T, t_min, t_sep, t_w3, dE) in TABLE2_001.items()
]
TIME_TOL = 0.01  # s: one unit of the printed 2nd decimal (t(w3=0) of 65/70: 1 s)

#: Which torque reproduces each row: 16 (cos, sin)(-alpha) except row 31.08 (ERRATA.md
#: E-001-T2-31), which only matches with its printed (13.71, -8.25) (|T| = 16.0008 N m at
#: 31.04 deg): with the exact 16 N m at 31.08 deg t(w1,min) = 14.861 s (paper 14.85).
USE_PRINTED_TORQUE = {31.08}

#: dE_max(inf) [N m] of long scipy runs (reference.long_run_asymptotes, 1500 s, tail mean
#: over the last 150 s): regenerated by ``test_table2_long_run_values`` (slow).
LONG_RUN_DE = {
    31.08: 18.5625,  # printed torque (13.71, -8.25); 16 N m at 31.08 deg gives 18.5144
    40.0: 8.7611,
    45.0: 3.6341,
    50.0: 1.1665,
    50.5: 1.1303,
    51.0: 1.1277,
    55.0: 1.9066,  # the printed (9.18, -13.01) gives 2.0032
    60.0: 2.9976,
    65.0: 2.0928,
    70.0: 0.0848,
}

#: Rows that cannot match 001 Table 2 (for ERRATA.md), (row, quantity) -> ours: the library
#: = scipy event times, or the long-run dE_max(inf) (the paper's value is in TABLE2).
TABLE2_MISMATCHES = {
    # E-001-T2-55: neither 16 N m at 55 deg (19.697, 32.509, 43.299) nor the printed
    # (9.18, -13.01) (19.717, 32.675, 43.288) gives the row; its t(w1,min) = 19.75
    # repeats row 60's (copied/shifted).
    (55.0, "t_min"): 19.697,
    (55.0, "t_sep"): 32.509,
    (55.0, "t_w3"): 43.299,
    # E-001-T2-65: t(w3=0) of row 65 is 66.77 s (the slow zone's first row; no zero at 53).
    (65.0, "t_w3"): 66.773,
    # E-001-T2-50: t(w3=0) of row 50 is 39.592 s (printed torque: 39.624), not 39.56.
    (50.0, "t_w3"): 39.592,
    # E-001-T2-dE: the printed values are approximate (finite-time readings); against the
    # long runs, 45, 50.5, 51, 60, 65 and 70 miss by more than one unit of the last digit.
    (45.0, "dE"): 3.634,
    (50.5, "dE"): 1.130,
    (51.0, "dE"): 1.1277,
    (60.0, "dE"): 2.9976,
    (65.0, "dE"): 2.0928,
    (70.0, "dE"): 0.0848,
}


def _row_torque(alpha, printed):
    return (*printed, 0.0) if alpha in USE_PRINTED_TORQUE else polar16(alpha)


@pytest.mark.parametrize("row", TABLE2, ids=[f"{r[0]:g}deg" for r in TABLE2])
def test_table2_event_times(row):
    alpha, printed, t_min, t_sep, t_w3, _, _ = row
    T = _row_torque(alpha, printed)
    m = metrics(T)
    assert bool(m.ok) and bool(m.recovered)
    got = {"t_min": float(m.t_first_min_w1), "t_sep": float(m.t_sep),
           "t_w3": float(m.t_w3_zero)}
    paper = {"t_min": t_min, "t_sep": t_sep, "t_w3": t_w3}
    tol = {"t_min": TIME_TOL, "t_sep": TIME_TOL, "t_w3": 1.0 if t_w3 >= 50 else TIME_TOL}
    ev = None
    for q in got:
        if (alpha, q) in TABLE2_MISMATCHES:
            if ev is None:
                ev = ref.reference_events(ref.PAPER_INERTIA, OMEGA0_NP, T)
            want = {"t_min": ev.t_first_min_w1, "t_sep": ev.t_sep, "t_w3": ev.t_w3_zero}[q]
            ours = TABLE2_MISMATCHES[(alpha, q)]
            assert got[q] == pytest.approx(want, abs=1e-6)
            assert got[q] == pytest.approx(ours, abs=0.001)
            assert abs(got[q] - paper[q]) > tol[q], f"{alpha} {q}: now matches the paper"
        else:
            assert got[q] == pytest.approx(paper[q], abs=tol[q]), (alpha, q)


@pytest.mark.parametrize("row", TABLE2, ids=[f"{r[0]:g}deg" for r in TABLE2])
def test_table2_dE_max_inf(row):
    alpha, printed, *_, dE_paper, dE_unit = row
    m = metrics(_row_torque(alpha, printed))
    got, spread = float(m.dE_max_final), float(m.dE_max_final_spread)
    longrun = LONG_RUN_DE[alpha]
    # The 200 s estimate against the long run: within its own spread indicator, and within
    # 0.05 % wherever the recovery is over well before t_end (events.py docstring).
    assert abs(got - longrun) <= max(spread, 1e-3 * longrun), (got, longrun, spread)
    if alpha < 70:
        assert abs(got / longrun - 1) < 5e-4, (got, longrun)
    if (alpha, "dE") in TABLE2_MISMATCHES:
        assert abs(longrun - dE_paper) > dE_unit, f"{alpha}: now matches the paper"
    else:
        assert got == pytest.approx(dE_paper, abs=dE_unit)
        assert longrun == pytest.approx(dE_paper, abs=dE_unit)


@pytest.mark.parametrize("row", TABLE2, ids=[f"{r[0]:g}deg" for r in TABLE2])
def test_table2_motion_class(row):
    # 001 sec. 4: -alpha >= 65 deg is the slow zone at |T| = 16 N m.
    alpha, printed = row[0], row[1]
    m = metrics(_row_torque(alpha, printed))
    assert motion_name(m) == ("slow_recovery" if alpha >= 65 else "fast_recovery")


def test_table2_printed_torques_round():
    # Printed (T1, T2) are 16 (cos, sin) alpha rounded or truncated to 2 decimals (rows 50
    # and 70 truncate: -12.25 for -12.257, -15.03 for -15.035), except two slips: row 55
    # prints T2 = -13.01 (16 sin 55 = 13.106, digits swapped) and row 31.08 prints
    # T1 = 13.71 (16 cos 31.08 = 13.703).
    def two_decimals(x):
        a = abs(x)
        return {round(a, 2), math.floor(a * 100 + 1e-9) / 100}

    for alpha, printed, *_ in TABLE2:
        exact = polar16(alpha)[:2]
        ok = [abs(p) in two_decimals(x) for p, x in zip(printed, exact, strict=True)]
        if alpha == 31.08:
            assert ok == [False, True]
        elif alpha == 55.0:
            assert ok == [True, False]
        else:
            assert all(ok), alpha


# -- motion classes (001 sec. 3) ------------------------------------------------------------


@pytest.mark.parametrize(
    "T, name",
    [
        ((10.0, 10.0, 0.0), "no_recovery"),  # first quadrant: divergent about z
        (T_GREEN, "fast_recovery"),
        ((0.995 * T1_STAR, 0.0, 0.0), "no_recovery"),  # periodic below T1*
        ((1.005 * T1_STAR, 0.0, 0.0), "fast_recovery"),
    ],
)
def test_motion_classes(T, name):
    m = metrics(T)
    assert bool(m.ok)
    assert motion_name(m) == name
    assert bool(m.recovered) == (name != "no_recovery")


# -- dE_max(inf) and t_s estimators vs long runs -------------------------------------------

#: reference.long_run_asymptotes: (10, -10) to 3000 s, T* column to 1500 s.
LONG_RUN_GREEN = (4.875322, 31.365739)  # dE_max(inf) [N m], t_s [s]
LONG_RUN_T_STAR = (54.831136, 49.140199)


def test_dE_max_inf_estimator_green():
    m = metrics(T_GREEN)
    dE_inf, t_s = LONG_RUN_GREEN
    assert float(m.dE_max_final) == pytest.approx(dE_inf, rel=2e-3)
    # events.py docstring: "below 0.05 % for dE_max(inf), below 0.001 s for t_s".
    assert abs(float(m.dE_max_final) / dE_inf - 1) < 5e-4
    assert abs(float(m.t_s) - t_s) < 0.001
    assert abs(float(m.dE_max_final) - dE_inf) <= float(m.dE_max_final_spread)
    # The raw end value is the biased estimate the corrected one improves on.
    assert abs(float(m.dE_max_end) - dE_inf) > abs(float(m.dE_max_final) - dE_inf)


def test_t_s_estimator_T_star():
    m = metrics(T_STAR_COLUMN)
    dE_inf, t_s = LONG_RUN_T_STAR
    assert abs(float(m.t_s) - t_s) < 0.001
    assert float(m.dE_max_final) == pytest.approx(dE_inf, rel=1e-6)


@pytest.mark.slow
def test_long_run_values():
    # Regenerates LONG_RUN_GREEN / LONG_RUN_T_STAR (~3 min of scipy).
    got = ref.long_run_asymptotes(ref.PAPER_INERTIA, OMEGA0_NP, T_GREEN, t_end=3000.0)
    np.testing.assert_allclose(got, LONG_RUN_GREEN, rtol=2e-6)
    got = ref.long_run_asymptotes(ref.PAPER_INERTIA, OMEGA0_NP, T_STAR_COLUMN, t_end=1500.0)
    np.testing.assert_allclose(got, LONG_RUN_T_STAR, rtol=2e-6)


@pytest.mark.slow
@pytest.mark.parametrize("row", TABLE2, ids=[f"{r[0]:g}deg" for r in TABLE2])
def test_table2_long_run_values(row):
    # Regenerates LONG_RUN_DE (~40 s per row).
    alpha, printed = row[0], row[1]
    got, _ = ref.long_run_asymptotes(ref.PAPER_INERTIA, OMEGA0_NP,
                                     _row_torque(alpha, printed), t_end=1500.0)
    assert got == pytest.approx(LONG_RUN_DE[alpha], abs=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("row", TABLE2, ids=[f"{r[0]:g}deg" for r in TABLE2])
def test_table2_against_scipy(row):
    alpha, printed = row[0], row[1]
    for T in {_row_torque(alpha, printed), polar16(alpha), (*printed, 0.0)}:
        ev = ref.reference_events(ref.PAPER_INERTIA, OMEGA0_NP, T)
        m = metrics(T)
        got = (m.t_first_min_w1, m.t_second_min_w1, m.t_sep, m.t_w3_zero, m.t_w2_zero)
        want = (ev.t_first_min_w1, ev.t_second_min_w1, ev.t_sep, ev.t_w3_zero, ev.t_w2_zero)
        np.testing.assert_allclose(np.array(got, float), want, atol=1e-6, rtol=0)
