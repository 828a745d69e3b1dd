"""Thruster sets and craft files (flatspin_jax/physics/thrusters.py): torques r x F d by
hand, the craft-file round trip and its validation, the example craft, and the
energy-rate identities of ``energy_rates`` against central differences of an independent
scipy DOP853 solution (tests/reference.py)."""

from __future__ import annotations

import copy
import json
import math
import pathlib

import jax.numpy as jnp
import numpy as np
import pytest
from reference import ATOL, RTOL, dE_max, dE_sep, euler_rhs
from scipy.integrate import solve_ivp

from flatspin_jax.analytic.minor_axis import critical_torque
from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.physics.thrusters import (
    CraftFile,
    ThrusterSet,
    craft_from_dict,
    craft_to_dict,
    energy_rates,
    load_craft,
    paper_rcs_craft,
    save_craft,
)
from flatspin_jax.physics.units import G0

SMALL_SAT = (pathlib.Path(__file__).resolve().parents[1] / "experiments" / "crafts"
             / "small_sat.json")


def _one(**kw):
    args = dict(ids=["a"], positions=[[1.0, 2.0, 3.0]], directions=[[0.0, 0.0, 2.0]],
                thrust_n=[2.0], isp_s=[200.0], min_on_s=[0.1])
    args.update(kw)
    return ThrusterSet(**args)


def test_torque_mass_flow_by_hand():
    t = _one()
    # d = (0, 0, 2) normalised to (0, 0, 1); r x F d = (1, 2, 3) x (0, 0, 2) = (4, -2, 0).
    np.testing.assert_allclose(t.directions, [[0.0, 0.0, 1.0]], rtol=0, atol=0)
    np.testing.assert_allclose(t.torques(), [[4.0, -2.0, 0.0]], rtol=1e-15)
    np.testing.assert_allclose(t.mass_flow(), [2.0 / (200.0 * G0)], rtol=1e-15)
    assert t.n == 1 and t.index("a") == 0
    with pytest.raises(ValueError, match="no thruster with id 'zz'"):
        t.index("zz")


def test_paper_rcs_layout():
    c = paper_rcs_craft()
    t = c.thrusters
    assert t.n == 12 and len(set(t.ids)) == 12
    T = np.asarray(t.torques())
    # Each couple: two 10 N thrusters on 0.8 m arms, 8 N m each about its own axis only,
    # and no net force (the pair's forces cancel).
    for k, axis in enumerate("XYZ"):
        for sign, s in ((1, "+"), (-1, "-")):
            for end in "ab":
                want = np.zeros(3)
                want[k] = sign * 8.0
                np.testing.assert_allclose(T[t.index(f"{axis}{s}{end}")], want, atol=1e-15)
            ia, ib = t.index(f"{axis}{s}a"), t.index(f"{axis}{s}b")
            np.testing.assert_allclose(t.directions[ia] + t.directions[ib], 0.0, atol=0)
    # One x couple (16 N m) is below the critical minor-axis torque of the 5 rpm flat spin
    # (000 eqs. 26-27, 16.22 N m): a constant x couple alone does not recover.
    t1_star = float(critical_torque(c.spacecraft(), jnp.asarray(c.omega0))[0])
    assert 16.0 < t1_star < 16.3
    assert c.inertia == (200.0, 300.0, 400.0)
    np.testing.assert_allclose(c.omega0, (0.0, 0.0, 5 * 2 * math.pi / 60), rtol=1e-15)


def test_round_trip(tmp_path):
    c = paper_rcs_craft()
    d = craft_to_dict(c)
    assert list(d) == ["name", "inertia", "omega0", "thrusters"]
    assert list(d["thrusters"][0]) == ["id", "position", "direction", "thrust_n", "isp_s",
                                       "min_on_s"]
    assert craft_to_dict(craft_from_dict(d)) == d
    path = tmp_path / "craft.json"
    save_craft(c, path)
    back = load_craft(path)
    assert isinstance(back, CraftFile) and craft_to_dict(back) == d
    assert isinstance(back.spacecraft(), Spacecraft)


def test_small_sat_file():
    c = load_craft(SMALL_SAT)
    assert c.thrusters.n == 8 and c.inertia == (12.0, 15.0, 20.0)
    T = np.asarray(c.thrusters.torques())
    # Couples about +-x and +-y only, 1 N on 0.07 m arms: the largest constant torque is
    # 0.14 sqrt(2) N m, below the least fast-recovery torque 0.241 N m (module docstring).
    assert np.all(T[:, 2] == 0.0)
    np.testing.assert_allclose(np.abs(T).max(axis=0)[:2], [0.07, 0.07], rtol=1e-15)
    assert float(np.linalg.norm([0.14, 0.14])) < 0.241


