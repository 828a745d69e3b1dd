"""Units and the papers' named constants, defined once for the whole package.

The papers' example spacecraft: A, B, C = 200, 300, 400 kg m^2 (000 eq. 23; 001 names the
same craft for all its simulations) in a pure flat spin (001 eqs. 5a-c) of 5 rpm about the
major axis z. Every default of the command line, the
design job, the studies and the reproduction refers to these names.
"""

from __future__ import annotations

import math

__all__ = ["PAPER_INERTIA", "PAPER_SPIN_RPM", "G0", "RPM", "rpm_to_rad_s", "rad_s_to_rpm",
           "positive_quantity"]

#: The papers' principal moments of inertia A < B < C [kg m^2] (000 eq. 23).
PAPER_INERTIA = (200.0, 300.0, 400.0)
#: The papers' flat-spin rate about +z [rpm] (000, text after eq. 23; 001 Fig. 3 caption).
PAPER_SPIN_RPM = 5.0
#: Standard gravity [m/s^2], for the propellant mass m = F t / (Isp g0).
G0 = 9.80665
#: One revolution per minute in rad/s.
RPM = 2.0 * math.pi / 60.0


def rpm_to_rad_s(rpm):
    """Revolutions per minute to rad/s (works on floats and arrays)."""
    return rpm * RPM


def rad_s_to_rpm(rate):
    """rad/s to revolutions per minute (works on floats and arrays)."""
    return rate / RPM


def positive_quantity(value, name: str, unit: str) -> float:
    """``value`` as a float if it is a finite number > 0; else ValueError naming ``name``
    and its ``unit`` (e.g. "s", "N m")."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number [{unit}], got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be positive and finite [{unit}], got {value!r}")
    return v
