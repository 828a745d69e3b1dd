"""Closed forms of paper 000: a constant torque T1 on the minor axis x only.

Janssens & van der Ha, "Analytical Solution for Flat-Spin Recovery of Spinning Satellites".
With T2 = T3 = 0 the Euler equations have the first integral dE = H^2/2A - E (eq. 10), so
(w2, w3) stays on a fixed ellipse w2 = a cos u, w3 = b sin u (eqs. 11-13), u' = -k w1
(eq. 14) and u obeys a forced pendulum (eq. 15a) with the second integral Omega_c^2
(eqs. 16-17). Everything follows from omega1^2(u) (eqs. 18-19).

Conventions: rates [rad/s], torque ``T1`` [N m] (the normalised ``t1 = T1/A`` [rad/s^2]
only appears inside), angles [rad]. ``k`` is :attr:`Spacecraft.k_x` (eq. 14b). Every
function takes one state and is pure: ``jit``, ``vmap`` and ``grad`` work, and the dtype
follows the inputs (float64 when the caller enabled x64).

Corrections to the printed paper, derived in the docstrings below:

* eq. (25) prints ``+ k w10^2``; solving eq. (19) for t1 gives ``- k w10^2`` (Table 1 rows
  C/D need the minus sign);
* eq. (27) holds for w10 = 0 only; the general tangency condition has ``- k^2 w10^2 / K0``;
* eq. (38) is dimensionally consistent only with the square root over the first factor:
  -u = sqrt(e) tau + (k t1 / 2) tau^2 (the exact integral of eq. 37a);
* Omega_c^2 is in [rad^2/s^2] (the paper writes rad/s^2).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from ..physics.body import Spacecraft, delta_E_max

__all__ = [
    "delta_E",
    "ellipse_axes",
    "momentum_ellipse_axes",
    "u0",
    "K0",
    "Omega_c2",
    "omega1_squared",
    "zero_rate_torque",
    "tangent_torque",
    "tangency_residual",
    "critical_torque",
    "sufficient_torque",
    "u_sep",
    "D_u",
    "D_u_flat",
    "D_u_averaged",
    "omega1_squared_at_u0",
    "u_approx",
    "mean_h_yz_squared",
    "averaged_nutation",
    "I_nor",
    "inor_curve_residual",
    "inor_curve",
]


def _rates(omega0: ArrayLike):
    w = jnp.asarray(omega0)
    return w[..., 0], w[..., 1], w[..., 2]


# -- first integral dE and the ellipse (eqs. 10-13) ----------------------------------------


def delta_E(craft: Spacecraft, omega0: ArrayLike) -> Array:
    """First integral dE = H^2/2A - E = (BC/2A)(k3 w20^2 + k2 w30^2) [N m] (000 eq. 10b).

    Constant under any torque on x; the same quantity as
    :func:`flatspin_jax.physics.body.delta_E_max`.
    """
    return delta_E_max(craft, omega0)


def ellipse_axes(craft: Spacecraft, dE: ArrayLike) -> tuple[Array, Array]:
    """Semi-axes (a, b) [rad/s] of the (w2, w3) ellipse for first integral dE [N m].

    a = sqrt(2A dE / (B(B - A))) > b = sqrt(2A dE / (C(C - A))) (000 eqs. 12a,b).
    """
    c = craft
    a = jnp.sqrt(2 * c.A * dE / (c.B * (c.B - c.A)))
    b = jnp.sqrt(2 * c.A * dE / (c.C * (c.C - c.A)))
    return a, b


def momentum_ellipse_axes(craft: Spacecraft, dE: ArrayLike) -> tuple[Array, Array]:
    """Semi-axes (a_hy, b_hz) [N m s] of the (h_y, h_z) ellipse, i.e. (B a, C b) (000 eq. 40)."""
    a, b = ellipse_axes(craft, dE)
    return craft.B * a, craft.C * b


def u0(craft: Spacecraft, omega0: ArrayLike) -> Array:
    """Initial eccentric anomaly u0 [rad] in (-pi, pi] (000 eq. 16b).

    tan u0 = sqrt(k2/k3) w30/w20, on the branch of w2 = a cos u, w3 = b sin u (eq. 13):
    u0 = atan2(w30/b, w20/a) = atan2(sqrt(k2/k3) w30, w20), since a/b = sqrt(k2/k3). So a
    flat spin about +z has u0 = pi/2, about -z u0 = -pi/2. The second form needs no dE and
    stays defined (and differentiable) where a, b are zero.
    """
    _, w2, w3 = _rates(omega0)
    return jnp.arctan2(jnp.sqrt(craft.k2 / craft.k3) * w3, w2)


def K0(craft: Spacecraft, omega0: ArrayLike) -> Array:
    """Pendulum constant K0 = (k1/2)(k3 w20^2 + k2 w30^2) = (C-B) dE/(BC) [1/s^2] (000 eq. 15b)."""
    _, w2, w3 = _rates(omega0)
    c = craft
    return 0.5 * c.k1 * (c.k3 * w2**2 + c.k2 * w3**2)


# -- the second integral and omega1(u) (eqs. 16-19) ----------------------------------------


def Omega_c2(craft: Spacecraft, omega0: ArrayLike, T1: ArrayLike) -> Array:
    """Second integral Omega_c^2 = u'^2 + K0 cos 2u + 2 k t1 u [rad^2/s^2] (000 eqs. 16a, 17).

    = k^2 w10^2 + (k1/2)(k3 w20^2 - k2 w30^2) + 2 k t1 u0 with t1 = T1/A, T1 [N m].
    Depends on the branch of u0 (see :func:`u0`).
    """
    w1, w2, w3 = _rates(omega0)
    c = craft
    t1 = T1 / c.A
    return (
        c.k_x**2 * w1**2
        + 0.5 * c.k1 * (c.k3 * w2**2 - c.k2 * w3**2)
        + 2 * c.k_x * t1 * u0(craft, omega0)
    )


def omega1_squared(craft: Spacecraft, omega0: ArrayLike, T1: ArrayLike, u: ArrayLike) -> Array:
    """omega1^2 at eccentric anomaly u [rad^2/s^2] for torque T1 [N m] (000 eqs. 18, 19).

    w1^2(u) = w10^2 + (K0/k^2)(cos 2u0 - cos 2u) + 2 (t1/k)(u0 - u). Negative values mark
    anomalies the motion cannot reach.
    """
    w1, _, _ = _rates(omega0)
    c = craft
    k, K, uu0 = c.k_x, K0(craft, omega0), u0(craft, omega0)
    return w1**2 + (K / k**2) * (jnp.cos(2 * uu0) - jnp.cos(2 * u)) + 2 * (T1 / c.A / k) * (uu0 - u)


# -- the critical torque (eqs. 20-27) ------------------------------------------------------


def _t1_zero_rate(k, K, w1, uu0, d):
    # t1(u) of eq. (25) (sign corrected) in d = u0 - u; the product form
    # cos 2u - cos 2u0 = 2 sin(2u0 - d) sin d avoids the cancellation near d = 0, and
    # sinc keeps the d -> 0 limit (K0/k) sin 2u0 of the w10 = 0 case finite.
    return -k * w1**2 / (2 * d) + (K / k) * jnp.sin(2 * uu0 - d) * jnp.sinc(d / jnp.pi)


def _tangency(c0, uu0, d):
    # eq. (27) generalised, in d = u0 - u, and its d-derivative.
    r = 2 * jnp.sin(2 * uu0 - d) * jnp.sin(d) - 2 * d * jnp.sin(2 * uu0 - 2 * d) - c0
    dr = 4 * d * jnp.cos(2 * uu0 - 2 * d)
    return r, dr


def zero_rate_torque(craft: Spacecraft, omega0: ArrayLike, u: ArrayLike) -> Array:
    """Torque T1(u) [N m] for which omega1(u) = 0 at anomaly u < u0 (000 eq. 25, corrected).

    Setting eq. (19) to zero and solving for t1 = T1/A gives
    t1(u) = [-k w10^2 + (K0/k)(cos 2u - cos 2u0)] / (2 (u0 - u)).
    The paper prints +k w10^2; the minus sign follows from eq. (19) and reproduces
    Table 1 rows C/D. K0/k = dE/I_ref (eq. 21).
    """
    w1, _, _ = _rates(omega0)
    c = craft
    uu0 = u0(craft, omega0)
    return c.A * _t1_zero_rate(c.k_x, K0(craft, omega0), w1, uu0, uu0 - u)


def tangent_torque(craft: Spacecraft, omega0: ArrayLike, u: ArrayLike) -> Array:
    """Torque T1 = A (dE/I_ref) sin 2u [N m] making omega1^2 stationary at u (000 eqs. 20, 26)."""
    return craft.A * delta_E(craft, omega0) / craft.I_ref * jnp.sin(2 * u)


def tangency_residual(craft: Spacecraft, omega0: ArrayLike, u: ArrayLike) -> Array:
    """Double-root condition for u* [-] (000 eq. 27, generalised to w10 != 0).

    cos 2u - cos 2u0 + 2 (u - u0) sin 2u - k^2 w10^2 / K0 = 0: eqs. (25) and (26) agree,
    i.e. dt1/du = 0. The printed eq. (27) lacks the last term (it assumed w10 = 0).
    """
    w1, _, _ = _rates(omega0)
    c = craft
    uu0 = u0(craft, omega0)
    r, _ = _tangency(c.k_x**2 * w1**2 / K0(craft, omega0), uu0, uu0 - u)
    return r


@eqx.filter_jit
def critical_torque(
    craft: Spacecraft, omega0: ArrayLike, *, n_grid: int = 256, n_newton: int = 8
) -> tuple[Array, Array]:
    """Minimum recovery torque T1* [N m] and its tangency anomaly u* [rad] (000 eqs. 25-27).

    omega1^2(u) > 0 for every u < u0 (recovery) iff t1 > sup t1(u) over u < u0, with t1(u)
    of :func:`zero_rate_torque`; the supremum lies in the first revolution u in
    (u0 - pi, u0) (a later u shares the numerator but has a larger denominator). At an
    interior maximum t1* = (dE/I_ref) sin 2u* (eq. 26) and u* solves
    :func:`tangency_residual` (eq. 27). With w10 = 0 the supremum may sit at the endpoint
    u -> u0, where t1 -> (dE/I_ref) sin 2u0 (000 Table 1 case 2A: u* = u0).

    Any initial state moving about z (flat spin, nutation cases A-D, +z or -z) gives a
    positive T1*; u* is on the branch of :func:`u0`, so a -z flat spin has u* - pi.

    Solved with a grid argmax over ``n_grid`` points in d = u0 - u, then ``n_newton``
    bracketed Newton steps on eq. (27). Gradients: T1* by the envelope theorem (t1 is
    evaluated at the stopped maximiser), u* by implicit differentiation of eq. (27); both
    exact at the solution. Jitted; vmap over states or spacecraft.
    """
    w1, _, _ = _rates(omega0)
    c = craft
    k, K, uu0 = c.k_x, K0(craft, omega0), u0(craft, omega0)
    c0 = k**2 * w1**2 / K
    dtype = jnp.result_type(K, uu0)
    h = jnp.pi / n_grid
    floor = h * 1e-9

    # Coarse maximiser; lax.stop_gradient: only the location, never differentiated.
    sk, sK, sw1, su0, sc0 = (jax.lax.stop_gradient(x) for x in (k, K, w1, uu0, c0))
    grid = h * jnp.arange(1, n_grid + 1, dtype=dtype)
    i = jnp.argmax(_t1_zero_rate(sk, sK, sw1, su0, grid))
    lo = jnp.maximum(i * h, floor)
    hi = jnp.minimum((i + 2) * h, jnp.pi)
    # Near the endpoint with small w10 the maximiser is at d ~ sqrt(c0 / (2 cos 2u0))
    # (eq. 27 expanded to second order in d); start there so Newton converges quickly.
    cos2 = jnp.cos(2 * su0)
    d_near = jnp.sqrt(sc0 / (2 * jnp.where(cos2 > 0, cos2, 1.0)))
    d_start = jnp.where((i == 0) & (cos2 > 0), jnp.clip(d_near, floor, hi), grid[i])

    def newton(_, carry):
        d, lo, hi = carry
        r, dr = _tangency(sc0, su0, d)
        # dt1/dd has the sign of -r: r < 0 left of the maximum, r > 0 right of it.
        lo = jnp.where(r < 0, d, lo)
        hi = jnp.where(r >= 0, d, hi)
        step = d - r / jnp.where(dr != 0, dr, 1.0)
        inside = (dr > 0) & (step >= lo) & (step <= hi)
        return jnp.where(inside, step, 0.5 * (lo + hi)), lo, hi

    d_star, _, _ = jax.lax.fori_loop(0, n_newton, newton, (d_start, lo, hi))
    d_star = jax.lax.stop_gradient(d_star)

    # Envelope theorem: dt1*/dtheta = partial t1 at fixed maximiser.
    t1_in = _t1_zero_rate(k, K, w1, uu0, d_star)
    # Implicit function theorem on eq. (27): value unchanged, tangent -r_theta / r_d.
    r, dr = _tangency(c0, uu0, d_star)
    dr_s = jax.lax.stop_gradient(dr)
    d_impl = d_star - (r - jax.lax.stop_gradient(r)) / jnp.where(dr_s != 0, dr_s, 1.0)
    u_in = uu0 - d_impl

    # Endpoint u -> u0, reachable only when w10 = 0 exactly (otherwise t1 -> -inf there).
    t1_end = (K / k) * jnp.sin(2 * uu0)
    use_end = (w1 == 0) & (jax.lax.stop_gradient(t1_end) >= jax.lax.stop_gradient(t1_in))
    t1_star = jnp.where(use_end, t1_end, t1_in)
    u_star = jnp.where(use_end, uu0, u_in)
    return c.A * t1_star, u_star


def sufficient_torque(craft: Spacecraft, omega0: ArrayLike) -> Array:
    """Sufficient recovery torque T1 = A dE / I_ref [N m] for any phase (000 eq. 22).

    The largest value of eq. (26), at u* = 45 deg (22.38 N m for the paper's flat spin).
    """
    return craft.A * delta_E(craft, omega0) / craft.I_ref


def u_sep(craft: Spacecraft, omega30: ArrayLike, T1: ArrayLike) -> Array:
    """Anomaly u_sep [rad] where dE_sep = 0 (separatrix crossing), pure flat spin (000 eq. 28b).

    u_sep = u0 - sqrt(k2/k3) k1 w30^2 / (2 t1), t1 = T1/A, T1 [N m], with u0 = +-pi/2 for
    a flat spin w30 [rad/s] about +-z (eq. 28b prints the +z case). Derived from eq. (28a)
    with eqs. (13b), (19); the cos^2 and sin^2 terms combine exactly.
    """
    c = craft
    uu0 = jnp.where(omega30 >= 0, 0.5 * jnp.pi, -0.5 * jnp.pi)
    return uu0 - jnp.sqrt(c.k2 / c.k3) * c.k1 * omega30**2 / (2 * T1 / c.A)


# -- formulation in time (eqs. 33-38) ------------------------------------------------------


def D_u(craft: Spacecraft, omega0: ArrayLike, T1: ArrayLike, u: ArrayLike) -> Array:
    """D(u) = k^2 omega1^2(u) = u'^2 [rad^2/s^2] of du / sqrt(D) = -dt (000 eqs. 33, 34)."""
    return craft.k_x**2 * omega1_squared(craft, omega0, T1, u)


def D_u_flat(craft: Spacecraft, Omega0: ArrayLike, T1: ArrayLike, u: ArrayLike) -> Array:
    """D(u) after a pure flat spin w30 = Omega0 [rad/s], restarted at u = 0 (000 eq. 36a).

    pi k t1 - k1 k2 Omega0^2 - 2 k t1 u + k1 k2 Omega0^2 sin^2 u [rad^2/s^2]; equal to
    :func:`D_u` for omega0 = (0, 0, Omega0).
    """
    c = craft
    t1, kk = T1 / c.A, c.k1 * c.k2 * Omega0**2
    return jnp.pi * c.k_x * t1 - kk - 2 * c.k_x * t1 * u + kk * jnp.sin(u) ** 2


def D_u_averaged(craft: Spacecraft, Omega0: ArrayLike, T1: ArrayLike, u: ArrayLike) -> Array:
    """Averaged <D(u)> = pi k t1 - k1 k2 Omega0^2 / 2 - 2 k t1 u [rad^2/s^2] (000 eq. 36b).

    Eq. (36a) with sin^2 u replaced by its mean 1/2.
    """
    c = craft
    t1 = T1 / c.A
    return jnp.pi * c.k_x * t1 - 0.5 * c.k1 * c.k2 * Omega0**2 - 2 * c.k_x * t1 * u


def omega1_squared_at_u0(craft: Spacecraft, Omega0: ArrayLike, T1: ArrayLike) -> Array:
    """omega1^2 at the instant u = 0 after a pure flat spin Omega0 [rad/s] (000 eq. 35).

    pi t1 / k - k1 Omega0^2 / k3 [rad^2/s^2], t1 = T1/A, T1 [N m]: eq. (18) at u = 0.
    """
    c = craft
    return jnp.pi * (T1 / c.A) / c.k_x - c.k1 * Omega0**2 / c.k3


def u_approx(
    craft: Spacecraft, Omega0: ArrayLike, T1: ArrayLike, t: ArrayLike, t_u0: ArrayLike
) -> Array:
    """Approximate u(t) [rad] after the crossing u(t_u0) = 0, flat-spin start (000 eq. 38).

    Exact solution of du/dt = -sqrt(<D(u)>) (eqs. 36b, 37a) with <D> = e - f u,
    e = pi k t1 - k1 k2 Omega0^2 / 2, f = 2 k t1:
    -u = sqrt(e) tau + (k t1 / 2) tau^2, tau = t - t_u0 [s] >= 0. The printed eq. (38) puts
    the whole right side under the root, which is not dimensionally consistent (rad^2/s
    plus rad); this is the form its own derivation gives. Negative after the transition.
    """
    c = craft
    t1 = T1 / c.A
    e = jnp.pi * c.k_x * t1 - 0.5 * c.k1 * c.k2 * Omega0**2
    tau = t - t_u0
    return -(jnp.sqrt(e) * tau + 0.5 * c.k_x * t1 * tau**2)


# -- evolution of the nutation (eqs. 39-44) ------------------------------------------------


def mean_h_yz_squared(craft: Spacecraft, omega0: ArrayLike) -> Array:
    """<h_yz^2> over one revolution in u = A dE (B/(B-A) + C/(C-A)) [N^2 m^2 s^2] (000 eq. 41)."""
    c = craft
    return c.A * delta_E(craft, omega0) * (c.B / (c.B - c.A) + c.C / (c.C - c.A))


def averaged_nutation(craft: Spacecraft, omega0: ArrayLike, T1: ArrayLike, u: ArrayLike) -> Array:
    """Averaged nutation about x, <nu(u)> [rad] (000 eqs. 41-44).

    arctan(sqrt(<h_yz^2>) / (A <w1(u)>)) with <|h_yz|> ~ sqrt(<h_yz^2>) (eq. 42) and
    <w1(u)>^2 = Omega_c^2/k^2 - 2 t1 u / k, i.e. eq. (18) without its (K0/k^2) cos 2u term
    (eq. 43). Meant for u well after the transition (u << 0), where <w1> is real; elsewhere
    <w1> is clipped at 0, giving 90 deg.
    """
    c = craft
    k = c.k_x
    w1_mean2 = Omega_c2(craft, omega0, T1) / k**2 - 2 * (T1 / c.A) * u / k
    w1_mean = jnp.sqrt(jnp.maximum(w1_mean2, 0.0))
    return jnp.arctan2(jnp.sqrt(mean_h_yz_squared(craft, omega0)), c.A * w1_mean)


# -- Appendix A: the reference inertia --------------------------------------------------


def I_nor(craft: Spacecraft) -> Array:
    """Normalised reference inertia I_nor = I_ref / C [-] (000 eq. A.2)."""
    return craft.I_ref / craft.C


def inor_curve_residual(x: ArrayLike, y: ArrayLike, I_nor: ArrayLike) -> Array:
    """Left side of 000 eq. (A.1) at x = A/C, y = B/C; zero on the curve of constant I_nor.

    x^2 y - x y^2 + (1 - I_nor^2) y^2 - x y + 2 I_nor^2 y - I_nor^2; it is
    (y - x)(1 - x) y - I_nor^2 (1 - y)^2, eq. (21) squared and divided by C^2.
    """
    s = I_nor**2
    return x**2 * y - x * y**2 + (1 - s) * y**2 - x * y + 2 * s * y - s


def inor_curve(I_nor: ArrayLike, x: ArrayLike) -> Array:
    """y = B/C on the curve of constant I_nor at x = A/C in (0, 1) (000 eq. A.1, Fig. A.1).

    Eq. (A.1) is the quadratic alpha y^2 + beta y - I_nor^2 = 0 with alpha = 1 - x - I_nor^2,
    beta = x^2 - x + 2 I_nor^2. Its left side is -I_nor^2 (1 - x)^2 < 0 at y = x and
    (1 - x)^2 > 0 at y = 1, so exactly one root lies in (x, 1), the physical B/C. Written as
    2 I_nor^2 / (beta + sqrt(beta^2 + 4 alpha I_nor^2)), which is also valid at alpha = 0.
    The triangle inequality (y >= 1 - x) is not imposed.
    """
    s = I_nor**2
    alpha = 1 - x - s
    beta = x**2 - x + 2 * s
    return 2 * s / (beta + jnp.sqrt(beta**2 + 4 * alpha * s))