def _paper_dict():
    return craft_to_dict(paper_rcs_craft())


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(colour="red"), r"<dict>: unknown key\(s\) \['colour'\]"),
    (lambda d: d["thrusters"][3].update(thrust="10"),
     r"thrusters\[3\]: unknown key\(s\) \['thrust'\]"),
    (lambda d: d.pop("omega0"), r"missing key\(s\) \['omega0'\]"),
    (lambda d: d["thrusters"][2].update(thrust_n="10"),
     r"thrusters\[2\] \('X-a'\)\.thrust_n must be a number, got '10'"),
    (lambda d: d["thrusters"][2].update(thrust_n=-1.0),
     r"thruster 'X-a': thrust_n must be finite and > 0, got -1.0"),
    (lambda d: d["thrusters"][0].update(isp_s=0.0), r"thruster 'X\+a': isp_s must be"),
    (lambda d: d["thrusters"][0].update(min_on_s=-0.1), r"thruster 'X\+a': min_on_s must"),
    (lambda d: d["thrusters"][5].update(direction=[0.0, 0.0, 0.0]),
     r"thruster 'Y\+b': direction must be a finite nonzero vector"),
    (lambda d: d["thrusters"][5].update(position=[0.0, 1.0]),
     r"thrusters\[5\] \('Y\+b'\)\.position must be a list of 3 numbers"),
    (lambda d: d["thrusters"][1].update(id="X+a"), r"thruster id 'X\+a' appears more than once"),
    (lambda d: d.update(inertia=[300.0, 200.0, 400.0]), r"inertia: principal inertias must be"),
    (lambda d: d.update(thrusters=[]), r"thrusters must be a non-empty list"),
    (lambda d: d.update(omega0=[0.0, True, 0.5]), r"omega0\[1\] must be a number"),
])
def test_validation_names_the_field(edit, message):
    d = copy.deepcopy(_paper_dict())
    edit(d)
    with pytest.raises(ValueError, match=message):
        craft_from_dict(d)


def test_load_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"bad\.json: not valid JSON"):
        load_craft(bad)
    d = _paper_dict()
    d["thrusters"][0]["thrust_n"] = float("inf")
    p = tmp_path / "inf.json"
    p.write_text(json.dumps(d))
    with pytest.raises(ValueError,
                       match=r"inf\.json: thrusters\[0\] \('X\+a'\)\.thrust_n must be finite"):
        load_craft(p)
    with pytest.raises(ValueError, match=r"missing\.json: cannot read"):
        load_craft(tmp_path / "missing.json")


def test_non_unit_direction_is_normalised_and_shapes_checked():
    t = _one(directions=[[3.0, 0.0, 4.0]])
    np.testing.assert_allclose(t.directions, [[0.6, 0.0, 0.8]], rtol=1e-15)
    with pytest.raises(ValueError, match=r"thrust_n needs shape \(1,\)"):
        _one(thrust_n=[1.0, 2.0])
    with pytest.raises(ValueError, match="thruster 'a': position must be finite"):
        _one(positions=[[np.nan, 0.0, 0.0]])


def test_energy_rate_identities_against_dop853():
    """d dE_sep/dt = ((A-B)/B) w1 T1 + ((C-B)/B) w3 T3 and d dE_max/dt = ((B-A)/A) w2 T2 +
    ((C-A)/A) w3 T3 (energy_rates) against central differences of dE_sep(t), dE_max(t)
    along a DOP853 solution (rtol 1e-12) under a constant torque with all three
    components, from a nutated state."""
    inertia = (200.0, 300.0, 400.0)
    T = (7.0, -5.0, 3.0)
    w0 = np.array([0.05, 0.12, 0.5])
    sol = solve_ivp(euler_rhs, (0.0, 60.0), w0, method="DOP853", rtol=RTOL, atol=ATOL,
                    args=(*inertia, *T), dense_output=True)
    craft = Spacecraft(*inertia)
    # h = 1e-3 s: the truncation error of the central difference, h^2/6 |g'''|, is ~1e-7
    # of the rate here (g''' ~ rates^2 times the rate); the dense output's error (~1e-12
    # relative, on dE ~ 50 N m) divided by h adds ~1e-7 N m/s. Tolerance 1e-5 N m/s on
    # rates of order 1 N m/s.
    h = 1e-3
    for t in np.linspace(1.0, 59.0, 9):
        yp, ym, y = sol.sol(t + h), sol.sol(t - h), sol.sol(t)
        fd_sep = (dE_sep(inertia, yp) - dE_sep(inertia, ym)) / (2 * h)
        fd_max = (dE_max(inertia, yp) - dE_max(inertia, ym)) / (2 * h)
        r_sep, r_max = energy_rates(craft, jnp.asarray(y), jnp.asarray(T))
        assert abs(float(r_sep) - fd_sep) < 1e-5, (t, float(r_sep), fd_sep)
        assert abs(float(r_max) - fd_max) < 1e-5, (t, float(r_max), fd_max)
        # The closed forms of the identity (T2 does not move dE_sep, T1 not dE_max).
        A, B, C = inertia
        assert abs(float(r_sep) - ((A - B) / B * y[0] * T[0] + (C - B) / B * y[2] * T[2])) < 1e-12
        assert abs(float(r_max) - ((B - A) / A * y[1] * T[1] + (C - A) / A * y[2] * T[2])) < 1e-12
    # Per-thruster rows: each row its own contribution, summing to the total (linear in T).
    rows = jnp.asarray([[7.0, 0.0, 0.0], [0.0, -5.0, 0.0], [0.0, 0.0, 3.0]])
    s_rows, m_rows = energy_rates(craft, jnp.asarray(w0), rows)
    s_tot, m_tot = energy_rates(craft, jnp.asarray(w0), jnp.asarray(T))
    np.testing.assert_allclose([float(s_rows.sum()), float(m_rows.sum())],
                               [float(s_tot), float(m_tot)], rtol=1e-14)
    assert float(s_rows[1]) == 0.0 and float(m_rows[0]) == 0.0
