"""The converged dE_max(inf) and t_s of recovery/converge.py: the error bound, the growing
horizon, 001 Table 2's residual column, the gradient at the final horizon.

References (``REF_3000``): the paper craft from the 5 rpm flat spin under 16 N m at -alpha,
solved by scipy DOP853 at rtol 1e-12 to 3000 s (tests/reference.py), reduced on its last
300 s by the same correction and 1/w1^2 fit as the package (recovery/events.py) - at
3000 s w1 is 15x its 200 s value, so by the error law (converge.py, p = 2) the reduction
error is ~1/200 of the 200 s estimate's. The plain tail mean of
``reference.long_run_asymptotes`` is not used: dE_max(t) oscillates with an amplitude
~ m / w1 in alpha, so its mean is biased by ~(m / w1)^2 (row 70 at 1500 s: 0.0848 against
0.0840; the 3000 s mean is 0.08421). ``test_reference_values`` (slow) regenerates them.

Measured (30 random recovering torques, |T| 10-40 N m, alpha in (-90, 90) deg, against the
package's own 1600 s estimates, which agree with scipy where compared; the slow test
below): the stated bound held in every case, error / bound at most 0.43 (median 0.007) for
dE_max(inf), at most 0.27 (median 0.03) for t_s. 001 Table 2 rows: horizons 200 s (31.08,
40, 45, 50.5, 55), 400 s (50, 51, 60), 800 s (65), 1600 s (70); row 70 0.08401 N m
(scipy 0.084013), at 200 s it reads 0.0522.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.physics.states import flat_spin
from flatspin_jax.recovery.converge import (
    ERROR_ORDER,
    WINDOW_CENTRE,
    converged_metrics,
    error_bound,
    evaluate_converged,
)
from flatspin_jax.recovery.events import recovery_metrics

try:  # works whether or not tests/ becomes a package
    from . import reference as ref
except ImportError:
    import reference as ref

CRAFT = Spacecraft(200.0, 300.0, 400.0)
OMEGA0 = flat_spin(spin_rpm=5.0)

#: -alpha [deg] -> (dE_max(inf) [N m], t_s [s]) of 16 N m at -alpha (module docstring).
REF_3000 = {
    31.08: (18.514413, 14.507123),
    40.0: (8.761055, 18.149793),
    45.0: (3.634004, 21.521520),
    50.0: (1.166376, 25.133309),
    50.5: (1.130107, 25.444974),
    51.0: (1.127539, 25.743187),
    55.0: (1.906351, 27.710875),
    60.0: (2.997249, 30.003239),
    65.0: (2.092281, 34.238819),
    70.0: (0.0840134, 43.438510),
}


def polar16(alpha):
    """(T1, T2) [N m] = 16 (cos, -sin) alpha (001 Table 2)."""
    a = math.radians(alpha)
    return (16.0 * math.cos(a), -16.0 * math.sin(a))


def reduced_long_run(T, t_end=3000.0, frac=0.1, samples=400_001):
    """(dE_max(inf), t_s) of a scipy DOP853 run (rtol 1e-12) by the package's reduction
    (recovery/events.py) written out in numpy on its last ``frac`` of ``t_end`` [s]."""
    from scipy.integrate import solve_ivp

    A, B, C = ref.PAPER_INERTIA
    Tq = list(T) + [0.0] * (3 - len(T))
    sol = solve_ivp(ref.euler_rhs, (0.0, t_end), ref.flat_spin_state(5.0), method="DOP853",
                    rtol=ref.RTOL, atol=ref.ATOL, args=(A, B, C, *Tq), dense_output=True)
    t = np.linspace(t_end * (1 - frac), t_end, samples)
    y = sol.sol(t)
    w1, w2, w3 = y
    m = np.array(Tq) / np.array(ref.PAPER_INERTIA)
    al = np.sqrt(2 * A * ref.dE_max(ref.PAPER_INERTIA, y.T) / (B * C))
    dEc = B * C / (2 * A) * (al + (m[1] * w3 - m[2] * w2) / (al * w1)) ** 2
    x = 1 / w1**2
    slope = np.sum((x - x.mean()) * dEc) / np.sum((x - x.mean()) ** 2)
    k1, k2, k3 = (C - B) / A, (C - A) / B, (B - A) / C
    d1 = k1 * (k2 * w3**2 - k3 * w2**2) / (4 * k2 * k3 * w1)
    return dEc.mean() - slope * x.mean(), np.mean((t - (w1 - d1) / m[0])[-samples // 3:])


def test_bound_is_exact_for_the_error_law():
    # E(T) = E_inf + K / (c T - t_s)^p: (1) of converge.py gives |e(T)| exactly, and the
    # second (three-horizon) term the same; the floor adds on.
    ts, K, E_inf = 20.0, 3.0, 1.5
    E = {T: E_inf + K / (WINDOW_CENTRE * T - ts) ** ERROR_ORDER for T in (100.0, 200.0, 400.0)}
    b = error_bound(E[400.0], E[200.0], 400.0, 200.0, ts, value_prev2=E[100.0],
                    t_end_prev2=100.0)
    assert b == pytest.approx(E[400.0] - E_inf, rel=1e-12)
    assert error_bound(E[400.0], E[200.0], 400.0, 200.0, ts, floor=0.5) == pytest.approx(
        E[400.0] - E_inf + 0.5, rel=1e-12)


def test_bound_catches_a_coincidence_and_refuses_without_history():
    # E(T') equal to E(T) by chance: (1) alone says 0, the earlier pair does not.
    b1 = error_bound(2.0, 2.0, 400.0, 200.0, 20.0)
    b3 = error_bound(2.0, 2.0, 400.0, 200.0, 20.0, value_prev2=2.1, t_end_prev2=100.0)
    r1 = ((WINDOW_CENTRE * 200 - 20) / (WINDOW_CENTRE * 400 - 20)) ** ERROR_ORDER
    r2 = ((WINDOW_CENTRE * 100 - 20) / (WINDOW_CENTRE * 200 - 20)) ** ERROR_ORDER
    assert b1 == 0.0 and b3 == pytest.approx(r1 * 0.1 * r2 / (1 - r2), rel=1e-12)
    # the earlier window before the secular line, or an earlier estimate missing: +inf
    assert error_bound(2.0, 2.1, 200.0, 100.0, 90.0) == math.inf
    assert error_bound(2.0, math.nan, 200.0, 100.0, 20.0) == math.inf
    assert math.isnan(error_bound(math.nan, 2.0, 200.0, 100.0, 20.0))


@pytest.fixture(scope="module")
def rows():
    """Rows 31.08, 45, 65, 70 of 001 Table 2 and T = (10, 0) N m (below T*: no crossing
    ever) in one batch, capped at 400 s (two compiled step buffers; rows 65 and 70 converge
    at 800 and 1600 s: slow test below)."""
    T = np.array([polar16(a) for a in (31.08, 45.0, 65.0, 70.0)] + [(10.0, 0.0)])
    return evaluate_converged(CRAFT, OMEGA0, T, t_cap=400.0)


def test_table2_rows_converge_where_needed(rows):
    # the fast rows converge at the first horizon; the slow rows 65 and 70 grow to the cap,
    # flagged, their bound still holding and their value within 1 % of the limit (row 70:
    # 0.0839 at 400 s against 0.0522 at 200 s), as is the no-crossing case (NaN)
    assert list(rows.t_end_used) == [200.0, 200.0, 400.0, 400.0, 400.0]
    assert list(rows.converged) == [True, True, False, False, False]
    for i, a in enumerate((31.08, 45.0, 65.0, 70.0)):
        dE, ts = REF_3000[a]
        err = abs(rows.dE_max_final[i] - dE)
        assert err <= 0.01 * dE, (a, rows.dE_max_final[i], dE)
        assert err <= rows.dE_max_final_bound[i], (a, err, rows.dE_max_final_bound[i])
        assert abs(rows.t_s[i] - ts) <= rows.t_s_bound[i], (a, rows.t_s[i], ts)
        if rows.converged[i]:
            assert rows.dE_max_final_bound[i] <= max(1e-3 * dE, 1e-4)


def test_no_crossing_is_nan_not_unconverged(rows):
    m = rows.evaluation.metrics
    assert not m.recovered[4] and m.ok[4]
    assert np.isnan(rows.dE_max_final[4]) and np.isnan(rows.t_s[4])
    assert np.isnan(rows.dE_max_final_bound[4]) and np.isnan(rows.t_s_bound[4])
    # the fixed 200 s estimate of row 70 is far off; the grown one is not
    assert abs(rows.evaluation.metrics.dE_max_final[3] / REF_3000[70.0][0] - 1) < 0.01


def test_single_case_is_the_metrics_of_its_horizon():
    # T = (10, -10) N m (001 Table 1 green) converges at 200 s: its metrics are those of
    # recovery_metrics at 200 s, bit for bit (what the gradient goes through, slow test)
    T0 = jnp.array([10.0, -10.0, 0.0])
    c = converged_metrics(CRAFT, OMEGA0, T0)
    assert bool(c.converged) and float(c.t_end_used) == 200.0
    assert float(c.dE_max_final) == pytest.approx(4.8753, abs=2e-4)  # 001 Table 1
    m = recovery_metrics(CRAFT, OMEGA0, T0, t_end=200.0)
    assert float(c.dE_max_final) == float(m.dE_max_final)
    assert float(c.t_s) == float(m.t_s)
    assert 0 < float(c.dE_max_final_bound) <= 1e-3 * float(c.dE_max_final)


@pytest.mark.slow
def test_single_case_is_differentiable_at_its_horizon():
    # the gradient of the converged dE_max(inf) is that of recovery_metrics at the horizon
    # chosen (the same compiled function; ~25 s of reverse-mode compilation)
    T0 = jnp.array([10.0, -10.0, 0.0])

    def conv(T):
        return converged_metrics(CRAFT, OMEGA0, T).dE_max_final

    g = jax.grad(conv)(T0)
    g200 = jax.grad(lambda T: recovery_metrics(CRAFT, OMEGA0, T, t_end=200.0)
                    .dE_max_final)(T0)
    assert np.all(np.isfinite(np.asarray(g)))
    np.testing.assert_allclose(np.asarray(g), np.asarray(g200), rtol=1e-12, atol=1e-12)


def test_invalid_inputs():
    with pytest.raises(ValueError, match="t_cap"):
        evaluate_converged(CRAFT, OMEGA0, [(10.0, -10.0)], t_end=200.0, t_cap=100.0)
    with pytest.raises(ValueError, match="rtol"):
        converged_metrics(CRAFT, OMEGA0, jnp.array([10.0, -10.0, 0.0]), rtol=0.0)


@pytest.mark.slow
def test_table2_all_rows_within_one_percent():
    alphas = (31.08, 40.0, 45.0, 50.0, 50.5, 51.0, 55.0, 60.0, 65.0, 70.0)
    r = evaluate_converged(CRAFT, OMEGA0, np.array([polar16(a) for a in alphas]))
    assert r.converged.all()
    assert list(r.t_end_used) == [200.0, 200.0, 200.0, 400.0, 200.0, 400.0, 200.0, 400.0,
                                  800.0, 1600.0]
    for i, a in enumerate(alphas):
        if a in REF_3000:
            dE, ts = REF_3000[a]
            assert abs(r.dE_max_final[i] - dE) <= min(0.01 * dE, r.dE_max_final_bound[i])
            assert abs(r.t_s[i] - ts) <= r.t_s_bound[i]


@pytest.mark.slow
def test_bound_on_random_torques():
    # 30 random recovering torques against the package's 1600 s estimates (which carry their
    # own floors, converge.py, added to the allowance); cap 800 s so that the reference is
    # never the horizon itself.
    import diffrax

    from flatspin_jax.recovery.converge import RESOLUTION, T_S_RESOLUTION, numerical_floor
    from flatspin_jax.recovery.evaluate import evaluate
    from flatspin_jax.recovery.simulate import SolverOptions

    rng = np.random.default_rng(11)
    mag, ang = rng.uniform(10, 40, 40), np.radians(rng.uniform(-90, 90, 40))
    T = np.stack([mag * np.cos(ang), mag * np.sin(ang)], -1)
    refe = evaluate(CRAFT, OMEGA0, T, t_end=1600.0,
                    options=SolverOptions(adjoint=diffrax.ForwardMode(), max_steps=2**19))
    rec = np.asarray(refe.metrics.recovered)
    T = T[rec][:30]
    dE_ref = np.asarray(refe.metrics.dE_max_final)[rec][:30]
    ts_ref = np.asarray(refe.metrics.t_s)[rec][:30]
    r = evaluate_converged(CRAFT, OMEGA0, T, t_cap=800.0)
    fin = np.isfinite(r.dE_max_final_bound) & np.isfinite(r.t_s_bound)
    assert fin.sum() >= 25
    slack = numerical_floor(200.0, T[:, 0], 1600.0, ts_ref) + RESOLUTION * np.abs(dE_ref)
    err = np.abs(r.dE_max_final - dE_ref)
    assert np.all(err[fin] <= r.dE_max_final_bound[fin] + slack[fin])
    assert np.all(np.abs(r.t_s - ts_ref)[fin] <= r.t_s_bound[fin] + T_S_RESOLUTION)


@pytest.mark.slow
@pytest.mark.parametrize("alpha", sorted(REF_3000))
def test_reference_values(alpha):
    # regenerates REF_3000 (~1-2 min per row)
    dE, ts = reduced_long_run(polar16(alpha))
    assert dE == pytest.approx(REF_3000[alpha][0], abs=2e-6)
    assert ts == pytest.approx(REF_3000[alpha][1], abs=2e-6)
