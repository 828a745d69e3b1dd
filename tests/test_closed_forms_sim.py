"""Simulations against closed forms: the first integrals of single-axis torques (000 eq. 9-10,
001 eqs. 21-22, 38-40), torque-free invariants, and the critical torque T1* (000 eqs. 19-27)
separating recovery from none for several inertias and nutated initial states.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flatspin_jax.physics.body import Spacecraft, delta_E_max, delta_E_sep, energy, h_squared
from flatspin_jax.physics.states import flat_spin, nutation_case
from flatspin_jax.recovery.classify import motion_name
from flatspin_jax.recovery.events import recovery_metrics
from flatspin_jax.recovery.simulate import SolverOptions, simulate

try:  # works whether or not tests/ becomes a package
    from . import reference as ref
except ImportError:
    import reference as ref

PAPER = (200.0, 300.0, 400.0)
CRAFT = Spacecraft(*PAPER)
OMEGA0 = flat_spin(spin_rpm=5.0)
SPIN = ref.rpm(5.0)  # Omega0 [rad/s]

#: Default rtol = 1e-10 lets dE_max of a T1-only run drift by 1.2e-9 relative over 200 s
#: (T1 = 16.2203 N m; 8.9e-9 at 40 N m): the 1e-9 checks use these tighter options
#: (drift 7e-12). One module-level instance, so simulate compiles once for it.
TIGHT = SolverOptions(rtol=1e-12, atol=1e-14)


def torque(T) -> jax.Array:
    return jnp.asarray([float(v) for v in T], dtype=jnp.float64)


def saved_steps(traj):
    n = int(traj.n_steps) + 1
    return np.asarray(traj.ts[:n]), np.asarray(traj.ys[:n])


# -- single-axis first integrals ---------------------------------------------------------------


@pytest.mark.parametrize("T1", [16.2203, 25.0])
def test_T1_only_dE_max_constant(T1):
    # 000 eq. (10b) / 001 eq. (22a) with m2 = 0: dE_max is a first integral.
    traj = simulate(CRAFT, OMEGA0, torque((T1, 0.0, 0.0)), options=TIGHT)
    assert bool(traj.ok)
    _, ys = saved_steps(traj)
    d = np.asarray(delta_E_max(CRAFT, ys))
    np.testing.assert_allclose(d, d[0], rtol=1e-9, atol=0)


@pytest.mark.parametrize("T2", [10.0, -20.0])
def test_T2_only_dE_sep_constant(T2):
    # 001 eq. (21b) with m1 = m3 = 0: dE_sep is a first integral (periodic about z).
    traj = simulate(CRAFT, OMEGA0, torque((0.0, T2, 0.0)))
    assert bool(traj.ok)
    _, ys = saved_steps(traj)
    d = np.asarray(delta_E_sep(CRAFT, ys))
    np.testing.assert_allclose(d, d[0], rtol=1e-10, atol=0)
    assert np.all(ys[:, 2] > 0)  # w3 never changes sign (001 sec. 3.2)


_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_N_NODES = 8 * (SolverOptions().max_steps + 1)  # fixed shape: one compile


@eqx.filter_jit
def _evaluate_many(traj, ts):
    return jax.vmap(traj.evaluate)(ts)


def turning_angle(traj, t_extra: float):
    """u(t) = int_0^t w1 dt (001 eq. 36c) at the saved steps and at ``t_extra``, by 8-point
    Gauss-Legendre on each step of the dense output (exact for its degree-7 pieces)."""
    ts, _ = saved_steps(traj)
    i = int(np.searchsorted(ts, t_extra)) - 1  # last saved step before t_extra
    a = np.concatenate([ts[:-1], [ts[i]]])
    b = np.concatenate([ts[1:], [t_extra]])
    nodes = (0.5 * (a + b))[:, None] + (0.5 * (b - a))[:, None] * _GL_X[None, :]
    flat = np.zeros(_N_NODES)
    flat[: nodes.size] = nodes.ravel()
    w1 = np.asarray(_evaluate_many(traj, jnp.asarray(flat))[: nodes.size, 0]).reshape(nodes.shape)
    panels = 0.5 * (b - a) * (w1 @ _GL_W)
    u_steps = np.concatenate([[0.0], np.cumsum(panels[:-1])])
    return u_steps, u_steps[i] + panels[-1]


def u_star(inertia, T1, spin):
    """001 eq. (40): u* = Omega0^2 k1 / (2 m1 k3) [rad]."""
    A, B, C = inertia
    k1, k3 = (C - B) / A, (B - A) / C
    return spin**2 * k1 / (2.0 * (T1 / A) * k3)


@pytest.mark.parametrize("T1", [16.2203, 25.0])
def test_T1_only_dE_sep_linear_in_turning_angle(T1):
    # 001 eq. (38b): dE_sep(u) = dE_sep(0) - (AC/B) k3 m1 u; crossing at u* (eq. 40).
    A, B, C = PAPER
    k3, m1 = (B - A) / C, T1 / A
    T = torque((T1, 0.0, 0.0))
    traj = simulate(CRAFT, OMEGA0, T)
    m = recovery_metrics(CRAFT, OMEGA0, T)
    assert bool(traj.ok) and bool(m.recovered)
    _, ys = saved_steps(traj)
    u, u_sep = turning_angle(traj, float(m.t_sep))
    d = np.asarray(delta_E_sep(CRAFT, ys))
    # Errors scale with the running |dE_sep| (-2e4 N m at 200 s for 25 N m).
    np.testing.assert_allclose(d, d[0] - (A * C / B) * k3 * m1 * u, rtol=1e-10, atol=1e-9 * d[0])
    assert u_sep == pytest.approx(u_star(PAPER, T1, SPIN), rel=1e-9)


def test_turning_angle_reference():
    # The same through the independent scipy system augmented with u' = w1.
    T1 = 16.2203
    sol, t_sep = ref.turning_angle_run(PAPER, ref.flat_spin_state(), (T1, 0.0, 0.0))
    assert sol.sol(t_sep)[3] == pytest.approx(u_star(PAPER, T1, SPIN), rel=1e-9)
    m = recovery_metrics(CRAFT, OMEGA0, torque((T1, 0.0, 0.0)))
    assert float(m.t_sep) == pytest.approx(t_sep, abs=1e-6)


@pytest.mark.parametrize("case", ["A", "C"])
def test_torque_free_invariants(case):
    # E and H^2 (000 eq. 5) over 1000 s of free nutation about z (tight options; the default
    # rtol = 1e-10 drifts 6e-11).
    H0 = PAPER[2] * SPIN
    w0 = jnp.asarray(nutation_case(CRAFT, H0, 20.0, case), dtype=jnp.float64)
    traj = simulate(CRAFT, w0, torque((0.0, 0.0, 0.0)),
                    t_end=jnp.asarray(1000.0), options=TIGHT)
    assert bool(traj.ok)
    _, ys = saved_steps(traj)
    E, H2 = np.asarray(energy(CRAFT, ys)), np.asarray(h_squared(CRAFT, ys))
    np.testing.assert_allclose(E, E[0], rtol=1e-10, atol=0)
    np.testing.assert_allclose(H2, H2[0], rtol=1e-10, atol=0)
    assert float(ys[-1, 0] ** 2 + ys[-1, 1] ** 2) > 0  # it is really nutating


# -- critical torque T1* ------------------------------------------------------------------------

INERTIAS = [(200.0, 300.0, 400.0), (100.0, 250.0, 300.0), (300.0, 350.0, 500.0)]
STATES = [("flat", None), ("1A", 20.0), ("1B", 20.0), ("1C", 20.0), ("1D", 20.0),
          ("2A", 60.0), ("2B", 60.0), ("2C", 60.0)]


def _states(inertia, label, nu):
    """(library state, reference state) at H0 = C Omega0 (000 eqs. 29-32)."""
    craft = Spacecraft(*inertia)
    if nu is None:
        return flat_spin(spin_rpm=5.0), ref.flat_spin_state()
    H0 = inertia[2] * SPIN
    # nutation_case returns a weakly typed array: cast, or recovery_metrics retraces.
    w_lib = jnp.asarray(nutation_case(craft, H0, nu, label[1]), dtype=jnp.float64)
    return w_lib, ref.nutated_state(inertia, H0, nu, label[1])


@pytest.mark.parametrize("inertia", INERTIAS, ids=lambda v: "-".join(f"{x:g}" for x in v))
@pytest.mark.parametrize("label, nu", STATES, ids=[s[0] for s in STATES])
def test_critical_torque_separates(inertia, label, nu):
    craft = Spacecraft(*inertia)
    w_lib, w_ref = _states(inertia, label, nu)
    np.testing.assert_allclose(np.asarray(w_lib), w_ref, rtol=0, atol=1e-14)
    ct = ref.critical_torque_T1(inertia, w_ref)
    assert ct.endpoint == (label == "2A")  # u* = u0: w1' = 0 at t = 0 decides
    below = recovery_metrics(craft, w_lib, torque((0.995 * ct.T1, 0.0, 0.0)))
    above = recovery_metrics(craft, w_lib, torque((1.005 * ct.T1, 0.0, 0.0)))
    assert bool(below.ok) and bool(above.ok)
    assert motion_name(below) == "no_recovery"
    assert motion_name(above) == "fast_recovery"


#: 000 Table 1: T1* [N m] and u(w1 = 0) [deg]. The reference reproduces every T1* except
#: rows 2C/2D (ERRATA.md E-000-T1-CD: 3.701 printed, 3.6924 here; scipy simulation confirms
#: 3.692 < T1* < 3.6926), and the u* of rows 1C/1D (20.53 printed, 20.513) and 2C/2D
#: (6.367 printed, 6.353); their Omega_c^2 differ alike (0.05385 / 0.05377,
#: 0.03516 / 0.03510). Rows A/B match to all printed digits.
TABLE1_000 = {
    "flat": (16.22, 23.22), "1A": (18.98, 30.95), "1B": (11.47, 16.12),
    "1C": (14.12, 20.53), "1D": (14.12, 20.53), "2A": (15.83, 35.26),
    "2B": (2.245, 3.843), "2C": (3.701, 6.367), "2D": (3.701, 6.367),
}
TABLE1_000_OURS = {"1C": (14.1202, 20.513), "1D": (14.1202, 20.513),
                   "2C": (3.6924, 6.353), "2D": (3.6924, 6.353)}


@pytest.mark.parametrize("label", list(TABLE1_000))
def test_critical_torque_000_table1(label):
    nu = None if label == "flat" else (20.0 if label[0] == "1" else 60.0)
    w = ref.flat_spin_state() if nu is None else ref.nutated_state(PAPER, PAPER[2] * SPIN, nu,
                                                                  label[1])
    ct = ref.critical_torque_T1(PAPER, w)
    T_paper, u_paper = TABLE1_000[label]
    digits = 0.001 if T_paper < 10 else 0.01
    if label in ("2C", "2D"):
        T_ours, u_ours = TABLE1_000_OURS[label]
        assert ct.T1 == pytest.approx(T_ours, abs=1e-4)
        assert abs(ct.T1 - T_paper) > 5 * digits
    else:
        assert ct.T1 == pytest.approx(T_paper, abs=digits / 2 + 1e-9)
    u_deg = math.degrees(ct.u_star)
    if label in TABLE1_000_OURS:
        assert u_deg == pytest.approx(TABLE1_000_OURS[label][1], abs=1e-3)
        assert abs(u_deg - u_paper) > 0.01
    else:
        assert u_deg == pytest.approx(u_paper, abs=0.005 + 1e-9)


@pytest.mark.slow
def test_critical_torque_2C_by_simulation():
    # E-000-T1-CD: bisection on the scipy reference brackets T1* of case 2C at 3.692x.
    w = ref.nutated_state(PAPER, PAPER[2] * SPIN, 60.0, "C")
    assert math.isnan(ref.reference_events(PAPER, w, (3.692, 0, 0), t_end=300.0).t_sep)
    assert not math.isnan(ref.reference_events(PAPER, w, (3.6926, 0, 0), t_end=300.0).t_sep)
