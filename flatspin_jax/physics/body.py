"""The rigid spacecraft: principal inertias, inertia coefficients and the invariants.

Notation follows the two seed papers (000 = Janssens & van der Ha 2014, torque on the
minor axis; 001 = Janssens & van der Ha, equatorial torque):

* principal inertias A < B < C [kg m^2] about the body axes x (minor), y, z (major);
* rates omega = (w1, w2, w3) [rad/s] in the principal body frame.

Every function here takes *one* state and works unchanged under ``jax.jit``,
``jax.vmap`` and ``jax.grad``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..programs import device_array
from .units import PAPER_INERTIA

__all__ = [
    "Spacecraft",
    "energy",
    "h_squared",
    "delta_E_max",
    "delta_E_sep",
    "delta_E_min",
    "nutation_angle_x",
    "nutation_angle_z",
    "coast_nutation_angle",
    "angular_momentum",
]


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _as_float(x):
    if isinstance(x, jax.core.Tracer):
        return x
    if isinstance(x, (str, bytes, bool)):
        raise ValueError(f"inertia must be a real number [kg m^2], got {x!r}")
    if isinstance(x, (int, float)):
        # Strongly typed: Python and numpy floats then share one compiled function.
        return device_array(x, jnp.result_type(float))
    try:
        # numpy arrays placed, not converted by a program (programs.device_array)
        x = device_array(x) if isinstance(x, (np.ndarray, np.generic)) else jnp.asarray(x)
    except TypeError as err:
        raise ValueError(f"inertia must be a real number [kg m^2], got {x!r}") from err
    if x.dtype == bool or not jnp.issubdtype(x.dtype, jnp.number):
        raise ValueError(f"inertia must be a real number [kg m^2], got {x!r}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        # Integers would truncate under jnp arithmetic; promote to the default float.
        x = x.astype(jnp.result_type(float))
    return x


def _inertia_range(dtype) -> tuple[float, float]:
    """Inertias [kg m^2] whose invariants stay representable in ``dtype``.

    The invariants multiply up to two inertias and two rates (H^2 = sum (I_j w_j)^2, the
    energy differences of 000 eq. 10); keeping each inertia within the fourth root of the
    dtype's range (float64: 1.2e-77 .. 1.2e77, float32: 3.3e-10 .. 4.3e9) leaves the other
    half of the exponent range for the rates, so nothing overflows to inf or flushes to 0
    silently. Real craft lie far inside either interval.
    """
    fi = jnp.finfo(dtype)
    return float(fi.tiny) ** 0.25, float(fi.max) ** 0.25


class Spacecraft(eqx.Module):
    """Principal moments of inertia A < B < C [kg m^2] (000 eq. 2, 001 eq. 2).

    A pytree: pass it through ``jit``, ``vmap`` (batch the leaves) and ``grad`` (the
    derivative comes back as a ``Spacecraft`` of partials).

    When constructed from concrete numbers the values are validated: finite, positive,
    strictly ordered A < B < C (the flat-spin analyses need a distinct minor, intermediate
    and major axis) and physically realisable (triangle inequality C <= A + B). Inside
    ``jit`` with traced values no check can raise; use :meth:`is_valid` to flag lanes.
    """

    A: Float[Array, ""]
    B: Float[Array, ""]
    C: Float[Array, ""]

    def __init__(self, A: ArrayLike, B: ArrayLike, C: ArrayLike):
        self.A, self.B, self.C = (_as_float(v) for v in (A, B, C))

    def __check_init__(self):
        leaves = (self.A, self.B, self.C)
        if not all(_is_concrete(v) for v in leaves):
            return
        # Batched spacecraft (a leading axis for vmap) are checked elementwise, in numpy
        # (the same values; as jnp operations they cost ~30 ms of dispatch per craft).
        a, b, c = (np.asarray(v) for v in leaves)
        for name, v in (("A", a), ("B", b), ("C", c)):
            if not bool(np.all(np.isfinite(v))):
                raise ValueError(f"inertia {name} must be finite, got {v}")
            if not bool(np.all(v > 0)):
                raise ValueError(f"inertia {name} must be positive [kg m^2], got {v}")
            lo, hi = _inertia_range(v.dtype)
            if not bool(np.all((v >= lo) & (v <= hi))):
                raise ValueError(
                    f"inertia {name} = {v} kg m^2 is outside the range [{lo:.1e}, {hi:.1e}] "
                    f"that {v.dtype} can carry through the invariants (H^2 = (C w)^2 and "
                    "products of two inertias and two rates would overflow or underflow)"
                )
        if not bool(np.all((a < b) & (b < c))):
            raise ValueError(
                f"principal inertias must be strictly ordered A < B < C, got A={a}, B={b}, C={c}"
            )
        if not bool(np.all(c <= a + b)):
            raise ValueError(
                f"inertias violate the triangle inequality C <= A + B (not a rigid body): "
                f"A={a}, B={b}, C={c}"
            )

    # -- validity inside jit -------------------------------------------------------------
    def is_valid(self) -> Array:
        """Boolean (traceable): finite, positive, A < B < C and C <= A + B."""
        a, b, c = self.A, self.B, self.C
        finite = jnp.isfinite(a) & jnp.isfinite(b) & jnp.isfinite(c)
        return finite & (a > 0) & (a < b) & (b < c) & (c <= a + b)

    @property
    def inertia(self) -> Float[Array, "3"]:
        """(A, B, C) as an array [kg m^2]."""
        return jnp.stack([self.A, self.B, self.C], axis=-1)

    # -- inertia coefficients ------------------------------------------------------------
    @property
    def k1(self):
        """k1 = (C - B)/A [-] (000 eq. 3a, 001 eq. 3a)."""
        return (self.C - self.B) / self.A

    @property
    def k2(self):
        """k2 = (C - A)/B [-] (000 eq. 3b)."""
        return (self.C - self.A) / self.B

    @property
    def k3(self):
        """k3 = (B - A)/C [-] (000 eq. 3c)."""
        return (self.B - self.A) / self.C

    @property
    def k_x(self):
        """sqrt(k2 k3): nutation/spin frequency ratio about the minor axis x [-].

        This is ``k`` of 000 eq. (14b) and ``k_n`` of 001 eq. (34).
        """
        return jnp.sqrt(self.k2 * self.k3)

    @property
    def k_n(self):
        """Alias of :attr:`k_x` under its 001 eq. (34) name."""
        return self.k_x

    @property
    def k_z(self):
        """sqrt(k1 k2): flat-spin nutation/spin frequency ratio about z [-] (001 eq. 6b)."""
        return jnp.sqrt(self.k1 * self.k2)

    @property
    def I_ref(self):
        """Reference inertia I_ref = k BC/(C - B) [kg m^2] (000 eq. 21)."""
        a, b, c = self.A, self.B, self.C
        return jnp.sqrt((b - a) * (c - a) * b * c) / (c - b)

    def normalized_torque(self, torque: ArrayLike) -> Array:
        """m_j = T_j / I_j [rad/s^2] (000 eq. 4 calls them t_j, 001 eq. 4 m_j)."""
        return jnp.asarray(torque) / self.inertia

    @classmethod
    def paper(cls) -> "Spacecraft":
        """The papers' example craft A, B, C = 200, 300, 400 kg m^2 (000 eq. 23)."""
        return cls(*PAPER_INERTIA)


