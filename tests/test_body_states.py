"""Spacecraft coefficients, invariants, initial states and torque forms against the papers."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flatspin_jax.physics.body import (
    Spacecraft,
    delta_E_max,
    delta_E_min,
    delta_E_sep,
    energy,
    h_squared,
    nutation_angle_x,
    nutation_angle_z,
)
from flatspin_jax.physics.states import explicit_state, flat_spin, nutated_state, nutation_case
from flatspin_jax.physics.torque import constant_torque, polar_torque, torque_polar_angles

RPM5 = 5 * 2 * math.pi / 60


def test_coefficients_paper_craft(paper_craft):
    c = paper_craft
    # 000 eq. 3 and 001 eqs. 6b, 34 by hand for A, B, C = 200, 300, 400.
    assert float(c.k1) == pytest.approx(0.5)
    assert float(c.k2) == pytest.approx(2 / 3)
    assert float(c.k3) == pytest.approx(0.25)
    assert float(c.k_x) == pytest.approx(math.sqrt(2 / 3 * 0.25))
    assert float(c.k_n) == float(c.k_x)
    assert float(c.k_z) == pytest.approx(math.sqrt(0.5 * 2 / 3))
    assert float(c.I_ref) == pytest.approx(math.sqrt(100 * 200 * 300 * 400) / 100)


def test_invariants_flat_spin(paper_craft):
    # 000 eq. (24): H0 = 209.44 N m s, E0 = dE = 54.831 N m for 5 rpm about z.
    w = flat_spin(spin_rpm=5.0)
    assert float(jnp.sqrt(h_squared(paper_craft, w))) == pytest.approx(209.44, abs=0.005)
    assert float(energy(paper_craft, w)) == pytest.approx(54.831, abs=5e-4)
    assert float(delta_E_max(paper_craft, w)) == pytest.approx(54.831, abs=5e-4)
    assert float(delta_E_min(paper_craft, w)) == 0.0
    assert math.degrees(float(nutation_angle_x(paper_craft, w))) == pytest.approx(90.0)
    assert float(nutation_angle_z(paper_craft, w)) == 0.0


def test_delta_E_forms_agree_with_definitions(paper_craft):
    # 001 eqs. (20a-c): the sum-of-squares forms equal H^2/2I - E.
    rng = np.random.default_rng(0)
    c = paper_craft
    for w in rng.normal(size=(20, 3)):
        E, H2 = energy(c, w), h_squared(c, w)
        assert float(delta_E_max(c, w)) == pytest.approx(float(H2 / (2 * c.A) - E), rel=1e-12)
        assert float(delta_E_sep(c, w)) == pytest.approx(float(H2 / (2 * c.B) - E), rel=1e-9,
                                                         abs=1e-12)
        assert float(delta_E_min(c, w)) == pytest.approx(float(E - H2 / (2 * c.C)), rel=1e-12)


@pytest.mark.parametrize(
    "case, nu, expected",
    [  # 000 Table 1 columns w10, w20, w30 [rad/s]
        ("A", 20, (0, 0.2388, 0.4920)),
        ("B", 20, (0, -0.2388, 0.4920)),
        # Table 1 prints w10 = 0.2070, but its own eq. (32a) with its own E0 = 56.969 and
        # H0 = 209.44 gives 0.20679 (ERRATA.md E-000-T1-w10): test the derivable value.
        ("C", 20, (0.2068, 0, 0.5133)),
        ("D", 20, (-0.2068, 0, 0.5133)),
        ("A", 60, (0, 0.6046, 0.2618)),
        ("B", 60, (0, -0.6046, 0.2618)),
        ("C", 60, (0.5236, 0, 0.4534)),
        ("D", 60, (-0.5236, 0, 0.4534)),
    ],
)
def test_nutated_states_table1(paper_craft, case, nu, expected):
    w = nutation_case(paper_craft, 209.44, nu, case)
    np.testing.assert_allclose(np.asarray(w), expected, atol=6e-5)
    # Same H0 for all cases and E0 = 56.969 / 68.539 N m (000 Table 1, eq. 30).
    assert float(jnp.sqrt(h_squared(paper_craft, w))) == pytest.approx(209.44, rel=1e-12)
    assert float(energy(paper_craft, w)) == pytest.approx({20: 56.969, 60: 68.539}[nu], abs=5e-4)
    if case in "AB":  # 000 eq. (29a): nu is the angle of H from z
        assert math.degrees(float(nutation_angle_z(paper_craft, w))) == pytest.approx(nu)


def test_nutated_state_every_phase_keeps_H_and_E(paper_craft):
    phases = jnp.linspace(0, 2 * jnp.pi, 13)
    ws = jax.vmap(lambda p: nutated_state(paper_craft, 209.44, math.radians(20), p))(phases)
    np.testing.assert_allclose(np.asarray(jnp.sqrt(h_squared(paper_craft, ws))), 209.44,
                               rtol=1e-12)
    np.testing.assert_allclose(np.asarray(energy(paper_craft, ws)), 56.96941, rtol=1e-6)


def test_flat_spin_minus_z_and_units():
    np.testing.assert_allclose(np.asarray(flat_spin(spin_rpm=5.0, axis=-1)), (0, 0, -RPM5))
    np.testing.assert_allclose(np.asarray(flat_spin(spin_rad_s=RPM5)), (0, 0, RPM5))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"spin_rpm": 0.0}, "positive"),
        ({"spin_rpm": float("nan")}, "finite"),
        ({"spin_rpm": 5.0, "spin_rad_s": 1.0}, "exactly one"),
        ({"spin_rpm": 5.0, "axis": 2}, "axis"),
    ],
)
def test_flat_spin_rejects(kwargs, match):
    with pytest.raises(ValueError, match=match):
        flat_spin(**kwargs)


@pytest.mark.parametrize(
    "inertia, match",
    [
        ((300, 200, 400), "ordered"),
        ((200, 200, 400), "ordered"),
        ((100, 200, 400), "triangle"),
        ((-1, 200, 300), "positive"),
        ((float("nan"), 200, 300), "finite"),
        ((200, float("inf"), 300), "finite"),
        (("a", 200, 300), "real number"),
    ],
)
def test_spacecraft_rejects(inertia, match):
    with pytest.raises(ValueError, match=match):
        Spacecraft(*inertia)


def test_spacecraft_is_valid_inside_jit():
    f = jax.jit(lambda a, b, c: Spacecraft(a, b, c).is_valid())
    assert bool(f(200.0, 300.0, 400.0))
    assert not bool(f(300.0, 200.0, 400.0))
    assert not bool(f(100.0, 200.0, 400.0))


def test_explicit_state_rejects():
    with pytest.raises(ValueError, match="three"):
        explicit_state([1.0, 2.0])
    with pytest.raises(ValueError, match="zero"):
        explicit_state([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        explicit_state([0.0, float("nan"), 1.0])


def test_torque_forms():
    np.testing.assert_allclose(np.asarray(constant_torque([10.0, -10.0])), (10, -10, 0))
    with pytest.raises(ValueError, match="2 or 3"):
        constant_torque([1.0, 2.0, 3.0, 4.0])
    with pytest.raises(ValueError, match="finite"):
        constant_torque([1.0, float("inf")])
    # 001 Table 2 row -alpha = 45 deg: (11.31, -11.31) N m.
    T = polar_torque(16.0, math.radians(-45.0))
    np.testing.assert_allclose(np.asarray(T), (11.3137, -11.3137, 0), atol=1e-4)
    mag, alpha, elev = torque_polar_angles(polar_torque(16.0, -0.7, 0.2))
    np.testing.assert_allclose([float(mag), float(alpha), float(elev)], [16.0, -0.7, 0.2])


# -- property tests ------------------------------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_pos = st.floats(min_value=1.0, max_value=1e4, allow_nan=False)
_rate = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False)


@st.composite
def _craft_and_state(draw):
    a = draw(_pos)
    b = a * draw(st.floats(min_value=1.01, max_value=3.0))
    c = draw(st.floats(min_value=b * 1.001, max_value=(a + b)))
    w = [draw(_rate) for _ in range(3)]
    return Spacecraft(a, b, c), np.asarray(w)


@settings(max_examples=60, deadline=None)
@given(_craft_and_state())
def test_property_energy_deficits(cs):
    """For any realisable craft and state: dE_min >= 0, dE_max >= 0, their sum equals
    H^2/2A - H^2/2C, and the polar identities of 001 eq. (20) hold."""
    craft, w = cs
    E, H2 = float(energy(craft, w)), float(h_squared(craft, w))
    d_max, d_min, d_sep = (float(f(craft, w)) for f in (delta_E_max, delta_E_min, delta_E_sep))
    scale = max(H2 / float(craft.A), 1e-12)
    assert d_max >= -1e-12 * scale and d_min >= -1e-12 * scale
    assert d_max + d_min == pytest.approx(H2 / (2 * float(craft.A)) - H2 / (2 * float(craft.C)),
                                          rel=1e-9, abs=1e-9 * scale)
    assert d_sep == pytest.approx(H2 / (2 * float(craft.B)) - E, rel=1e-9, abs=1e-9 * scale)
    # The nutation angle about x lies in [0, pi] and is 0 only for a spin about +x.
    nu = float(nutation_angle_x(craft, w))
    assert 0.0 <= nu <= math.pi


@settings(max_examples=40, deadline=None)
@given(st.floats(min_value=0.0, max_value=85.0), st.floats(min_value=0.0, max_value=360.0))
def test_property_nutated_state_keeps_H0_and_E0(nu_deg, phase_deg):
    craft = Spacecraft(200.0, 300.0, 400.0)
    w = nutated_state(craft, 209.44, math.radians(nu_deg), math.radians(phase_deg))
    s2 = math.sin(math.radians(nu_deg)) ** 2
    E0 = 0.5 * 209.44**2 * (s2 / 300.0 + (1 - s2) / 400.0)  # 000 eq. (30a)
    assert float(jnp.sqrt(h_squared(craft, w))) == pytest.approx(209.44, rel=1e-10)
    assert float(energy(craft, w)) == pytest.approx(E0, rel=1e-10)
