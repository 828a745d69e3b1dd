"""Closed forms of paper 001 (equatorial torque) against independent references.

References: scipy.special.fresnel and an exact-phase asymptotic series; scipy solve_ivp
(DOP853, rtol 1e-12) of the Euler equations; jax.jvp of the body invariants along
dynamics.euler_rates; scipy quad; central finite differences; the paper's numbers
(T* = 16.2203 N m, u* = 23.22 deg, dE_max(0) = 54.831 N m, Table 1 t_sep = 35.6 s).
"""

from fractions import Fraction

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.special
from scipy.integrate import quad, solve_ivp

from flatspin_jax.analytic import equatorial as eq
from flatspin_jax.analytic.published import TABLE1_001, TEXT_001
from flatspin_jax.physics import body
from flatspin_jax.physics.dynamics import euler_rates

OMEGA0 = 0.5235987756  # 5 rpm [rad/s]
INERTIA = np.array([200.0, 300.0, 400.0])


def euler_np(t, w, T, inertia=INERTIA):
    A, B, C = inertia
    return [
        (T[0] - (C - B) * w[1] * w[2]) / A,
        (T[1] + (C - A) * w[0] * w[2]) / B,
        (T[2] - (B - A) * w[0] * w[1]) / C,
    ]


def solve_euler(T, t_end, t_eval=None, w0=(0.0, 0.0, OMEGA0), rtol=1e-12, **kw):
    return solve_ivp(
        euler_np,
        (0.0, t_end),
        list(w0),
        args=(tuple(T),),
        method="DOP853",
        rtol=rtol,
        atol=1e-14,
        t_eval=t_eval,
        **kw,
    )


# -- Fresnel integrals ------------------------------------------------------------------


def test_fresnel_matches_scipy():
    x = np.concatenate(
        [np.linspace(-12.0, 12.0, 24001), np.logspace(-10, 2, 3000), -np.logspace(-10, 2, 3000)]
    )
    S, C = eq.fresnel(x)
    Sr, Cr = scipy.special.fresnel(x)
    np.testing.assert_allclose(S, Sr, rtol=0, atol=1e-14)
    np.testing.assert_allclose(C, Cr, rtol=0, atol=1e-14)
    # Relative accuracy near 0 (S ~ pi x^3/6, C ~ x).
    np.testing.assert_allclose(S[-6000:], Sr[-6000:], rtol=1e-14)
    np.testing.assert_allclose(C[-6000:], Cr[-6000:], rtol=1e-14)
    # Beyond |x| ~ 100 scipy evaluates sin(pi x^2/2) unreduced: its own error ~ eps |x| / pi.
    xl = np.concatenate([np.logspace(2, 4.5, 400), -np.logspace(2, 4.5, 400)])
    S, C = eq.fresnel(xl)
    Sr, Cr = scipy.special.fresnel(xl)
    tol = 1e-14 + 1e-16 * np.abs(xl)
    assert np.all(np.abs(np.asarray(S) - Sr) <= tol)
    assert np.all(np.abs(np.asarray(C) - Cr) <= tol)


def _fresnel_asymptotic_exact_phase(x: float):
    """A&S 7.3.9-10 with 7.3.27-28 (4 terms) and pi x^2/2 reduced mod 2 pi in rationals."""
    z = abs(x)
    r = float(Fraction(z) ** 2 % 4)
    s, c = np.sin(0.5 * np.pi * r), np.cos(0.5 * np.pi * r)
    v = 1.0 / (np.pi * z * z) ** 2
    f = (1 - 3 * v + 105 * v**2 - 10395 * v**3) / (np.pi * z)
    g = (1 - 15 * v + 945 * v**2 - 135135 * v**3) / (np.pi**2 * z**3)
    C = 0.5 + f * s - g * c
    S = 0.5 - f * c - g * s
    return np.sign(x) * S, np.sign(x) * C