# -- invariants of torque-free motion (functions of one state) ---------------------------


def angular_momentum(craft: Spacecraft, omega: ArrayLike) -> Array:
    """Body-frame angular momentum h = (A w1, B w2, C w3) [N m s]."""
    return craft.inertia * jnp.asarray(omega)


def energy(craft: Spacecraft, omega: ArrayLike) -> Array:
    """Rotational energy E = (A w1^2 + B w2^2 + C w3^2)/2 [N m = J] (000 eq. 5a)."""
    w = jnp.asarray(omega)
    return 0.5 * jnp.sum(craft.inertia * w**2, axis=-1)


def h_squared(craft: Spacecraft, omega: ArrayLike) -> Array:
    """Squared angular momentum H^2 = A^2 w1^2 + B^2 w2^2 + C^2 w3^2 [N^2 m^2 s^2] (000 eq. 5b)."""
    w = jnp.asarray(omega)
    return jnp.sum((craft.inertia * w) ** 2, axis=-1)


def delta_E_max(craft: Spacecraft, omega: ArrayLike) -> Array:
    """dE_max = H^2/2A - E = (BC/2A)(k3 w2^2 + k2 w3^2) >= 0 [N m] (001 eq. 20a, 000 eq. 10).

    Zero only for a pure spin about the minor axis x; the residual nutation measure.
    Evaluated in the sum-of-squares form, which is exact and never cancels.
    """
    w = jnp.asarray(omega)
    c = craft
    return (c.B * c.C / (2 * c.A)) * (c.k3 * w[..., 1] ** 2 + c.k2 * w[..., 2] ** 2)


