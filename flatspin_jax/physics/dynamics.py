"""The Euler equations of a rigid body under a constant body-fixed torque.

    A w1' + (C - B) w2 w3 = T1
    B w2' - (C - A) w1 w3 = T2
    C w3' + (B - A) w1 w2 = T3          (000 eq. 1, 001 eq. 1)

000 eq. (1c) misprints w2' for w3'; 001 eq. (4c) misprints k2 for k3 and eq. (4a) lost
its dot (see ERRATA.md). Written in the form w' = m - (k1 w2 w3, -k2 w1 w3, k3 w1 w2)
with m = T / I (000 eq. 4).
"""

from __future__ import annotations

import diffrax
import jax.numpy as jnp
from jaxtyping import Array

__all__ = ["euler_rates", "euler_vector_field", "euler_term", "EulerArgs"]


def euler_rates(inertia: Array, torque: Array, omega: Array) -> Array:
    """Angular acceleration w' [rad/s^2] for principal inertias (A, B, C), torque [N m]."""
    A, B, C = inertia[0], inertia[1], inertia[2]
    w1, w2, w3 = omega[0], omega[1], omega[2]
    return jnp.stack(
        [
            (torque[0] - (C - B) * w2 * w3) / A,
            (torque[1] + (C - A) * w1 * w3) / B,
            (torque[2] - (B - A) * w1 * w2) / C,
        ]
    )


EulerArgs = tuple  # (inertia (3,), torque (3,))


def euler_vector_field(t, omega, args):
    """diffrax signature f(t, y, args) with args = (inertia, torque)."""
    inertia, torque = args
    return euler_rates(inertia, torque, omega)


def euler_term() -> diffrax.ODETerm:
    """The Euler equations as a diffrax term."""
    return diffrax.ODETerm(euler_vector_field)