def test_fresnel_large_argument_exact_phase():
    rng = np.random.default_rng(0)
    xs = np.concatenate(
        [10 ** rng.uniform(1.5, 9, 60), -(10 ** rng.uniform(1.5, 9, 20)), [1e4, 10001.0, 4e4]]
    )
    S, C = eq.fresnel(xs)
    ref = np.array([_fresnel_asymptotic_exact_phase(float(x)) for x in xs])
    np.testing.assert_allclose(S, ref[:, 0], rtol=0, atol=2e-15)
    np.testing.assert_allclose(C, ref[:, 1], rtol=0, atol=2e-15)
    S_inf, C_inf = eq.fresnel(jnp.array([jnp.inf, -jnp.inf]))
    np.testing.assert_array_equal(S_inf, [0.5, -0.5])
    np.testing.assert_array_equal(C_inf, [0.5, -0.5])


def test_fresnel_derivative_and_vmap():
    x = jnp.linspace(-7.0, 7.0, 141)
    dS, dC = jax.jit(jax.vmap(jax.jacfwd(eq.fresnel)))(x)
    np.testing.assert_allclose(dS, np.sin(np.pi * np.asarray(x) ** 2 / 2), atol=1e-13)
    np.testing.assert_allclose(dC, np.cos(np.pi * np.asarray(x) ** 2 / 2), atol=1e-13)
    S_v, C_v = jax.jit(jax.vmap(eq.fresnel))(x)
    S_b, C_b = eq.fresnel(x)
    np.testing.assert_array_equal(S_v, S_b)
    np.testing.assert_array_equal(C_v, C_b)
    # float32 stays float32, with float32 accuracy.
    S32, _ = eq.fresnel(jnp.linspace(-5, 5, 11, dtype=jnp.float32))
    assert S32.dtype == jnp.float32
    np.testing.assert_allclose(S32, scipy.special.fresnel(np.linspace(-5, 5, 11))[0], atol=2e-6)


# -- linear flat-spin model (eqs. 6-14) --------------------------------------------------


def test_omega_n(paper_craft):
    # k = sqrt((C - B)(C - A)/(AB)) = sqrt(1/3) for 200/300/400.
    np.testing.assert_allclose(eq.omega_n(paper_craft, OMEGA0), OMEGA0 / np.sqrt(3.0), rtol=1e-15)


def _rel_error_equatorial_rates(craft, T, t_end=5.0):
    ts = np.linspace(0.0, t_end, 51)
    sol = solve_euler(T, t_end, t_eval=ts)
    approx = np.asarray(eq.equatorial_rates(craft, OMEGA0, jnp.asarray(T), ts))
    return np.abs(approx.T - sol.y[:2]).max() / np.abs(sol.y[:2]).max()


def test_equatorial_rates_vs_euler(paper_craft):
    """Over the first 5 s (a quarter nutation period, w3 within 7 % of Omega0).

    Stated tolerance: relative error <= 2.5 % at |T| ~ 19 N m; it is the torque-squared
    term neglected by freezing w3 (eq. 7), so halving the torque divides it by 4.
    """
    for T2 in (10.0, -10.0):
        T = np.array([16.2202, T2, 0.0])
        e1 = _rel_error_equatorial_rates(paper_craft, T)
        e2 = _rel_error_equatorial_rates(paper_craft, T / 2)
        e4 = _rel_error_equatorial_rates(paper_craft, T / 4)
        assert e1 < 0.025
        assert 3.5 < e1 / e2 < 4.5 and 3.5 < e2 / e4 < 4.5
    assert _rel_error_equatorial_rates(paper_craft, np.array([0.5, -0.2, 0.0])) < 2e-5
    # Exact initial conditions and slopes: w(0) = 0, w'(0) = (m1, m2).
    T = jnp.array([16.2202, -10.0, 0.0])
    f = lambda t: eq.equatorial_rates(paper_craft, OMEGA0, T, t)  # noqa: E731
    np.testing.assert_allclose(f(0.0), [0.0, 0.0], atol=0)
    np.testing.assert_allclose(jax.jacfwd(f)(0.0), [16.2202 / 200, -10.0 / 300], rtol=1e-14)


def test_equatorial_rates_vmap(paper_craft):
    Ts = jnp.array([[16.2202, 10.0, 0.0], [5.0, -3.0, 0.0], [1.0, 0.0, 0.0]])
    ts = jnp.array([0.3, 4.0, 17.0])
    batched = jax.jit(jax.vmap(eq.equatorial_rates, in_axes=(None, None, 0, 0)))(
        paper_craft, OMEGA0, Ts, ts
    )
    looped = jnp.stack(
        [eq.equatorial_rates(paper_craft, OMEGA0, T, t) for T, t in zip(Ts, ts, strict=True)]
    )
    np.testing.assert_allclose(batched, looped, rtol=1e-15, atol=1e-18)


