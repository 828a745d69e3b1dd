"""Torque models: the body-fixed torque vector T = (T1, T2, T3) [N m].

The physics core works with a constant body-fixed vector; this module builds it from the
forms an engineer specifies. The polar form follows 001 Table 2: T = |T| (cos a, sin a, 0),
a < 0 pointing toward -y (the recovering quadrant T1 > 0, T2 < 0), with an optional
elevation e toward +z: T = |T| (cos e cos a, cos e sin a, sin e).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

__all__ = ["constant_torque", "polar_torque", "torque_polar_angles"]


def constant_torque(T: ArrayLike) -> Array:
    """A constant body-fixed torque vector [N m]; 2 components mean T3 = 0 (equatorial)."""
    t = jnp.asarray(T, dtype=jnp.result_type(float))
    if t.shape == (2,):
        t = jnp.concatenate([t, jnp.zeros((1,), t.dtype)])
    if t.shape != (3,):
        raise ValueError(
            f"torque needs 2 or 3 components (T1, T2[, T3]) [N m], got shape {t.shape}"
        )
    if not isinstance(t, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(t))):
        raise ValueError(f"torque must be finite, got {t.tolist()}")
    return t


def polar_torque(magnitude, alpha, elevation=0.0) -> Array:
    """T = |T| (cos e cos a, cos e sin a, sin e) [N m]; angles in rad (001 Table 2 for e = 0)."""
    m = jnp.asarray(magnitude)
    ce = jnp.cos(elevation)
    return jnp.stack([m * ce * jnp.cos(alpha), m * ce * jnp.sin(alpha), m * jnp.sin(elevation)])


def torque_polar_angles(T: ArrayLike):
    """Inverse of :func:`polar_torque`: (|T| [N m], alpha [rad], elevation [rad])."""
    t = jnp.asarray(T)
    mag = jnp.linalg.norm(t)
    return mag, jnp.arctan2(t[1], t[0]), jnp.arctan2(t[2], jnp.hypot(t[0], t[1]))
