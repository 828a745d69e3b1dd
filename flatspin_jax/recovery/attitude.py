"""Attitude in inertial space during a recovery: the quaternion integrated beside omega.

The Euler equations (dynamics.py) give the body rates; where the spin axis and the angular
momentum point in inertial space needs the attitude too (000 Fig. 9). The state is
(omega [rad/s], q) with q = (q0, q1, q2, q3) the unit quaternion (scalar first) that maps
body to inertial coordinates, v_I = R(q) v_B, and

    q' = 1/2 q (x) (0, omega)                       (kinematics, body rates)

so R(q) is the body frame's orientation. The inertial angular momentum H_I = R(q) I omega
obeys dH_I/dt = R(q) T: constant without torque, which the tests check (and which
fixes the sign convention of q').

Integrated with diffrax Dopri8 at the simulate.py tolerances; the quaternion's norm is
kept by renormalising the saved samples (drift ~1e-12 over 200 s at rtol 1e-10).
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from .. import programs
from ..physics.body import Spacecraft
from ..physics.dynamics import euler_rates
from .simulate import DEFAULT_OPTIONS, SolverOptions, dynamic_scalar

__all__ = ["quaternion_rotate", "quaternion_to_matrix", "AttitudeTrajectory",
           "simulate_attitude"]


def _qmul(p, q):
    p0, pv = p[0], p[1:]
    q0, qv = q[0], q[1:]
    return jnp.concatenate([jnp.array([p0 * q0 - pv @ qv]),
                            p0 * qv + q0 * pv + jnp.cross(pv, qv)])


def quaternion_to_matrix(q: ArrayLike) -> Array:
    """Rotation matrix R(q) (3, 3) of a unit quaternion (scalar first): v_I = R v_B."""
    q0, q1, q2, q3 = (jnp.asarray(q)[i] for i in range(4))
    return jnp.array([
        [1 - 2 * (q2**2 + q3**2), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
        [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1**2 + q3**2), 2 * (q2 * q3 - q0 * q1)],
        [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1**2 + q2**2)],
    ])


def quaternion_rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Body vector v [any unit] in inertial coordinates, R(q) v."""
    return quaternion_to_matrix(q) @ jnp.asarray(v)


def _field(t, y, args):
    inertia, torque = args
    w, q = y[:3], y[3:]
    qdot = 0.5 * _qmul(q, jnp.concatenate([jnp.zeros(1, w.dtype), w]))
    return jnp.concatenate([euler_rates(inertia, torque, w), qdot])


class AttitudeTrajectory(eqx.Module):
    """Samples of a recovery with its attitude: times ``ts`` (n,) [s], body rates
    ``omegas`` (n, 3) [rad/s], unit quaternions ``quats`` (n, 4) (body to inertial),
    inertial angular momentum ``H_inertial`` (n, 3) [N m s], the body axes x (minor, the
    spin axis after recovery) and z (major, the flat-spin axis) in inertial coordinates
    ``x_axis``, ``z_axis`` (n, 3), and ``ok``."""

    ts: Array
    omegas: Array
    quats: Array
    H_inertial: Array
    x_axis: Array
    z_axis: Array
    ok: Array


def simulate_attitude(craft: Spacecraft, omega0: ArrayLike, torque: ArrayLike, *,
                      t_end: ArrayLike = 200.0, n: int = 2001, q0: ArrayLike | None = None,
                      torque_off: ArrayLike | None = None,
                      options: SolverOptions = DEFAULT_OPTIONS) -> AttitudeTrajectory:
    """Integrate rates and attitude from ``omega0`` [rad/s] and ``q0`` (default identity:
    body axes = inertial axes at t = 0) under the body-fixed ``torque`` [N m], sampled at
    ``n`` equally spaced times on [0, ``t_end``] s. ``torque_off`` [s]: the thruster cut-off
    (torque-free after it; default never)."""
    # host values placed without a program per conversion (programs.device_array)
    w0 = programs.device_array(omega0, jnp.result_type(float))
    if w0.shape != (3,):
        raise ValueError(f"omega0 needs 3 components [rad/s], got shape {w0.shape}")
    T = programs.device_array(torque, w0.dtype)
    if T.shape != (3,):
        raise ValueError(f"torque needs 3 components [N m], got shape {T.shape}")
    q = programs.device_array([1.0, 0.0, 0.0, 0.0] if q0 is None else q0, w0.dtype)
    if q.shape != (4,):
        raise ValueError(f"q0 needs 4 components (scalar first), got shape {q.shape}")
    if not isinstance(n, int) or n < 2:
        raise ValueError(f"n must be an integer >= 2, got {n!r}")
    t_end = dynamic_scalar(t_end)
    t_off = t_end if torque_off is None else dynamic_scalar(torque_off)
    # Through the program store (flatspin_jax/programs.py): a command reads the traced
    # and lowered solve from its folder instead of tracing it again (0.9 -> 0.3 s in a
    # warm `flatspin design`, measured); a library call jits it as before.
    fields = programs.call("attitude", _simulate_attitude, craft, w0, T, q, t_end, t_off, n,
                           options)
    return AttitudeTrajectory(*fields)


def _simulate_attitude(craft, w0, T, q, t_end, t_off, n, options):
    """The fields of :class:`AttitudeTrajectory`, in order (a tuple: a program's output
    must survive pickling to be kept, flatspin_jax/programs.py)."""
    dtype = w0.dtype
    q = q / jnp.linalg.norm(q)  # the attitude quaternion of q0 (any nonzero length)
    inertia = craft.inertia.astype(dtype)
    rtol, atol = options.tolerances(dtype)
    ts = jnp.linspace(0.0, 1.0, n, dtype=dtype) * t_end
    t_off = jnp.clip(jnp.asarray(t_off, dtype), 0.0, t_end)

    def solve(y0, t0, t1, torque, save):
        return diffrax.diffeqsolve(
            diffrax.ODETerm(_field), options.solver, t0=t0, t1=t1, dt0=None, y0=y0,
            args=(inertia, torque), saveat=diffrax.SaveAt(t1=True, dense=save),
            stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
            max_steps=options.max_steps, throw=False)

    y0 = jnp.concatenate([w0, q])
    on = solve(y0, jnp.zeros((), dtype), jnp.maximum(t_off, 1e-12), T, True)
    y_off = on.ys[-1]
    off = solve(y_off, jnp.maximum(t_off, 1e-12), jnp.maximum(t_end, t_off + 1e-12),
                jnp.zeros_like(T), True)
    ys = jax.vmap(lambda t: jnp.where(t <= t_off, on.evaluate(jnp.minimum(t, on.t1)),
                                      off.evaluate(jnp.clip(t, off.t0, off.t1))))(ts)
    ys = ys.at[0].set(y0)
    w, qs = ys[:, :3], ys[:, 3:]
    qs = qs / jnp.linalg.norm(qs, axis=1, keepdims=True)
    R = jax.vmap(quaternion_to_matrix)(qs)
    H = jnp.einsum("nij,nj->ni", R, inertia * w)
    ok = (on.result == diffrax.RESULTS.successful) & (off.result == diffrax.RESULTS.successful)
    return ts, w, qs, H, R[:, :, 0], R[:, :, 2], ok