def test_ellipse_centre_axes_eccentricity(paper_craft):
    craft = paper_craft
    T = jnp.array([16.22, -10.0, 0.0])
    period = 2 * np.pi / float(eq.omega_n(craft, OMEGA0))
    ts = jnp.linspace(0.0, period, 20001)
    w = np.asarray(eq.equatorial_rates(craft, OMEGA0, T, ts))
    # Centre = period average (trapezoid over one closed period), eq. (14).
    centre = np.asarray(eq.ellipse_centre(craft, OMEGA0, T))
    np.testing.assert_allclose(w[:-1].mean(axis=0), centre, rtol=1e-10)
    np.testing.assert_allclose(centre, [10.0 / (200 * OMEGA0), 16.22 / (100 * OMEGA0)], rtol=1e-14)
    half_ranges = 0.5 * (w.max(axis=0) - w.min(axis=0))
    axes = np.asarray(eq.ellipse_semi_axes(craft, OMEGA0, T))
    np.testing.assert_allclose(half_ranges, axes, rtol=1e-7)
    assert axes[1] > axes[0]  # major axis along w2 (intermediate axis y)
    e_claim = np.sqrt(1.0 - craft.k1 / craft.k2)
    np.testing.assert_allclose(np.sqrt(1 - (axes[0] / axes[1]) ** 2), e_claim, rtol=1e-13)
    np.testing.assert_allclose(eq.ellipse_eccentricity(craft), e_claim, rtol=1e-15)
    # The Euler equations trace the same eccentricity for a small torque.
    tn = np.linspace(0.0, period, 4001)
    sol = solve_euler([0.05, -0.02, 0.0], period, t_eval=tn)
    hr = 0.5 * (sol.y[:2].max(axis=1) - sol.y[:2].min(axis=1))
    np.testing.assert_allclose(np.sqrt(1 - (hr[0] / hr[1]) ** 2), e_claim, rtol=2e-5)


# -- averaged spin (eqs. 16-18) ----------------------------------------------------------


def test_averaged_energy_rates_closed_forms(paper_craft):
    c = paper_craft
    T = jnp.array([12.0, -7.0, 0.0])
    m1, m2 = 12.0 / 200, -7.0 / 300
    k2_ = float(c.k_z) ** 2
    dE, dH2 = np.asarray(eq.averaged_energy_rates(c, OMEGA0, T))
    np.testing.assert_allclose(dE, float(c.k3) * 400 * m1 * m2 / (k2_ * OMEGA0), rtol=1e-14)
    np.testing.assert_allclose(dH2, float(c.k3) * 400**2 * m1 * m2 / (k2_ * OMEGA0), rtol=1e-14)


def test_averaged_spin(paper_craft):
    c = paper_craft
    period = 2 * np.pi / float(eq.omega_n(c, OMEGA0))
    for T in ([2.0, -2.0, 0.0], [2.0, 2.0, 0.0]):
        Tj = jnp.asarray(T)
        tau = float(eq.spin_time_constant(c, OMEGA0, Tj))
        assert np.sign(tau) == np.sign(T[0] * T[1])
        ts = np.linspace(100 - period / 2, 100 + period / 2, 2001)
        sol = solve_euler(T, ts[-1], t_eval=ts, rtol=1e-10)
        mean_w3 = sol.y[2][:-1].mean()
        Om = float(eq.averaged_spin(c, OMEGA0, Tj, 100.0))
        # The averaged model gets the secular drift of <w3> within 5 % (measured 3.4 %, 3.0 %).
        assert abs(mean_w3 - Om) < 0.05 * abs(Om - OMEGA0)
        # Omega^2 Omega' = k3 m1 m2 / k^2 (eq. 17).
        dOm = jax.jit(jax.grad(eq.averaged_spin, argnums=3))(c, OMEGA0, Tj, 37.0)
        Om37 = eq.averaged_spin(c, OMEGA0, Tj, 37.0)
        np.testing.assert_allclose(
            Om37**2 * dOm, float(c.k3) * T[0] / 200 * T[1] / 300 / float(c.k_z) ** 2, rtol=1e-13
        )
    Tn = jnp.array([10.0, -10.0, 0.0])
    tau = float(eq.spin_time_constant(c, OMEGA0, Tn))
    assert tau < 0
    assert np.isnan(eq.averaged_spin(c, OMEGA0, Tn, -tau * 1.01))
    assert 0.0 <= eq.averaged_spin(c, OMEGA0, Tn, -tau) < 1e-5 * OMEGA0  # cbrt of ~1e-16
    np.testing.assert_allclose(eq.averaged_spin(c, OMEGA0, jnp.array([10.0, 0, 0]), 50.0), OMEGA0)


