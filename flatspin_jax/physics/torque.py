"""Torque models: the body-fixed torque vector T = (T1, T2, T3) [N m].

The physics core works with a constant body-fixed vector; this module builds it from the
forms an engineer specifies. The polar form follows 001 Table 2: T = |T| (cos a, sin a, 0),
a < 0 pointing toward -y (the recovering quadrant T1 > 0, T2 < 0), with an optional
elevation e toward +z: T = |T| (cos e cos a, cos e sin a, sin e).

A thruster at body position r [m] pushing with force F [N] along the unit direction d gives
T = r x F d (:class:`Thruster`); its direction is searched as a tilt (two angles) within a
mounting cone around a nominal direction, its position optionally on a :class:`Face`.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from ..programs import device_array
from .units import G0

__all__ = ["constant_torque", "polar_torque", "torque_polar_angles", "G0", "cone_basis",
           "tilted_direction", "project_to_cone", "thruster_torque", "Thruster", "Face"]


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


@jax.jit  # called eagerly too: one compiled program, not one per operation
def polar_torque(magnitude, alpha, elevation=0.0) -> Array:
    """T = |T| (cos e cos a, cos e sin a, sin e) [N m]; angles in rad (001 Table 2 for e = 0)."""
    m = jnp.asarray(magnitude)
    ce = jnp.cos(elevation)
    return jnp.stack([m * ce * jnp.cos(alpha), m * ce * jnp.sin(alpha), m * jnp.sin(elevation)])


@jax.jit  # called eagerly too: one compiled program, not one per operation
def torque_polar_angles(T: ArrayLike):
    """Inverse of :func:`polar_torque`: (|T| [N m], alpha [rad], elevation [rad])."""
    t = jnp.asarray(T)
    mag = jnp.linalg.norm(t)
    return mag, jnp.arctan2(t[1], t[0]), jnp.arctan2(t[2], jnp.hypot(t[0], t[1]))


# -- thrusters -----------------------------------------------------------------------------



def _unit(v):
    return v / jnp.linalg.norm(v)


def cone_basis(nominal: ArrayLike):
    """Two unit vectors (e1, e2) perpendicular to the unit ``nominal`` direction.

    e1 = unit(z x n) and e2 = n x e1, with x in place of z when n is within ~26 deg of
    +-z. For a nominal direction in the x-y plane, a tilt along e1 turns the thrust within
    the x-y plane (toward +z x n) and a tilt along e2 lifts it toward +z.
    """
    n = _unit(jnp.asarray(nominal, dtype=jnp.result_type(float)))
    ref = jnp.where(jnp.abs(n[2]) > 0.9, jnp.array([1.0, 0.0, 0.0], n.dtype),
                    jnp.array([0.0, 0.0, 1.0], n.dtype))
    e1 = _unit(jnp.cross(ref, n))
    return e1, jnp.cross(n, e1)


@jax.jit  # called eagerly too: one compiled program, not one per operation
def tilted_direction(nominal: ArrayLike, tilt: ArrayLike) -> Array:
    """Unit thrust direction tilted from ``nominal`` by tilt = (a, b) [rad] (a 2-vector).

    The exponential map on the sphere: d = cos(theta) n + sin(theta)/theta (a e1 + b e2),
    theta = |tilt| the angle between d and n, (e1, e2) of :func:`cone_basis`. Smooth at
    tilt = 0 (where the derivative is (e1, e2)), so a gradient search can start on the
    nominal direction; a mounting cone of half-angle c is the disk |tilt| <= c.
    """
    n = _unit(jnp.asarray(nominal, dtype=jnp.result_type(float)))
    e1, e2 = cone_basis(n)
    t = jnp.asarray(tilt, dtype=n.dtype)
    th2 = t[0] ** 2 + t[1] ** 2
    small = th2 < 1e-12
    th = jnp.sqrt(jnp.where(small, 1.0, th2))
    # Taylor series near 0: cos th ~ 1 - th^2/2, sin(th)/th ~ 1 - th^2/6.
    c = jnp.where(small, 1.0 - th2 / 2, jnp.cos(th))
    s = jnp.where(small, 1.0 - th2 / 6, jnp.sin(th) / th)
    return c * n + s * (t[0] * e1 + t[1] * e2)


def project_to_cone(tilt: ArrayLike, half_angle) -> Array:
    """The nearest tilt (a, b) [rad] with |tilt| <= ``half_angle`` [rad] (a disk)."""
    t = jnp.asarray(tilt)
    r = jnp.sqrt(jnp.sum(t ** 2) + 1e-300)
    return t * jnp.minimum(1.0, half_angle / r)


@jax.jit  # called eagerly too: one compiled program, not one per operation
def thruster_torque(position: ArrayLike, force, direction: ArrayLike) -> Array:
    """T = r x F d [N m]: a thruster at body position r [m] pushing with F [N] along the
    unit direction d (the reaction on the spacecraft, body frame)."""
    r = jnp.asarray(position, dtype=jnp.result_type(float))
    return jnp.cross(r, jnp.asarray(force) * jnp.asarray(direction, dtype=r.dtype))


@jax.jit  # called eagerly too: one compiled program, not one per operation
def _propellant(force, isp, t_on):
    return force / (isp * G0) * t_on


class Thruster(eqx.Module):
    """A body-fixed thruster: position r [m], force F [N], nominal unit direction, mounting
    cone half-angle [rad] around it, specific impulse Isp [s].

    ``torque(tilt)`` = r x F d(tilt) [N m] with d of :func:`tilted_direction`;
    ``propellant(t_on)`` = F t_on / (Isp g0) [kg]. A pytree, so thruster parameters pass
    through jit, vmap and grad; validated at construction (finite values, |r| > 0, F > 0,
    0 <= cone < 90 deg, Isp > 0).
    """

    position: Array
    force: Array
    nominal_direction: Array
    cone_half_angle: Array
    isp: Array

    def __init__(self, position, force, nominal_direction, cone_half_angle_deg=30.0,
                 isp=220.0):
        f = jnp.result_type(float)
        # Host values are converted in numpy (programs.device_array: no compiled program
        # per operation), traced ones by jnp.
        self.position = device_array(position, f)
        self.force = device_array(force, f)
        d = device_array(nominal_direction, f)
        if d.shape != (3,):
            raise ValueError(f"nominal_direction needs 3 components, got shape {d.shape}")
        if not isinstance(d, jax.core.Tracer):
            host = np.asarray(d)
            norm = float(np.linalg.norm(host))
            if not (norm > 0 and norm == norm):
                raise ValueError(f"nominal_direction must be a nonzero vector, got {d.tolist()}")
            d = device_array(host / norm, f)
        self.nominal_direction = d
        cone = device_array(cone_half_angle_deg, f)
        self.cone_half_angle = (jnp.deg2rad(cone) if isinstance(cone, jax.core.Tracer)
                                else device_array(np.deg2rad(np.asarray(cone)), f))
        self.isp = device_array(isp, f)

    def __check_init__(self):
        if self.position.shape != (3,):
            raise ValueError(f"thruster position needs 3 components [m], got shape "
                             f"{self.position.shape}")
        leaves = (self.position, self.force, self.cone_half_angle, self.isp)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return
        # checked in numpy: the same values, no compiled program per check
        if not all(bool(np.all(np.isfinite(np.asarray(x)))) for x in leaves):
            raise ValueError("thruster position, force, cone and Isp must be finite")
        if not float(np.linalg.norm(np.asarray(self.position))) > 0:
            raise ValueError("thruster position must be off the centre of mass (|r| > 0 m)")
        if not float(self.force) > 0:
            raise ValueError(f"thruster force must be positive [N], got {float(self.force)}")
        if not 0.0 <= float(self.cone_half_angle) < jnp.pi / 2:
            raise ValueError("mounting cone half-angle must be in [0, 90) deg, got "
                             f"{math.degrees(float(self.cone_half_angle))}")
        if not float(self.isp) > 0:
            raise ValueError(f"specific impulse must be positive [s], got {float(self.isp)}")

    def direction(self, tilt=(0.0, 0.0)) -> Array:
        """Unit thrust direction at ``tilt`` (a, b) [rad] from the nominal."""
        return tilted_direction(self.nominal_direction, tilt)

    def torque(self, tilt=(0.0, 0.0), position=None) -> Array:
        """Body torque T = r x F d(tilt) [N m]; ``position`` [m] overrides r."""
        r = self.position if position is None else position
        return thruster_torque(r, self.force, self.direction(tilt))

    def mass_flow(self) -> Array:
        """Propellant mass flow F / (Isp g0) [kg/s]."""
        return _propellant(self.force, self.isp, 1.0)

    def propellant(self, t_on) -> Array:
        """Propellant mass m = F t_on / (Isp g0) [kg] for a burn of ``t_on`` [s]."""
        return _propellant(self.force, self.isp, t_on)


class Face(eqx.Module):
    """A face of the body where a thruster may sit: the plane {x_axis = distance} (``axis``
    one of '+x', '-x', '+y', '-y', '+z', '-z'), a rectangle of half-sizes (hu, hv) [m]
    around ``center`` (u, v) [m] in the face's in-plane axes (the other two body axes, in
    x, y, z order). ``position(uv)`` = the body position [m] of in-plane offset uv."""

    axis: str = eqx.field(static=True)
    distance: Array
    center: Array
    half_size: Array

    def __init__(self, axis, distance, half_size, center=(0.0, 0.0)):
        if axis not in ("+x", "-x", "+y", "-y", "+z", "-z"):
            raise ValueError(f"face axis must be one of +x -x +y -y +z -z, got {axis!r}")
        f = jnp.result_type(float)
        self.axis = axis
        self.distance = jnp.asarray(distance, dtype=f)
        self.center = jnp.asarray(center, dtype=f)
        self.half_size = jnp.asarray(half_size, dtype=f)
        if self.center.shape != (2,) or self.half_size.shape != (2,):
            raise ValueError("face center and half_size need 2 components (u, v) [m]")
        if not isinstance(self.half_size, jax.core.Tracer) and not (
                bool(jnp.all(self.half_size >= 0)) and bool(self.distance > 0)):
            raise ValueError("face distance must be > 0 and half sizes >= 0 [m]")

    def position(self, uv=(0.0, 0.0)) -> Array:
        """Body position [m] of the point at in-plane offset uv [m] from the centre."""
        i = "xyz".index(self.axis[1])
        sign = 1.0 if self.axis[0] == "+" else -1.0
        u, v = (k for k in range(3) if k != i)
        uv = self.center + jnp.asarray(uv, dtype=self.center.dtype)
        r = jnp.zeros(3, dtype=self.center.dtype)
        return r.at[i].set(sign * self.distance).at[u].set(uv[0]).at[v].set(uv[1])

    def project(self, uv) -> Array:
        """The nearest in-plane offset [m] inside the face rectangle."""
        return jnp.clip(jnp.asarray(uv), -self.half_size, self.half_size)
