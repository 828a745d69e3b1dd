"""Closed forms of paper 000 (torque on the minor axis x) against the paper's printed numbers.

References: 000 Table 1 (all nine rows), eq. (24), the text below Fig. 5 (22.38 N m at
45 deg), eq. (28b) (u_sep = 10.93 deg), the text after Table 1 (u_max = 96.11 deg), the text
before eq. (39) (nu_u0 = 70.68 deg). Where the printed value cannot be reproduced the test
pins the value derived from the equations, checks it independently (brute force in numpy,
scipy solve_ivp on the Euler equations) and documents the paper's number.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, minimize_scalar

from flatspin_jax.analytic import minor_axis as ma
from flatspin_jax.analytic.published import (
    CRAFT_000,
    EQ24_000,
    TABLE1_000,
    TABLE1_000_COLUMNS,
    TABLE1_000_LEVELS,
    TEXT_000,
)
from flatspin_jax.physics.body import Spacecraft, energy, h_squared, nutation_angle_x
from flatspin_jax.physics.states import nutated_state, nutation_case
from flatspin_jax.physics.units import PAPER_INERTIA, PAPER_SPIN_RPM

H0 = 400.0 * 5 * 2 * math.pi / 60  # C * 5 rpm = 209.44 N m s (000 eq. 24)
OMEGA0 = H0 / 400.0  # 5 rpm [rad/s]
DEG = math.pi / 180

critical_torque = jax.jit(ma.critical_torque)
grad_T1_star = jax.jit(jax.grad(lambda c, w: ma.critical_torque(c, w)[0], argnums=(0, 1)))
grad_u_star = jax.jit(jax.grad(lambda c, w: ma.critical_torque(c, w)[1], argnums=(0, 1)))


def tol(printed: str, units: float = 0.5) -> float:
    """Half a unit (or `units` units) of the last printed digit of `printed`."""
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return units * 10.0**-decimals


def assert_printed(value, printed: str, units: float = 0.5):
    assert abs(float(value) - float(printed)) <= tol(printed, units) * (1 + 1e-9), (
        f"{float(value)!r} does not round to the printed {printed}"
    )


def state(craft, row):
    if row == "flat":
        return jnp.array([0.0, 0.0, OMEGA0])
    nu = {"1": 20.0, "2": 60.0}[row[0]]
    return nutation_case(craft, H0, nu, row[1])


# 000 Table 1: (w10, w20, w30) [rad/s], u0 [deg], Omega_c^2(t1*) [rad^2/s^2], T1* [N m],
# u(w1 = 0) = u* [deg], exactly as printed (analytic.published).
TABLE1 = TABLE1_000

# Entries the equations do not reproduce, with the value they do give (to the printed
# digits plus one). Rows C/D of the table are consistent with eqs. (17), (26) evaluated at a
# slightly too large T1 (14.13 N m, the text's value, for 1C/1D; 3.701 N m for 2C/2D), as a
# simulation-based threshold search would give; see test_table1_cd_rows_follow_from_their_T1
# and test_cd_critical_torque_by_simulation. The exact supremum of eq. (25) is below.
DERIVED = {
    ("1C", "w10"): 0.206785,  # eq. (32) with the table's own H0, E0; printed 0.2070
    ("1D", "w10"): -0.206785,
    ("1C", "Oc2"): 0.053765,
    ("1D", "Oc2"): 0.053765,
    ("1C", "u*"): 20.513,
    ("1D", "u*"): 20.513,
    ("2C", "Oc2"): 0.035102,
    ("2D", "Oc2"): 0.035102,
    ("2C", "T1*"): 3.6924,
    ("2D", "T1*"): 3.6924,
    ("2C", "u*"): 6.3527,
    ("2D", "u*"): 6.3527,
}
# 2A: Omega_c^2 at the exact T1* = 15.8284 is 0.0511949, at the printed T1* = 15.83 it is
# 0.0511989; the table rounded the latter, so allow one unit.
ONE_UNIT = {("2A", "Oc2")}

COLUMNS = TABLE1_000_COLUMNS


@pytest.fixture(scope="module")
def table_results(paper_craft):
    out = {}
    for row in TABLE1:
        w = state(paper_craft, row)
        T1s, us = critical_torque(paper_craft, w)
        out[row] = {
            "w10": w[0],
            "w20": w[1],
            "w30": w[2],
            "u0": ma.u0(paper_craft, w) / DEG,
            "Oc2": ma.Omega_c2(paper_craft, w, T1s),
            "T1*": T1s,
            "u*": us / DEG,
        }
    return out


@pytest.mark.parametrize("row", list(TABLE1))
def test_table1_row(table_results, row):
    got = table_results[row]
    for col, printed in zip(COLUMNS, TABLE1[row], strict=True):
        if (row, col) in DERIVED:
            ref = DERIVED[(row, col)]
            assert abs(float(got[col]) - ref) <= 0.5 * 10.0 ** -(len(repr(ref).split(".")[1]))
            assert abs(float(got[col]) - float(printed)) > tol(printed)  # still a deviation
        else:
            assert_printed(got[col], printed, 1.0 if (row, col) in ONE_UNIT else 0.5)


def _t1_brute(craft, w, n=400_001):
    """sup of eq. (25) (minus sign) over the first revolution, numpy + scipy refine."""
    A, B, C = (float(x) for x in craft.inertia)
    k1, k2, k3 = (C - B) / A, (C - A) / B, (B - A) / C
    k = math.sqrt(k2 * k3)
    w1, w2, w3 = (float(x) for x in w)
    K = 0.5 * k1 * (k3 * w2**2 + k2 * w3**2)
    u0 = math.atan2(math.sqrt(k2 / k3) * w3, w2)

    def t1(d):
        return -k * w1**2 / (2 * d) + (K / k) * np.sin(2 * u0 - d) * np.sinc(d / np.pi)

    d = np.linspace(math.pi / n, math.pi, n)
    j = int(np.argmax(t1(d)))
    lo, hi = d[max(j - 1, 0)] if j else 0.0, d[min(j + 1, n - 1)]
    if w1 == 0 and j == 0:
        best = 0.0
    else:
        best = minimize_scalar(
            lambda x: -t1(x),
            bounds=(max(lo, 1e-14), hi),
            method="bounded",
            options={"xatol": 1e-13},
        ).x
    if w1 == 0 and (K / k) * math.sin(2 * u0) >= t1(max(best, 1e-300)):
        best = 0.0
    T = A * ((K / k) * math.sin(2 * u0) if best == 0.0 else t1(best))
    return T, u0 - best


@pytest.mark.parametrize("row", list(TABLE1))
def test_critical_torque_matches_brute_force(paper_craft, table_results, row):
    T_ref, u_ref = _t1_brute(paper_craft, state(paper_craft, row))
    assert float(table_results[row]["T1*"]) == pytest.approx(T_ref, rel=1e-10)
    assert float(table_results[row]["u*"]) * DEG == pytest.approx(u_ref, abs=1e-6)


@pytest.mark.parametrize("row", [r for r in TABLE1 if r != "2A"])
def test_tangency_conditions(paper_craft, table_results, row):
    # Interior maximum: eqs. (25), (26), (27) agree at u*, and omega1^2 has a double root.
    w = state(paper_craft, row)
    T1s = table_results[row]["T1*"]
    us = table_results[row]["u*"] * DEG
    assert float(ma.zero_rate_torque(paper_craft, w, us)) == pytest.approx(float(T1s), rel=1e-12)
    assert float(ma.tangent_torque(paper_craft, w, us)) == pytest.approx(float(T1s), rel=1e-10)
    assert abs(float(ma.tangency_residual(paper_craft, w, us))) < 1e-12
    w1sq = float(ma.omega1_squared(paper_craft, w, T1s, us))
    slope = float(jax.grad(ma.omega1_squared, argnums=3)(paper_craft, w, T1s, us))
    assert abs(w1sq) < 1e-14 and abs(slope) < 1e-12


@pytest.mark.parametrize("row", ["flat", "1A", "1C", "2A", "2B"])
def test_critical_torque_separates_recovery(paper_craft, table_results, row):
    # Just above T1* omega1^2 > 0 on the whole first revolution below u0; just below it
    # dips negative (for 2A right at u0, where eq. 15a gives u'' of the wrong sign).
    w = state(paper_craft, row)
    T1s = float(table_results[row]["T1*"])
    uu0 = float(ma.u0(paper_craft, w))
    u = uu0 - jnp.linspace(1e-7, math.pi, 200_001)
    above = ma.omega1_squared(paper_craft, w, T1s * (1 + 1e-6), u)
    below = ma.omega1_squared(paper_craft, w, T1s * (1 - 1e-6), u)
    assert float(jnp.min(above)) > 0
    assert float(jnp.min(below)) < 0


def test_eq24_flat_spin(paper_craft, table_results):
    w = state(paper_craft, "flat")
    assert_printed(jnp.sqrt(h_squared(paper_craft, w)), EQ24_000["H0"])
    assert_printed(energy(paper_craft, w), EQ24_000["E0"])
    assert_printed(ma.delta_E(paper_craft, w), EQ24_000["dE"])
    assert_printed(table_results["flat"]["Oc2"], EQ24_000["Oc2"])
    # the craft of eq. (23), as the whole package uses it (physics.units)
    assert PAPER_INERTIA == tuple(float(CRAFT_000[k]) for k in "ABC")
    assert PAPER_SPIN_RPM == float(CRAFT_000["omega30_rpm"])


def test_energies_of_table1(paper_craft):
    for row, (E0, dE) in (("1A", TABLE1_000_LEVELS[20.0]), ("2A", TABLE1_000_LEVELS[60.0])):
        for case in "ABCD":
            w = state(paper_craft, row[0] + case)
            assert_printed(energy(paper_craft, w), E0)
            assert_printed(ma.delta_E(paper_craft, w), dE)


def test_table1_cd_rows_follow_from_their_T1(paper_craft):
    # The table's Omega_c^2 and u(w1 = 0) in rows C/D are eq. (17) and eq. (26) evaluated at
    # the torque the paper found, not at the supremum of eq. (25).
    col = {c: i for i, c in enumerate(COLUMNS)}
    row_2c, row_1c = TABLE1["2C"], TABLE1["1C"]
    T_2c = float(row_2c[col["T1*"]])  # 3.701
    w2c = state(paper_craft, "2C")
    assert_printed(ma.Omega_c2(paper_craft, w2c, T_2c), row_2c[col["Oc2"]])
    u_2c = 0.5 * math.asin(T_2c / float(ma.sufficient_torque(paper_craft, w2c)))
    # 3.701 +- 0.0005 moves u by 0.0009 deg
    assert_printed(u_2c / DEG, row_2c[col["u*"]], units=1.0)
    T_1c = float(TEXT_000["T1_1C_text"])  # the text's 14.13
    w1c = state(paper_craft, "1C")
    u_1c = 0.5 * math.asin(T_1c / float(ma.sufficient_torque(paper_craft, w1c)))
    assert_printed(u_1c / DEG, row_1c[col["u*"]])
    # Omega_c^2 = 0.05385 needs also the table's rounded w10 = 0.2070 (one unit off).
    w_printed = jnp.array([float(row_1c[col[c]]) for c in ("w10", "w20", "w30")])
    assert_printed(ma.Omega_c2(paper_craft, w_printed, T_1c), row_1c[col["Oc2"]], units=1.0)


def _euler_rhs(craft, T1):
    """000 eq. (1) with T = (T1, 0, 0), its (1c) slip corrected (C w3' + (B - A) w1 w2 = 0)."""
    A, B, C = (float(x) for x in craft.inertia)

    def rhs(t, w):
        return [
            (T1 - (C - B) * w[1] * w[2]) / A,
            (C - A) * w[0] * w[2] / B,
            -(B - A) * w[0] * w[1] / C,
        ]

    return rhs


def _outcome(craft, w0, T1, t_end=500.0):
    """scipy reference on the Euler equations: 'stall' if w1 returns to 0 from above
    (no recovery), 'recovered' if dE_sep = H^2/2B - E turns negative."""
    A, B, C = (float(x) for x in craft.inertia)
    k1, k3 = (C - B) / A, (B - A) / C
    rhs = _euler_rhs(craft, T1)

    def stall(t, w):
        return w[0]

    def sep(t, w):
        return k1 * w[2] ** 2 - k3 * w[0] ** 2

    stall.terminal = sep.terminal = True
    stall.direction = sep.direction = -1
    sol = solve_ivp(
        rhs,
        (0, t_end),
        np.asarray(w0),
        method="DOP853",
        rtol=1e-11,
        atol=1e-13,
        events=(stall, sep),
    )
    if sol.t_events[0].size:
        return "stall"
    return "recovered" if sol.t_events[1].size else "undecided"


@pytest.mark.parametrize("row", ["flat", "1C", "1D", "2C", "2D"])
def test_cd_critical_torque_by_simulation(paper_craft, table_results, row):
    # Independent check of the derived T1* (and so of the minus sign in eq. 25): the Euler
    # equations stall 0.1 % below it and recover 0.1 % above it. For 2C/2D the recovery
    # at 3.695 N m shows the printed 3.701 N m is not the minimum.
    w = state(paper_craft, row)
    T1s = float(table_results[row]["T1*"])
    assert _outcome(paper_craft, w, T1s * (1 - 1e-3)) == "stall"
    assert _outcome(paper_craft, w, T1s * (1 + 1e-3)) == "recovered"
    if row in ("2C", "2D"):
        assert _outcome(paper_craft, w, 3.695) == "recovered"


def test_eq25_printed_sign_is_wrong(paper_craft):
    # With +k w10^2 (as printed) t1(u) -> +inf as u -> u0, so no finite critical torque.
    w = state(paper_craft, "1C")
    c = paper_craft
    k, K, uu0 = c.k_x, ma.K0(c, w), ma.u0(c, w)
    d = jnp.array([1e-2, 1e-4, 1e-6])
    printed = k * w[0] ** 2 / (2 * d) + (K / k) * (jnp.cos(2 * (uu0 - d)) - jnp.cos(2 * uu0)) / (
        2 * d
    )
    T_printed = c.A * printed
    assert bool(jnp.all(jnp.diff(T_printed) > 0)) and float(T_printed[-1]) > 1e5


def test_minus_z_flat_spin(paper_craft, table_results):
    w = jnp.array([0.0, 0.0, -OMEGA0])
    T1s, us = critical_torque(paper_craft, w)
    assert float(ma.u0(paper_craft, w)) == pytest.approx(-math.pi / 2)
    assert float(T1s) == pytest.approx(float(table_results["flat"]["T1*"]), rel=1e-12)
    assert float(us) == pytest.approx(float(table_results["flat"]["u*"]) * DEG - math.pi)
    assert float(ma.u_sep(paper_craft, -OMEGA0, T1s)) == pytest.approx(
        float(ma.u_sep(paper_craft, OMEGA0, T1s)) - math.pi
    )


def test_u0_branch(paper_craft):
    assert float(ma.u0(paper_craft, jnp.array([0.0, 0.0, OMEGA0]))) / DEG == pytest.approx(90)
    assert float(ma.u0(paper_craft, state(paper_craft, "1B"))) / DEG == pytest.approx(
        106.55, abs=5e-3
    )
    # eq. (13): the state is (a cos u0, b sin u0) on the ellipse of eq. (12).
    for row in ("1A", "1B", "2B", "1C"):
        w = state(paper_craft, row)
        a, b = ma.ellipse_axes(paper_craft, ma.delta_E(paper_craft, w))
        uu0 = ma.u0(paper_craft, w)
        np.testing.assert_allclose([a * jnp.cos(uu0), b * jnp.sin(uu0)], w[1:], atol=1e-14)


def test_ellipse_and_pendulum_constants(paper_craft):
    c = paper_craft
    w = jnp.array([0.0, 0.0, OMEGA0])
    dE = ma.delta_E(c, w)
    a, b = ma.ellipse_axes(c, dE)
    assert float(a) == pytest.approx(OMEGA0 * math.sqrt(float(c.k2 / c.k3)))  # eq. (12c)
    assert float(b) == pytest.approx(OMEGA0)  # eq. (12d)
    ahy, bhz = ma.momentum_ellipse_axes(c, dE)
    assert float(ahy) == pytest.approx(float(c.B * a)) and float(bhz) == pytest.approx(
        float(c.C * b)
    )
    w = state(c, "1A")
    K = ma.K0(c, w)
    assert float(K) == pytest.approx(float((c.C - c.B) / (c.B * c.C) * ma.delta_E(c, w)))
    assert float(K / c.k_x) == pytest.approx(float(ma.delta_E(c, w) / c.I_ref))


def test_second_integral_forms(paper_craft):
    # eq. (17) = eq. (16a) at t = 0, and eq. (18) = eq. (19).
    c = paper_craft
    T1 = 12.3
    u = jnp.linspace(-3.0, 2.0, 7)
    for row in ("1A", "1D", "2B"):
        w = state(c, row)
        uu0, K, k = ma.u0(c, w), ma.K0(c, w), c.k_x
        Oc2 = ma.Omega_c2(c, w, T1)
        assert float(Oc2) == pytest.approx(
            float((k * w[0]) ** 2 + K * jnp.cos(2 * uu0) + 2 * k * T1 / c.A * uu0)
        )
        eq18 = Oc2 / k**2 - K / k**2 * jnp.cos(2 * u) - T1 / c.A / k * 2 * u
        np.testing.assert_allclose(ma.omega1_squared(c, w, T1, u), eq18, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(ma.D_u(c, w, T1, u), k**2 * eq18, rtol=1e-12, atol=1e-15)


def test_closed_forms_along_euler_solution(paper_craft):
    # The first integrals hold on the Euler equations: omega1^2 = eq. (19) at the u read off
    # the ellipse, and u' = -k w1 (eq. 14a). Case 1B, T1 = 13 N m, 30 s.
    c = paper_craft
    w0 = np.asarray(state(c, "1B"))
    T1 = 13.0
    rhs = _euler_rhs(c, T1)

    sol = solve_ivp(
        rhs, (0, 30), w0, method="DOP853", rtol=1e-12, atol=1e-14, t_eval=np.linspace(0, 30, 61)
    )
    a, b = ma.ellipse_axes(c, ma.delta_E(c, w0))
    w1, w2, w3 = sol.y
    np.testing.assert_allclose(w2**2 / a**2 + w3**2 / b**2, 1.0, atol=1e-9)  # eq. (11)
    u = np.unwrap(np.arctan2(w3 / float(b), w2 / float(a)))
    np.testing.assert_allclose(ma.omega1_squared(c, w0, T1, u), w1**2, atol=1e-9)
    # d/dt atan2(w3/b, w2/a) from the Euler rates (the radius is 1 on the ellipse).
    _, dw2, dw3 = np.array([rhs(0, y) for y in sol.y.T]).T
    u_dot = (w2 * dw3 - w3 * dw2) / float(a * b)
    np.testing.assert_allclose(u_dot, -float(c.k_x) * w1, atol=1e-9)


def test_max_critical_torque_at_45deg(paper_craft):
    # Text below Fig. 5: the largest critical torque is 22.38 N m at u* = 45 deg; it is the
    # sufficient torque of eq. (22).
    w = jnp.array([0.0, 0.0, OMEGA0])
    assert_printed(ma.sufficient_torque(paper_craft, w), TEXT_000["T1_max"])
    u_max = float(TEXT_000["u_T1_max"]) * DEG
    assert_printed(ma.tangent_torque(paper_craft, w, u_max), TEXT_000["T1_max"])
    u = jnp.linspace(0.0, math.pi / 2, 9001)
    j = int(jnp.argmax(ma.tangent_torque(paper_craft, w, u)))
    assert float(u[j]) == pytest.approx(u_max, abs=0.01 * DEG)


def test_u_sep(paper_craft, table_results):
    # eq. (28b) at the critical torque of the flat spin: 10.93 deg.
    u = ma.u_sep(paper_craft, OMEGA0, table_results["flat"]["T1*"])
    assert_printed(u / DEG, TEXT_000["u_sep"])
    assert_printed(ma.u_sep(paper_craft, OMEGA0, float(TEXT_000["T1_star"])) / DEG,
                   TEXT_000["u_sep"])
    # eq. (28a): dE_sep = 0 there, on the exact omega1^2(u) and w3 = b sin u.
    c = paper_craft
    w = jnp.array([0.0, 0.0, OMEGA0])
    T1 = table_results["flat"]["T1*"]
    w1sq = ma.omega1_squared(c, w, T1, u)
    lhs = c.A * (c.A - c.B) * w1sq + c.C * (c.C - c.B) * (OMEGA0 * jnp.sin(u)) ** 2
    assert abs(float(lhs)) < 1e-10


def test_u_max_case_1D(paper_craft, table_results):
    # Text after Table 1: in case 1D u first rises to u_max where omega1^2(u) = 0 with a
    # non-zero slope. From the exact initial state (eq. 32) u_max = 96.098 deg; the printed
    # 96.11 deg follows from the table's rounded inputs w10 = -0.2070, w30 = 0.5133.
    c = paper_craft
    w = state(c, "1D")
    T1s = float(table_results["1D"]["T1*"])
    f = jax.jit(lambda u, w, T: ma.omega1_squared(c, w, T, u))
    u0 = math.pi / 2
    u_max = brentq(lambda u: float(f(u, w, T1s)), u0 + 1e-9, u0 + 1.0, xtol=1e-14)
    assert u_max / DEG == pytest.approx(96.098, abs=5e-4)
    slope = float(jax.grad(ma.omega1_squared, argnums=3)(c, w, T1s, u_max))
    assert slope < -1e-3
    row = dict(zip(COLUMNS, TABLE1["1D"], strict=True))
    w_printed = jnp.array([float(row[c]) for c in ("w10", "w20", "w30")])
    T_p = float(row["T1*"])
    u_max_p = brentq(lambda u: float(f(u, w_printed, T_p)), u0 + 1e-9, u0 + 1.0, xtol=1e-14)
    assert_printed(u_max_p / DEG, TEXT_000["u_max_1D"])


def test_nutation_at_u_zero(paper_craft):
    # Text before eq. (39): nu_u0 = 70.68 deg "from eqs. (12b), (35), (39)", i.e.
    # tan nu = B b / (A w1(u=0)). At u = 0 eq. (13) puts the rate at (w2, w3) = (a, 0), so
    # h_yz = B a and the nutation is 77.89 deg; the paper took the other semi-axis.
    c = paper_craft
    T1 = float(TEXT_000["T1_star"])
    w1 = jnp.sqrt(ma.omega1_squared_at_u0(c, OMEGA0, T1))
    a, b = ma.ellipse_axes(c, ma.delta_E(c, jnp.array([0.0, 0.0, OMEGA0])))
    assert_printed(jnp.arctan2(c.B * b, c.A * w1) / DEG, TEXT_000["nu_u0"])
    nu = nutation_angle_x(c, jnp.stack([w1, a, 0.0 * a]))
    assert float(nu) / DEG == pytest.approx(77.886, abs=5e-4)
    # eq. (35) is eq. (19) at u = 0.
    w = jnp.array([0.0, 0.0, OMEGA0])
    assert float(w1**2) == pytest.approx(float(ma.omega1_squared(c, w, T1, 0.0)), rel=1e-12)


def test_D_u_forms_and_u_approx(paper_craft):
    c = paper_craft
    T1 = 16.5
    w = jnp.array([0.0, 0.0, OMEGA0])
    u = jnp.linspace(-20.0, 0.0, 41)
    # eq. (36a) is eq. (34) rewritten for the flat spin.
    np.testing.assert_allclose(ma.D_u_flat(c, OMEGA0, T1, u), ma.D_u(c, w, T1, u), atol=1e-15)
    # eq. (36b) is the mean of eq. (36a) over a period of sin^2 u.
    s = (jnp.arange(4096) + 0.5) * (math.pi / 4096)  # midpoints: exact for sin^2 and lines
    mean = jnp.mean(ma.D_u_flat(c, OMEGA0, T1, -5.0 + s))
    mid = ma.D_u_averaged(c, OMEGA0, T1, -5.0 + math.pi / 2)  # linear part at the centre
    assert float(mean) == pytest.approx(float(mid), rel=1e-12)
    # eq. (38) solves eq. (37a): u(t_u0) = 0 and du/dt = -sqrt(<D(u)>).
    t_u0 = float(TEXT_000["t_u0"])
    assert float(ma.u_approx(c, OMEGA0, T1, t_u0, t_u0)) == 0.0
    for t in (60.0, 100.0, 140.0):
        uu, du = jax.jvp(lambda t: ma.u_approx(c, OMEGA0, T1, t, t_u0), (t,), (1.0,))
        assert float(uu) < 0
        assert float(du) == pytest.approx(
            -math.sqrt(float(ma.D_u_averaged(c, OMEGA0, T1, uu))), rel=1e-12
        )


def test_averaged_nutation(paper_craft):
    c = paper_craft
    T1 = 16.5
    w = jnp.array([0.0, 0.0, OMEGA0])
    dE = ma.delta_E(c, w)
    a, b = ma.ellipse_axes(c, dE)
    # eq. (41): the revolution mean of h_yz^2 = B^2 a^2 cos^2 u + C^2 b^2 sin^2 u.
    s = jnp.linspace(0.0, 2 * math.pi, 4097)[:-1]
    hyz2 = (c.B * a * jnp.cos(s)) ** 2 + (c.C * b * jnp.sin(s)) ** 2
    assert float(jnp.mean(hyz2)) == pytest.approx(float(ma.mean_h_yz_squared(c, w)), rel=1e-12)
    # eq. (44) runs through the fast oscillation of the exact nutation (eq. 39) late on.
    for u_c in (-30.0, -200.0):
        u = u_c + s
        w1 = jnp.sqrt(ma.omega1_squared(c, w, T1, u))
        nu = nutation_angle_x(c, jnp.stack([w1, a * jnp.cos(u), b * jnp.sin(u)], axis=-1))
        nu_avg = ma.averaged_nutation(c, w, T1, u_c + math.pi)
        assert float(jnp.min(nu)) < float(nu_avg) < float(jnp.max(nu))
        assert float(nu_avg) == pytest.approx(float(jnp.mean(nu)), rel=0.02)
    assert float(ma.averaged_nutation(c, w, T1, -200.0)) < float(
        ma.averaged_nutation(c, w, T1, -30.0)
    )


def test_inor_curves(paper_craft):
    # Appendix A: (A/C, B/C) lies on the curve (A.1) of its own I_nor (A.2); inor_curve
    # inverts it.
    crafts = [paper_craft, Spacecraft(100.0, 250.0, 300.0), Spacecraft(500.0, 510.0, 900.0)]
    for c in crafts:
        x, y, s = c.A / c.C, c.B / c.C, ma.I_nor(c)
        assert abs(float(ma.inor_curve_residual(x, y, s))) < 1e-14
        assert float(ma.inor_curve(s, x)) == pytest.approx(float(y), rel=1e-13)
    assert float(ma.I_nor(paper_craft)) == pytest.approx(math.sqrt(1.5))
    x = jnp.linspace(0.01, 0.99, 99)
    for s in (0.5, 1.0, 2.0):  # alpha = 1 - x - s^2 changes sign for s = 0.5
        y = ma.inor_curve(s, x)
        assert bool(jnp.all((y > x) & (y < 1)))
        np.testing.assert_allclose(ma.inor_curve_residual(x, y, s), 0.0, atol=1e-14)


def _fd(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("row", ["flat", "1A", "1B", "1C", "1D", "2A", "2B", "2C"])
def test_critical_torque_gradients(paper_craft, row):
    c = paper_craft
    w = state(c, row)
    for which, grad_fn in ((0, grad_T1_star), (1, grad_u_star)):
        if which == 1 and row == "2A":
            continue  # u* = u0 there; covered by the T1* gradient and u0 itself
        g_craft, g_w = grad_fn(c, w)

        def value(cc, ww, which=which):
            return float(critical_torque(cc, ww)[which])

        for name in ("A", "B", "C"):
            base = float(getattr(c, name))

            def f(v, name=name):
                args = {n: float(getattr(c, n)) for n in ("A", "B", "C")}
                args[name] = v
                return value(Spacecraft(**args), w)

            fd = _fd(f, base, 1e-4 * base)
            assert float(getattr(g_craft, name)) == pytest.approx(fd, rel=1e-6, abs=1e-9)
        for i in range(3):
            e = jnp.zeros(3).at[i].set(1.0)
            fd = _fd(lambda s, e=e: value(c, w + s * e), 0.0, 1e-6)
            assert float(g_w[i]) == pytest.approx(fd, rel=1e-6, abs=1e-7)


def test_near_endpoint_continuity(paper_craft):
    # Case 2A with a tiny w10: the supremum moves off the endpoint u0 by ~|w10| and T1*
    # drops by O(|w10|) (a kink at w10 = 0).
    c = paper_craft
    w = state(c, "2A")
    T_end = float(critical_torque(c, w)[0])
    prev = T_end
    for w10 in (1e-12, 1e-9, 1e-6, 1e-3):
        ww = w.at[0].set(w10)
        T, u = critical_torque(c, ww)
        T_ref, u_ref = _t1_brute(c, ww)
        assert float(T) == pytest.approx(T_ref, rel=1e-9)
        assert float(T) < prev <= T_end
        assert T_end - float(T) < 100 * w10 * T_end
        prev = float(T)


def test_vmap_matches_loop(paper_craft):
    c = paper_craft
    rng = np.random.default_rng(0)
    ws = [state(c, r) for r in TABLE1] + [jnp.array([0.0, 0.0, -OMEGA0])]
    # Random nutated states at random phase, about +z or (sign flipped) -z.
    for _ in range(8):
        nu, phase = rng.uniform(1.0, 80.0) * DEG, rng.uniform(0.0, 2 * math.pi)
        sign = 1.0 if rng.uniform() < 0.5 else -1.0
        ws.append(sign * nutated_state(c, H0, nu, phase))
    W = jnp.stack(ws)
    Tv, uv = jax.vmap(critical_torque, in_axes=(None, 0))(c, W)
    for i, w in enumerate(ws):
        T, u = critical_torque(c, w)
        assert float(Tv[i]) == pytest.approx(float(T), rel=1e-13)
        assert float(uv[i]) == pytest.approx(float(u), rel=1e-13, abs=1e-15)
        T_ref, _ = _t1_brute(c, w)
        assert float(T) == pytest.approx(T_ref, rel=1e-9)
    # Batched spacecraft.
    crafts = Spacecraft(
        jnp.array([200.0, 150.0]), jnp.array([300.0, 320.0]), jnp.array([400.0, 420.0])
    )
    Tc, _ = jax.vmap(critical_torque, in_axes=(0, None))(crafts, ws[0])
    assert float(Tc[0]) == pytest.approx(float(critical_torque(c, ws[0])[0]), rel=1e-13)
    assert float(Tc[1]) == pytest.approx(
        float(critical_torque(Spacecraft(150.0, 320.0, 420.0), ws[0])[0]), rel=1e-13
    )