# -- rates of the energy deficits (eqs. 20-21) -------------------------------------------


def test_rates_of_delta_E_vs_jvp(paper_craft):
    rng = np.random.default_rng(1)
    omegas = jnp.asarray(rng.uniform(-0.8, 0.8, (32, 3)))
    torques = jnp.asarray(rng.uniform(-30.0, 30.0, (32, 3)))  # includes T3 != 0
    crafts = [paper_craft, body.Spacecraft(1.0, 1.7, 2.2)]

    for craft in crafts:

        def via_jvp(w, T, craft=craft):
            wdot = euler_rates(craft.inertia, T, w)
            fs = (body.delta_E_max, body.delta_E_sep, body.delta_E_min)
            return jnp.stack([jax.jvp(lambda v, f=f: f(craft, v), (w,), (wdot,))[1] for f in fs])

        ref = jax.jit(jax.vmap(via_jvp))(omegas, torques)
        got = jax.jit(jax.vmap(eq.rates_of_delta_E, in_axes=(None, 0, 0)))(craft, omegas, torques)
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * float(jnp.abs(ref).max()))


# -- critical torque (eq. 24) ------------------------------------------------------------


def test_u_star_and_T1_star(paper_craft):
    u = eq.U_STAR
    assert abs(np.tan(u) * (np.pi - 2 * u) - 1.0) < 1e-15
    assert round(np.degrees(u), 3) == 23.218
    T_star = float(eq.T1_star_flat(paper_craft, OMEGA0))
    assert round(T_star, 4) == 16.2202
    assert abs(T_star - float(TEXT_001["T_star"])) < 1.5e-4  # the paper's quoted value
    np.testing.assert_allclose(
        eq.mu1_star(paper_craft), 0.25 * np.sqrt(8 / 3) * np.sin(2 * u), rtol=1e-15
    )


def test_mu1_star_gradient_vs_central_differences(paper_craft):
    g = jax.jit(jax.grad(eq.mu1_star))(paper_craft)
    base = np.array([200.0, 300.0, 400.0])
    for i, name in enumerate("ABC"):
        h = 1e-5 * base[i]
        up, dn = base.copy(), base.copy()
        up[i] += h
        dn[i] -= h
        fd = (eq.mu1_star(body.Spacecraft(*up)) - eq.mu1_star(body.Spacecraft(*dn))) / (2 * h)
        np.testing.assert_allclose(getattr(g, name), fd, rtol=1e-8)
    # And of T1* with respect to the spin rate: 2 T1*/Omega0.
    dT = jax.jit(jax.grad(eq.T1_star_flat, argnums=1))(paper_craft, OMEGA0)
    np.testing.assert_allclose(dT, 2 * eq.T1_star_flat(paper_craft, OMEGA0) / OMEGA0, rtol=1e-14)


# -- first integral in u (eqs. 38-40) ----------------------------------------------------


def _euler_with_u(t, y, T):
    return euler_np(t, y[:3], T) + [y[0]]


def _dE_sep_np(w):
    A, B, C = INERTIA
    return A * C / (2 * B) * ((C - B) / A * w[2] ** 2 - (B - A) / C * w[0] ** 2)


