"""Sensitivity table (issue 4, item 5): T1* derivatives against implicit differentiation of
000 eqs. 26-27 written out here and against finite differences; exact scaling laws;
t_sep and dE_max(inf) derivatives against central differences at T = (10, -10, 0) N m."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import flatspin_jax as fs
from flatspin_jax.sensitivity import (
    critical_torque_of,
    format_sensitivity_table,
    sensitivity_table,
)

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
