"""Initial states (rates in the body frame, rad/s) for a flat-spin recovery.

* :func:`flat_spin` - pure spin about the major axis, +z or -z (000 Figs. 9-10, 001 eq. 5);
* :func:`nutated_state` - the same angular momentum H0 with a nutation angle nu about z
  and any nutation phase; phases 0/180/90/270 deg are the cases A/B/C/D of 000 Fig. 7 and
  eqs. (29)-(32);
* :func:`explicit_state` - any (w1, w2, w3), validated.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from ..programs import device_array
from .body import Spacecraft
from .units import rpm_to_rad_s

__all__ = ["flat_spin", "nutated_state", "nutated_states", "nutation_case", "explicit_state",
           "NUTATION_CASES"]

#: Nutation phase [deg] of 000 Fig. 7's cases: A, B have w10 = 0 (w20 > 0, < 0);
#: C, D have w20 = 0 (w10 > 0, < 0).
NUTATION_CASES = {"A": 0.0, "B": 180.0, "C": 90.0, "D": 270.0}


def _check_rate(name, value):
    if isinstance(value, jax.core.Tracer):
        return
    if isinstance(value, (bool, str, bytes)) or value is None:
        # float(True) == 1.0 and float("5") == 5.0: a flag or a text is not a rate.
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value}")
    if v <= 0:
        raise ValueError(f"{name} must be positive, got {value}")


def flat_spin(*, spin_rpm: float | None = None, spin_rad_s=None, axis: int = +1) -> Array:
    """Pure flat spin omega0 = (0, 0, +-Omega0) [rad/s] (000 Figs. 9-10, 001 eq. 5).

    Give exactly one of ``spin_rpm`` [rev/min] or ``spin_rad_s`` [rad/s] (positive);
    ``axis=+1`` spins about +z, ``axis=-1`` about -z.
    """
    if (spin_rpm is None) == (spin_rad_s is None):
        raise ValueError("give exactly one of spin_rpm or spin_rad_s")
    if axis not in (+1, -1):
        raise ValueError(f"axis must be +1 or -1, got {axis}")
    if spin_rpm is not None:
        _check_rate("spin_rpm", spin_rpm)
        rate = rpm_to_rad_s(spin_rpm)
    else:
        _check_rate("spin_rad_s", spin_rad_s)
        rate = spin_rad_s
    # host values in numpy (programs.device_array: no compiled program per operation)
    xp = jnp if isinstance(rate, jax.core.Tracer) else np
    rate = xp.asarray(rate, dtype=jnp.result_type(float))
    zero = xp.zeros_like(rate)
    return device_array(xp.stack([zero, zero, axis * rate]))


def nutated_state(craft: Spacecraft, H0, nu, phase) -> Array:
    """State with angular momentum H0 [N m s], nutation nu [rad] about +z, phase [rad].

    ``nu`` is the *maximum* nutation angle of the torque-free motion (000 Table 1's
    nu_MAX), the angle between H and z at phases 0 and 180 deg; at other phases the
    instantaneous angle is smaller (case C/D of 000 Table 1 at nu_MAX = 20 deg: 11.4 deg).

    The energy is fixed by (H0, nu) through 000 eq. (30a),
    E0 = H0^2/2 (sin^2 nu / B + cos^2 nu / C), i.e. by dE_min = E0 - H0^2/2C. The torque-free
    polhode about z at that energy projects on (w1, w2) as the ellipse
    k2 w1^2 + k1 w2^2 = 2C dE_min/(AB) (001 eq. 20c); the phase places the state on it:
    w1 = r1 sin(phase), w2 = r2 cos(phase), w3 = +sqrt(H0^2 - A^2 w1^2 - B^2 w2^2)/C.
    Phase 0 / 180 deg reproduce 000 eqs. (29) (cases A / B), 90 / 270 deg eqs. (32)
    (cases C / D).
    """
    c = craft
    H0 = jnp.asarray(H0, dtype=jnp.result_type(c.A, float))  # strong dtype: no recompile
    s2 = jnp.sin(nu) ** 2
    dE_min = 0.5 * H0**2 * s2 * (1.0 / c.B - 1.0 / c.C)
    rho2 = 2.0 * c.C * dE_min / (c.A * c.B)
    r1 = jnp.sqrt(rho2 / c.k2)
    r2 = jnp.sqrt(rho2 / c.k1)
    w1 = r1 * jnp.sin(phase)
    w2 = r2 * jnp.cos(phase)
    w3 = jnp.sqrt(jnp.maximum(H0**2 - (c.A * w1) ** 2 - (c.B * w2) ** 2, 0.0)) / c.C
    return jnp.stack([w1, w2, w3])


@jax.jit
def nutated_states(craft: Spacecraft, H0, nu, phase) -> Array:
    """:func:`nutated_state` of a batch, (N, 3) [rad/s]: ``craft`` with (N,) leaves,
    ``nu`` [rad] and ``phase`` [rad] (N,) each, one ``H0`` [N m s]. One compiled program
    per batch size (the samplers of design/robust.py and design/monte_carlo.py call it,
    instead of running the formula op by op)."""
    return jax.vmap(nutated_state, in_axes=(0, None, 0, 0))(craft, H0, nu, phase)


def nutation_case(craft: Spacecraft, H0, nu_deg: float, case: str) -> Array:
    """000 Table 1 initial state: case 'A', 'B', 'C' or 'D' at nutation nu_deg [deg]."""
    key = case.upper()
    if key not in NUTATION_CASES:
        raise ValueError(f"nutation case must be one of A, B, C, D, got {case!r}")
    if not 0.0 <= float(nu_deg) < 90.0:
        raise ValueError(f"nutation angle must lie in [0, 90) deg, got {nu_deg}")
    w = nutated_state(craft, H0, math.radians(nu_deg), math.radians(NUTATION_CASES[key]))
    # sin(pi), cos(pi/2) are ~1e-17, not 0: make the paper's exact zeros exact.
    zero_axis = 0 if key in "AB" else 1
    return w.at[zero_axis].set(0.0)


def explicit_state(omega: ArrayLike) -> Array:
    """Validate and return an explicit (w1, w2, w3) [rad/s]: three finite, not all zero."""
    if isinstance(omega, (str, bytes)) or jnp.asarray(omega).dtype == bool:
        raise ValueError(f"omega0 must be three numbers [rad/s], got {omega!r}")
    w = jnp.asarray(omega, dtype=jnp.result_type(float))
    if w.shape != (3,):
        raise ValueError(f"omega0 needs exactly three components (w1, w2, w3), got shape {w.shape}")
    if not bool(jnp.all(jnp.isfinite(w))):
        raise ValueError(f"omega0 must be finite, got {w.tolist()}")
    if not bool(jnp.any(w != 0)):
        raise ValueError("omega0 is zero: there is no spin to recover")
    return w