def test_delta_E_sep_linear_and_u_star(paper_craft):
    c = paper_craft
    np.testing.assert_allclose(
        eq.delta_E_sep_flat(c, OMEGA0),
        body.delta_E_sep(c, jnp.array([0.0, 0.0, OMEGA0])),
        rtol=1e-15,
    )
    event = lambda t, y, T: _dE_sep_np(y)  # noqa: E731
    event.terminal = True
    event.direction = -1
    # eq. (38b) holds for any T2 when T3 = 0, not only on the T1 axis.
    t_sep_table = float(TABLE1_001["10,-10"]["times"][1])  # 001 Table 1: 35.6 s
    cases = (((20.0, 0.0, 0.0), None), ((10.0, -10.0, 0.0), t_sep_table),
             ((25.0, 6.0, 0.0), None))
    for T, t_table in cases:
        sol = solve_ivp(
            _euler_with_u,
            (0.0, 200.0),
            [0.0, 0.0, OMEGA0, 0.0],
            args=(T,),
            method="DOP853",
            rtol=1e-12,
            atol=1e-14,
            events=event,
            dense_output=True,
        )
        t_sep = sol.t_events[0][0]
        ts = np.linspace(0.0, t_sep, 200)
        y = sol.sol(ts)
        lin = np.asarray(eq.delta_E_sep_linear(c, OMEGA0, T[0], y[3]))
        np.testing.assert_allclose(lin, _dE_sep_np(y[:3]), rtol=0, atol=1e-9)
        u_sep = sol.y_events[0][0][3]
        np.testing.assert_allclose(eq.u_star_equatorial(c, OMEGA0, T[0]), u_sep, rtol=1e-9)
        if t_table is not None:
            assert abs(t_sep - t_table) < 0.05


# -- alpha-phi system (eqs. 26-35) -------------------------------------------------------

_TORQUES = jnp.array(
    [[10.0, -10.0, 0.0], [20.0, 5.0, 0.0], [12.0, -6.0, 4.0], [5.0, 3.0, -6.0], [0.0, 8.0, 3.0]]
)
_W0S = jnp.array(
    [
        [0.0, 0.0, OMEGA0],
        [0.0, 0.0, OMEGA0],
        [0.0, 0.0, OMEGA0],
        [0.05, -0.1, 0.45],  # nutated
        [0.1, 0.2, -0.4],  # nutated, spinning about -z
    ]
)


def test_alpha_phi_roundtrip_and_definitions(paper_craft):
    c = paper_craft
    rng = np.random.default_rng(2)
    ws = jnp.asarray(rng.uniform(-1.0, 1.0, (50, 3)))
    states = jax.jit(jax.vmap(eq.omega_to_alpha_phi, in_axes=(None, 0)))(c, ws)
    back = jax.jit(jax.vmap(eq.alpha_phi_to_omega, in_axes=(None, 0)))(c, states)
    np.testing.assert_allclose(back, ws, rtol=1e-14, atol=1e-15)
    # alpha^2 = 2A dE_max/(BC) (eq. 29a)
    dE = body.delta_E_max(c, ws)
    np.testing.assert_allclose(states[:, 0] ** 2, 2 * 200 * dE / (300 * 400), rtol=1e-14)
    # Pure flat spin: alpha0 = Omega0 sqrt(k2), phi = 0 (A.2).
    np.testing.assert_allclose(
        eq.omega_to_alpha_phi(c, jnp.array([0.0, 0.0, OMEGA0])),
        [OMEGA0 * np.sqrt(2 / 3), 0.0, 0.0],
        rtol=1e-15,
    )


def test_alpha_phi_chain_rule(paper_craft):
    """d/dt omega_to_alpha_phi along euler_rates == alpha_phi_vector_field (m3 != 0 too)."""
    c = paper_craft
    rng = np.random.default_rng(3)
    ws = jnp.asarray(rng.uniform(-0.8, 0.8, (40, 3)))
    Ts = jnp.asarray(rng.uniform(-30.0, 30.0, (40, 3)))

    def both(w, T):
        wdot = euler_rates(c.inertia, T, w)
        y, ydot = jax.jvp(lambda v: eq.omega_to_alpha_phi(c, v), (w,), (wdot,))
        return ydot, eq.alpha_phi_vector_field(0.0, y, (c.inertia, T))

    chain, field = jax.jit(jax.vmap(both))(ws, Ts)
    np.testing.assert_allclose(field, chain, rtol=1e-12, atol=1e-14)