def delta_E_sep(craft: Spacecraft, omega: ArrayLike) -> Array:
    """dE_sep = H^2/2B - E = (AC/2B)(k1 w3^2 - k3 w1^2) [N m] (001 eq. 20b).

    Positive: motion about the major axis z; negative: about the minor axis x.
    """
    w = jnp.asarray(omega)
    c = craft
    return (c.A * c.C / (2 * c.B)) * (c.k1 * w[..., 2] ** 2 - c.k3 * w[..., 0] ** 2)


def delta_E_min(craft: Spacecraft, omega: ArrayLike) -> Array:
    """dE_min = E - H^2/2C = (AB/2C)(k2 w1^2 + k1 w2^2) >= 0 [N m] (001 eq. 20c)."""
    w = jnp.asarray(omega)
    c = craft
    return (c.A * c.B / (2 * c.C)) * (c.k2 * w[..., 0] ** 2 + c.k1 * w[..., 1] ** 2)


def nutation_angle_x(craft: Spacecraft, omega: ArrayLike) -> Array:
    """Nutation about the minor axis, angle between H and +x [rad] (000 eq. 39).

    tan(nu) = h_yz / (A w1) with h_yz = sqrt(h_y^2 + h_z^2); 0 for a pure spin about +x,
    pi/2 for a flat spin. Uses atan2 so it is defined for w1 <= 0 too.
    """
    h = angular_momentum(craft, omega)
    return jnp.arctan2(_safe_hypot(h[..., 1], h[..., 2]), h[..., 0])


def nutation_angle_z(craft: Spacecraft, omega: ArrayLike) -> Array:
    """Nutation about the major axis, angle between H and +z [rad] (000 eq. 29a).

    tan(nu) = sqrt(h_x^2 + h_y^2) / (C w3); 0 for a pure flat spin about +z.
    """
    h = angular_momentum(craft, omega)
    return jnp.arctan2(_safe_hypot(h[..., 0], h[..., 1]), h[..., 2])


def _safe_hypot(a, b):
    # sqrt has an infinite derivative at 0: guard a pure spin (gradient 0 there, not NaN).
    r2 = a**2 + b**2
    return jnp.where(r2 > 0, jnp.sqrt(jnp.where(r2 > 0, r2, 1.0)), 0.0)


def coast_nutation_angle(craft: Spacecraft, omega: ArrayLike) -> Array:
    """Largest nutation angle about the minor axis over the torque-free motion from
    ``omega`` [rad]: the final nutation after a thruster cut-off.

    Derivation (Euler, T = 0: E and H^2 constant). Eliminating w2 from 2E and H^2,
    A(B - A) w1^2 = (2EB - H^2) + C(C - B) w3^2, so about x (dE_sep < 0, i.e.
    2EB > H^2) |w1| is least where w3 = 0, and there the angle between H and the x axis,
    cos(nu) = A|w1|/H, is largest:

        sin^2(nu_max) = 2 A B dE_max / ((B - A) H^2),  dE_max = H^2/2A - E (001 eq. 20a).

    sin^2 = 1 is the separatrix (|w1| reaches 0): the angle is pi/2 there and for motion
    about the major axis (returned as pi/2). The recovery margin at cut-off, the relative
    distance to the separatrix (E - H^2/2B) / (H^2/2A - H^2/2B), is cos^2(nu_max).
    Measured from either end of the x axis (a recovery to -x is a spin about x too).
    """
    c = craft
    s2 = 2 * c.A * c.B * delta_E_max(c, omega) / ((c.B - c.A) * h_squared(c, omega))
    s2 = jnp.clip(s2, 0.0, 1.0)
    # sqrt has an infinite derivative at 0 (a pure spin): guard it.
    safe = jnp.where(s2 > 0, s2, 1.0)
    return jnp.where(s2 > 0, jnp.arcsin(jnp.sqrt(safe)), 0.0)
