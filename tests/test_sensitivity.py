"""Sensitivity table: T1* derivatives against implicit differentiation of
000 eqs. 26-27 written out here and against finite differences; exact scaling laws;
t_sep and dE_max(inf) derivatives against central differences at T = (10, -10, 0) N m.
Thruster table: F, tilt and lever-arm derivatives against central differences of
recovery_margins at perturbed thrusters, and against the chain rule through the torque
table at the same torque; top_sensitivities ordering."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import flatspin_jax as fs
from flatspin_jax.design.sensitivity import (
    THRUSTER_METRICS,
    THRUSTER_PARAMETERS,
    critical_torque_of,
    format_sensitivity_table,
    sensitivity_table,
    thruster_sensitivity_table,
    top_sensitivities,
)
from flatspin_jax.physics.torque import Thruster, cone_basis

OMEGA0 = 5.0 * 2.0 * math.pi / 60.0
TORQUE = (10.0, -10.0, 0.0)


@pytest.fixture(scope="module")
def table(paper_craft):
    return sensitivity_table(paper_craft, OMEGA0, TORQUE)


def _t1_star_by_hand(A, B, C, W):
    """T1* = A (dE/I_ref) sin 2u* (000 eq. 26) for a pure flat spin (0, 0, W): with
    dE = C (C - A) W^2 / (2A) (eq. 10b) and I_ref = sqrt((B-A)(C-A)BC)/(C-B) (eq. 21),
    P = A dE / I_ref = C (C-A)(C-B) W^2 / (2 sqrt((B-A)(C-A)BC)); u* solves eq. 27 with
    u0 = pi/2, w10 = 0: F(u) = cos 2u + 1 + 2 (u - pi/2) sin 2u = 0, u in (0, pi/2)."""
    P = C * (C - A) * (C - B) * W**2 / (2.0 * math.sqrt((B - A) * (C - A) * B * C))
    u = brentq(lambda u: math.cos(2 * u) + 1 + 2 * (u - math.pi / 2) * math.sin(2 * u),
               1e-3, math.pi / 2 - 1e-3, xtol=1e-15)
    return P, u


def _t1_star_grad_by_hand(A, B, C, W):
    """Implicit differentiation: dT1*/dtheta = (dP/dtheta) sin 2u* + P 2 cos 2u* du*/dtheta,
    du*/dtheta = -F_theta / F_u. For a flat spin F depends on u only (u0 = pi/2 and
    w10 = 0 are fixed), so F_theta = 0, du*/dtheta = 0, and dT1*/dtheta = T1* dlnP/dtheta."""
    P, u = _t1_star_by_hand(A, B, C, W)
    F_u = -2 * math.sin(2 * u) + 2 * math.sin(2 * u) + 4 * (u - math.pi / 2) * math.cos(2 * u)
    F_theta = np.zeros(4)
    du = -F_theta / F_u
    dlnP = np.array([
        -0.5 / (C - A) + 0.5 / (B - A),
        -1.0 / (C - B) - 0.5 / (B - A) - 0.5 / B,
        0.5 / C + 0.5 / (C - A) + 1.0 / (C - B),
        2.0 / W,
    ])
    return P * math.sin(2 * u), P * dlnP * math.sin(2 * u) + P * 2 * math.cos(2 * u) * du, u


def test_t1_star_value_and_derivatives_vs_implicit_differentiation(paper_craft):
    theta = np.array([200.0, 300.0, 400.0, OMEGA0])
    T, grad, u = _t1_star_grad_by_hand(*theta)
    assert float(critical_torque_of(jnp.asarray(theta))) == pytest.approx(T, rel=1e-12)
    assert T == pytest.approx(16.2203, abs=1e-4)  # 001 sec. 4
    ad = np.asarray(jax.jacfwd(critical_torque_of)(jnp.asarray(theta)))
    np.testing.assert_allclose(ad, grad, rtol=1e-10)
    _, u_lib = fs.analytic.minor_axis.critical_torque(paper_craft, fs.flat_spin(spin_rad_s=OMEGA0))
    assert float(u_lib) == pytest.approx(u, abs=1e-10)


def test_t1_star_derivatives_vs_central_differences():
    theta = np.array([200.0, 300.0, 400.0, OMEGA0])
    ad = np.asarray(jax.jacfwd(critical_torque_of)(jnp.asarray(theta)))
    f = jax.jit(critical_torque_of)
    for j in range(4):
        h = 1e-4 * theta[j]
        e = np.zeros(4)
        e[j] = h
        fd = (float(f(jnp.asarray(theta + e))) - float(f(jnp.asarray(theta - e)))) / (2 * h)
        assert ad[j] == pytest.approx(fd, rel=1e-6)


def test_t1_star_scaling_laws_exact(table):
    # T1* ~ Omega0^2 and T1*(sA, sB, sC) = s T1*: Euler's theorem for homogeneous functions.
    e = table["T1_star"]
    assert e["Omega0"]["elasticity"] == pytest.approx(2.0, abs=1e-8)
    assert e["A"]["elasticity"] + e["B"]["elasticity"] + e["C"]["elasticity"] == \
        pytest.approx(1.0, abs=1e-8)
    for p in ("T1", "T2", "T3", "magnitude", "alpha", "elevation"):
        assert e[p]["derivative"] == 0.0


def test_t_sep_and_dE_final_derivatives_vs_central_differences(paper_craft, table):
    base = np.array([200.0, 300.0, 400.0, OMEGA0, *TORQUE])
    scale = np.array([200.0, 300.0, 400.0, OMEGA0, 14.142, 14.142, 14.142])
    rows = []
    for j in range(7):
        for s in (+1, -1):
            x = base.copy()
            x[j] += s * 1e-4 * scale[j]
            rows.append(x)
    X = jnp.asarray(np.array(rows))

    def metrics(x):
        craft = fs.Spacecraft(x[0], x[1], x[2])
        m = fs.recovery_metrics(craft, jnp.stack([0.0 * x[3], 0.0 * x[3], x[3]]), x[4:7])
        return jnp.stack([m.t_sep, m.dE_max_final])

    Y = np.asarray(jax.jit(jax.vmap(metrics))(X)).reshape(7, 2, 2)
    names = ["A", "B", "C", "Omega0", "T1", "T2", "T3"]
    for j, p in enumerate(names):
        fd = (Y[j, 0] - Y[j, 1]) / (2e-4 * scale[j])
        for k, metric in enumerate(("t_sep", "dE_max_final")):
            ad = table[metric][p]["derivative"]
            y = table["_values"][metric]
            # relative 1e-4, or 1e-4 of |y| per unit relative change where fd ~ 0 (T3)
            assert abs(ad - fd[k]) <= 1e-4 * max(abs(fd[k]), abs(y) / scale[j]), (metric, p)


def test_table_is_json_and_margins_are_consistent(table):
    s = json.dumps(table)
    assert "fast_margin" in s
    v = table["_values"]
    assert v["fast_margin"] > 0  # (10, -10) recovers fast (001 sec. 4)
    assert v["w1_first_min"] > 0  # 001 sec. 3.3's sufficient condition holds here too
    assert v["alpha"] == pytest.approx(-45.0)
    # polar derivatives are the chain rule of the component ones
    t = table["t_sep"]
    r2 = math.sqrt(0.5)
    assert t["magnitude"]["derivative"] == pytest.approx(
        r2 * t["T1"]["derivative"] - r2 * t["T2"]["derivative"], rel=1e-12)
    text = format_sensitivity_table(table)
    assert "T1_star" in text and "elasticity" in text
    block = text.split("t_sep =")[1].split("\n\n")[0].splitlines()[2:]
    el = [abs(float(line.split()[3])) for line in block if line.split()[3] != "nan"]
    assert el == sorted(el, reverse=True)


# -- thruster parameters ---------------------------------------------------------------------

# Lever arm r [m] with r . T = 0, so r x F d gives T = (10, -10, 0) N m exactly at tilt 0
# with d = unit(T x r) (perpendicular to r) and F = |T| / |r| [N].
LEVER = np.array([0.3, 0.3, 1.0])
NOMINAL = np.cross(np.array(TORQUE), LEVER)
FORCE = math.hypot(*TORQUE) / np.linalg.norm(LEVER)
TILT = (0.03, -0.02)  # [rad], off the tilt = 0 branch of tilted_direction


def _thruster(force=FORCE, position=LEVER):
    return Thruster(position, force, NOMINAL)


@pytest.fixture(scope="module")
def thruster_table0(paper_craft):
    return thruster_sensitivity_table(paper_craft, OMEGA0, _thruster())


@pytest.fixture(scope="module")
def thruster_table1(paper_craft):
    return thruster_sensitivity_table(paper_craft, OMEGA0, _thruster(), TILT)


def test_thruster_torque_is_the_table_torque(thruster_table0):
    np.testing.assert_allclose(thruster_table0["_thruster"]["torque"], TORQUE, atol=1e-12)
    v = thruster_table0["_values"]
    assert v["tilt_a"] == 0.0 and v["F"] == pytest.approx(FORCE)
    assert set(thruster_table0) >= set(THRUSTER_METRICS) and "T1_star" not in thruster_table0


def test_thruster_derivatives_vs_central_differences(paper_craft, thruster_table1):
    # Central differences of recovery_margins at perturbed thrusters (F, r) and tilts;
    # steps 1e-4 relative (1e-4 rad for the tilts): truncation ~h^2, adaptive-step noise
    # ~rtol/h = 1e-6 relative.
    w0 = fs.flat_spin(spin_rad_s=OMEGA0)
    r_norm = float(np.linalg.norm(LEVER))
    steps = {"F": 1e-4 * FORCE, "tilt_a": 1e-4, "tilt_b": 1e-4,
             "r_x": 1e-4 * r_norm, "r_y": 1e-4 * r_norm, "r_z": 1e-4 * r_norm}
    scale = {"F": FORCE, "tilt_a": 1.0, "tilt_b": 1.0, "r_x": r_norm, "r_y": r_norm,
             "r_z": r_norm}

    def metrics(p, s):
        force, tilt, pos = FORCE, np.array(TILT), LEVER.copy()
        if p == "F":
            force += s
        elif p.startswith("tilt"):
            tilt[int(p == "tilt_b")] += s
        else:
            pos["xyz".index(p[-1])] += s
        T = _thruster(force, pos).torque(jnp.asarray(tilt))
        r = fs.design.recovery_margins(paper_craft, w0, T)
        return np.array([float(r.metrics.t_sep), float(r.metrics.dE_max_final),
                         float(r.fast_margin), float(r.w1_first_min)])

    deg = math.pi / 180.0
    for p, h in steps.items():
        fd = (metrics(p, h) - metrics(p, -h)) / (2 * h)
        if p.startswith("tilt"):
            fd = fd * deg  # the table's tilt derivatives are per degree
            h_scale = deg
        else:
            h_scale = 1.0
        for k, metric in enumerate(THRUSTER_METRICS):
            ad = thruster_table1[metric][p]["derivative"]
            y = thruster_table1["_values"][metric]
            assert abs(ad - fd[k]) <= 1e-4 * max(abs(fd[k]), abs(y) * h_scale / scale[p]), \
                (metric, p, ad, fd[k])


def test_thruster_derivatives_are_the_chain_rule_of_the_torque_table(table, thruster_table0):
    # d y / d q = (dT/dq) . (dy/dT) with dT/dq of T = r x F d(tilt) at tilt 0, where
    # d(tilt) = n + a e1 + b e2 + O(tilt^2): dT/da = F r x e1, dT/db = F r x e2,
    # dT/dF = T / F, dT/dr_i = e_i x F n.
    n = NOMINAL / np.linalg.norm(NOMINAL)
    e1, e2 = (np.asarray(e) for e in cone_basis(jnp.asarray(n)))
    deg = math.pi / 180.0
    dT = {"F": np.array(TORQUE) / FORCE,
          "tilt_a": FORCE * np.cross(LEVER, e1) * deg, "tilt_b": FORCE * np.cross(LEVER, e2) * deg,
          **{f"r_{c}": np.cross(np.eye(3)[i], FORCE * n) for i, c in enumerate("xyz")}}
    # Tolerance from the numerics: the two tables solve with torques that agree only to
    # rounding (r x F d(0) against the typed TORQUE), so the adaptive solver may take a
    # different step sequence. Both solutions are within the global error of the solve,
    # about n_steps x rtol = 875 x 1e-10 ~ 1e-7 of each quantity's natural scale; allow
    # 1e-6 of that scale (|y| per unit of the parameter; for the torque parameters at least
    # the change of y under a 1 deg turn of T), never the rounding one machine happened to
    # give.
    tol = 1e-6
    for metric in THRUSTER_METRICS:
        grad_T = np.array([table[metric][c]["derivative"] for c in ("T1", "T2", "T3")])
        row = thruster_table0[metric]
        y = abs(table["_values"][metric])
        scale = y / math.hypot(*TORQUE)  # |y| per unit |T|
        for p, v in dT.items():
            assert row[p]["derivative"] == pytest.approx(
                float(v @ grad_T), rel=tol,
                abs=tol * scale * max(np.linalg.norm(v), math.hypot(*TORQUE) * deg)), (metric, p)
        for p in ("A", "B", "C", "Omega0"):  # the torque is fixed: same partials
            p_scale = y / abs(table["_values"][p]) if p in table["_values"] else None
            expected = table[metric][p]["derivative"]
            assert row[p]["derivative"] == pytest.approx(
                expected, rel=tol, abs=tol * (p_scale or abs(expected))), (metric, p)
        # T is linear in F: the F elasticity is the |T| elasticity
        assert row["F"]["elasticity"] == pytest.approx(
            table[metric]["magnitude"]["elasticity"], rel=tol, abs=tol)


def test_thruster_table_json_format_and_top_sensitivities(table, thruster_table1):
    s = json.dumps(thruster_table1)
    assert "tilt_a" in s and "r_z" in s
    text = format_sensitivity_table(thruster_table1)
    assert "T1_star" not in text and "(dy/d deg) / y for tilt_a" in text
    assert "tilt_b" in text.split("fast_margin =")[1]
    # the torque table keeps its own legend
    assert format_sensitivity_table(table).startswith("Elasticities: d ln y / d ln x for A")

    for tab in (table, thruster_table1):
        every = [abs(d["elasticity"]) for m, rows in tab.items() if not m.startswith("_")
                 for d in rows.values() if math.isfinite(d["elasticity"])]
        top = top_sensitivities(tab, n=5)
        el = [abs(e["elasticity"]) for e in top]
        assert len(top) == 5 and el == sorted(el, reverse=True)
        assert el[0] == max(every) and el[-1] >= sorted(every, reverse=True)[4]
        e = top[0]
        assert tab[e["metric"]][e["parameter"]]["derivative"] == e["derivative"]
        assert e["units"] == f"{tab['_units'][e['metric']]}/{tab['_units'][e['parameter']]}"
        assert e["parameter"] in e["text"] and e["units"] in e["text"]
        assert len(top_sensitivities(tab, n=10_000)) == len(every)
    assert {e["parameter"] for e in top_sensitivities(thruster_table1, 100)} <= \
        set(THRUSTER_PARAMETERS)
    assert top_sensitivities(table, n=0) == []


def test_cli_sensitivity_json(table, capsys):
    # `flatspin sensitivity` (defaults: the paper craft, 5 rpm, T = (10, -10, 0) N m) is this
    # file's table (in this file: the same compiled programs). T1* ~ Omega0^2 and is
    # homogeneous of degree 1 in (A, B, C) (000 eqs. 21, 26).
    from flatspin_jax import cli

    assert cli.main(["sensitivity", "--json"]) == 0
    p = json.loads(capsys.readouterr().out)
    t1 = p["table"]["T1_star"]
    assert t1["Omega0"]["elasticity"] == pytest.approx(2.0, abs=1e-8)
    assert sum(t1[k]["elasticity"] for k in "ABC") == pytest.approx(1.0, abs=1e-8)
    for metric in ("t_sep", "dE_max_final"):
        for k in ("A", "B", "C", "T1", "T2"):
            assert p["table"][metric][k]["elasticity"] == pytest.approx(
                table[metric][k]["elasticity"], rel=1e-9), (metric, k)