def test_alpha_phi_integration_vs_euler(paper_craft):
    c = paper_craft
    t_end = 60.0
    ts = jnp.linspace(0.0, t_end, 61)

    @jax.jit
    def solve(w0, T):
        y0 = eq.omega_to_alpha_phi(c, w0)
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(eq.alpha_phi_vector_field),
            diffrax.Dopri8(),
            0.0,
            t_end,
            0.05,
            y0,
            args=(c.inertia, T),
            saveat=diffrax.SaveAt(ts=ts),
            stepsize_controller=diffrax.PIDController(rtol=1e-12, atol=1e-13),
            max_steps=100_000,
        )
        return jax.vmap(eq.alpha_phi_to_omega, in_axes=(None, 0))(c, sol.ys)

    for w0, T in zip(_W0S, _TORQUES, strict=True):
        got = solve(w0, T)
        ref = solve_euler(np.asarray(T), t_end, t_eval=np.asarray(ts), w0=np.asarray(w0))
        np.testing.assert_allclose(got, ref.y.T, rtol=0, atol=1e-8)


# -- Fresnel model of fast recoveries (eqs. 41-48, App. A) -------------------------------


def test_alpha_fresnel_vs_quadrature(paper_craft):
    """Eq. (44) with the scaled Fresnel argument equals eq. (43) integrated numerically."""
    c = paper_craft
    T = jnp.array([30.0, -20.0, 0.0])
    m1, m2 = 30.0 / 200, -20.0 / 300
    kn, k2, k3 = float(c.k_n), float(c.k2), float(c.k3)
    for t in (0.5, 3.0, 11.0, 40.0):
        integral, _ = quad(
            lambda s: np.sin(0.5 * kn * m1 * s * s), 0.0, t, limit=400, epsabs=1e-14, epsrel=1e-13
        )
        ref = OMEGA0 * np.sqrt(k2) + m2 * np.sqrt(k3) * integral
        np.testing.assert_allclose(eq.alpha_fresnel(c, OMEGA0, T, t), ref, rtol=1e-12)
    # d alpha/dt = m2 sqrt(k3) sin(phi~) with phi~ = k_n m1 t^2 / 2 (eqs. 32, 42).
    ts = jnp.linspace(0.0, 30.0, 31)
    d = jax.jit(jax.vmap(jax.grad(lambda t: eq.alpha_fresnel(c, OMEGA0, T, t))))(ts)
    np.testing.assert_allclose(
        d, m2 * np.sqrt(k3) * np.sin(0.5 * kn * m1 * np.asarray(ts) ** 2), atol=1e-14
    )
    # Either sign of T1 (S is odd) and T1 = 0 (alpha = alpha0) are defined.
    for T1 in (-30.0, 0.0):
        Tn = jnp.array([T1, -20.0, 0.0])
        integral, _ = quad(lambda s, T1=T1: np.sin(0.5 * kn * T1 / 200 * s * s), 0.0, 7.0)
        np.testing.assert_allclose(
            eq.alpha_fresnel(c, OMEGA0, Tn, 7.0),
            OMEGA0 * np.sqrt(k2) + m2 * np.sqrt(k3) * integral,
            rtol=1e-12,
        )


def test_asymptotic_eqs_45_to_48_consistent(paper_craft):
    c = paper_craft
    for T in ([10.0, -10.0, 0.0], [30.0, -20.0, 0.0], [20.0, 15.0, 0.0]):
        Tj = jnp.asarray(T)
        alpha0 = OMEGA0 * np.sqrt(float(c.k2))
        a_inf = float(eq.alpha_asymptotic(c, OMEGA0, Tj))
        eps = float(eq.epsilon_fresnel(c, OMEGA0, Tj))
        np.testing.assert_allclose(a_inf / alpha0, 1.0 + eps, rtol=1e-14)  # (45) vs (46)
        # t -> inf of eq. (44): S(x) = 1/2 - cos(pi x^2/2)/(pi x) + ..., so ~1e-8 at 1e8 s.
        np.testing.assert_allclose(eq.alpha_fresnel(c, OMEGA0, Tj, 1e8), a_inf, rtol=1e-7)
        dE_inf = float(eq.delta_E_max_asymptotic(c, OMEGA0, Tj))
        np.testing.assert_allclose(dE_inf, 300 * 400 / (2 * 200) * a_inf**2, rtol=1e-14)  # (29a)
        np.testing.assert_allclose(dE_inf, 54.831135561963826 * (1 + eps) ** 2, rtol=1e-14)
    dE0 = eq.delta_E_max_flat(c, OMEGA0)
    assert round(float(dE0), 3) == float(TABLE1_001["T*"]["dE"][0])  # Table 1: 54.831
    np.testing.assert_allclose(dE0, body.delta_E_max(c, jnp.array([0.0, 0.0, OMEGA0])), rtol=1e-15)
    # Table 1 case T = (10, -10): eq. (48) gives 31.52 N m where the simulation gives 4.875.
    np.testing.assert_allclose(
        eq.delta_E_max_asymptotic(c, OMEGA0, jnp.array([10.0, -10, 0])), 31.5189, rtol=1e-5
    )
    assert np.isnan(eq.epsilon_fresnel(c, OMEGA0, jnp.array([0.0, -10.0, 0.0])))
    assert np.isnan(eq.delta_E_max_asymptotic(c, OMEGA0, jnp.array([-5.0, -10.0, 0.0])))


def test_fresnel_model_deep_in_fast_recovery_zone(paper_craft):
    """T = (30, -20) N m (Fig. 9b range): eq. (48) within 5 % of the simulated mean dE_max."""
    ts = np.linspace(150.0, 220.0, 7001)
    sol = solve_euler([30.0, -20.0, 0.0], 220.0, t_eval=ts, rtol=1e-9)
    A, B, C = INERTIA
    w = sol.y
    dE = (A**2 * w[0] ** 2 + B**2 * w[1] ** 2 + C**2 * w[2] ** 2) / (2 * A) - 0.5 * (
        A * w[0] ** 2 + B * w[1] ** 2 + C * w[2] ** 2
    )
    model = float(eq.delta_E_max_asymptotic(paper_craft, OMEGA0, jnp.array([30.0, -20.0, 0.0])))
    assert abs(model - dE.mean()) < 0.05 * dE.mean()


def test_first_order_solution(paper_craft):
    c = paper_craft
    T = jnp.array([30.0, -20.0, 0.0])
    m1, m2 = 30.0 / 200, -20.0 / 300
    k1, kn, k3 = float(c.k1), float(c.k_n), float(c.k3)
    alpha0 = OMEGA0 * np.sqrt(float(c.k2))
    t0 = 3.0
    f = lambda t: eq.first_order_solution(c, OMEGA0, T, t, t0)  # noqa: E731
    ts = jnp.linspace(t0, 40.0, 75)
    y = np.asarray(f(ts))
    np.testing.assert_allclose(y[0], [alpha0, 0.0, 0.0], atol=1e-16)
    d = np.asarray(jax.jit(jax.vmap(jax.jacfwd(f)))(ts))
    s = np.asarray(ts) - t0
    phi0 = 0.5 * kn * m1 * s**2
    # Secular (A.3) plus periodic (A.5a-c, the latter with alpha0^2).
    np.testing.assert_allclose(d[:, 0], m2 * np.sqrt(k3) * np.sin(phi0), atol=1e-14)
    np.testing.assert_allclose(
        d[:, 1], kn * m1 * s + m2 * np.sqrt(k3) / alpha0 * np.cos(phi0), atol=1e-13
    )
    np.testing.assert_allclose(
        d[:, 2], m1 - k1 / (2 * kn) * alpha0**2 * np.sin(2 * phi0), atol=1e-14
    )
    np.testing.assert_allclose(
        eq.alpha_perturbation(c, OMEGA0, T, ts, t0),
        y[:, 0],
        rtol=1e-15,
    )


def test_bad_torque_shape_raises(paper_craft):
    with pytest.raises(ValueError, match="torque"):
        eq.equatorial_rates(paper_craft, OMEGA0, jnp.ones(4), 1.0)
    with pytest.raises(ValueError, match="omega"):
        eq.rates_of_delta_E(paper_craft, jnp.ones(2), jnp.ones(3))
    # Two components mean T3 = 0.
    np.testing.assert_array_equal(
        eq.ellipse_centre(paper_craft, OMEGA0, jnp.array([3.0, 4.0])),
        eq.ellipse_centre(paper_craft, OMEGA0, jnp.array([3.0, 4.0, 0.0])),
    )
