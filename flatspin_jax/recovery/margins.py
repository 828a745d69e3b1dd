"""Smooth fast-recovery margins of one trajectory: the constraints of the design searches.

See :func:`recovery_margins` and :class:`RecoveryMargins`.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from ..physics.body import Spacecraft
from ..physics.dynamics import euler_rates
from .events import find_event, metrics_from_trajectory
from .simulate import DEFAULT_OPTIONS, dynamic_scalar, simulate

__all__ = ["RecoveryMargins", "recovery_margins"]

_MARGIN_SAMPLES = 4096  # w1' samples over [0, t_end] that seed the search for its minimum
_MARGIN_BISECTION = 48


class RecoveryMargins(NamedTuple):
    """Smooth fast-recovery margins of one trajectory (:func:`recovery_margins`).

    * ``fast_margin`` [rad/s^2] - the least w1' between the first peak of w1' after the
      first w1 minimum and the separatrix crossing t_sep. > 0: w1' does not return to zero
      before the crossing, so there is no second w1 minimum before it: a fast recovery
      (classify.py). < 0 at an interior minimum: the second w1 minimum comes first: slow.
      NaN without a crossing (no recovery).
    * ``w1_first_min`` [rad/s] - w1 at its first minimum. >= 0 is 001 sec. 3.3's
      *sufficient* condition (the transition at the first minimum, T > T** for T2 > 0,
      T1 > T1* on the T1 axis); in the 4th quadrant (T2 < 0) fast recoveries also occur
      with w1_first_min < 0 (measured: |T| = 12.5 N m, -alpha = 30-40 deg, w1_first_min
      = -0.063 to -0.033 rad/s), so it is not the classify rule.
    * ``t_fast_margin`` [s] - the time of the least w1' (``fast_margin``).
    * ``metrics`` - the :class:`~flatspin_jax.recovery.events.RecoveryMetrics` of the same solve.
    """

    fast_margin: jax.Array
    w1_first_min: jax.Array
    t_fast_margin: jax.Array
    metrics: object


def _margins_from_trajectory(craft, traj, metrics):
    inertia, torque = traj.inertia, traj.torque
    sg = jax.lax.stop_gradient

    def w1dot(y):
        return euler_rates(inertia, torque, y)[0]

    def w1ddot(y):
        return jax.jvp(w1dot, (y,), (euler_rates(inertia, torque, y),))[1]

    t_sep, recovered = metrics.t_sep, metrics.recovered
    t_sep_safe = jnp.where(recovered, t_sep, traj.t_end)
    t_min1 = metrics.t_first_min_w1
    has_min1 = recovered & jnp.isfinite(t_min1) & (t_min1 < t_sep_safe)
    peak = find_event(traj, w1ddot, "down",
                      after_time=sg(jnp.where(jnp.isfinite(t_min1), t_min1, 0.0)))
    window = has_min1 & peak.found & (peak.t < t_sep_safe)
    t_a = sg(jnp.where(window, peak.t, 0.0))
    t_b = sg(t_sep_safe)
    # Dense samples of w1' on the window [t_a, t_b], then the bracketing zero of w1''
    # (- to +) around the least sample by bisection: the minimiser, stopped (envelope
    # theorem: the derivative of a minimum value is the partial derivative at the
    # minimiser).
    ts = jnp.linspace(0.0, 1.0, _MARGIN_SAMPLES) * traj.t_end
    inside = (ts >= t_a) & (ts <= t_b)
    ys = jax.vmap(traj.evaluate)(sg(ts))
    g = jnp.where(inside, jax.vmap(w1dot)(sg(ys)), jnp.inf)
    i = jnp.argmin(g)
    lo = jnp.clip(ts[jnp.maximum(i - 1, 0)], t_a, t_b)
    hi = jnp.clip(ts[jnp.minimum(i + 1, _MARGIN_SAMPLES - 1)], t_a, t_b)
    g_lo = w1ddot(sg(traj.evaluate(lo)))
    g_hi = w1ddot(sg(traj.evaluate(hi)))
    bracketed = (g_lo < 0) & (g_hi > 0)

    def bisect(_, ab):
        a, b = ab
        m = 0.5 * (a + b)
        neg = w1ddot(sg(traj.evaluate(m))) < 0
        return jnp.where(neg, m, a), jnp.where(neg, b, m)

    a, b = jax.lax.fori_loop(0, _MARGIN_BISECTION, bisect, (lo, hi))
    t_in = sg(0.5 * (a + b))
    # Without an interior minimum the least value sits at an end of the window: at t_sep
    # the (differentiable) crossing time carries its own derivative; at the peak the
    # envelope theorem again applies.
    t_left = jnp.where(peak.found, peak.t, 0.0)
    t_w = jnp.where(bracketed, t_in, jnp.where(hi >= t_b, t_sep_safe, t_left))
    in_window = w1dot(traj.evaluate(t_w))
    # The crossing before the first peak of w1' after the first w1 minimum: the window is
    # empty and the margin is that peak value (continuous with the window minimum as
    # t_sep -> peak). No w1 minimum before the crossing: m1 = T1/A (w1' at t = 0).
    at_peak = w1dot(traj.evaluate(t_left))
    m1 = torque[0] / inertia[0]
    value = jnp.where(window, in_window, jnp.where(has_min1 & peak.found, at_peak, m1))
    t_m = jnp.where(window, t_w, jnp.where(has_min1 & peak.found, t_left, 0.0))
    return (jnp.where(recovered, value, jnp.nan), jnp.where(recovered, t_m, jnp.nan))


def recovery_margins(craft: Spacecraft, omega0, torque, *, t_end=200.0, options=None):
    """Fast-recovery margins (:class:`RecoveryMargins`) of the recovery from ``omega0``
    [rad/s] under the constant body-fixed ``torque`` [N m] over [0, ``t_end``] s.

    Differentiable in ``craft``, ``omega0`` and ``torque``; for ``jax.jacfwd`` pass
    ``options=SolverOptions(adjoint=diffrax.ForwardMode())`` (as for recovery_metrics).
    Why ``fast_margin`` and not t_second_min_w1 - t_sep: the fast zone ends where the
    second w1 minimum is *born* (w1' touches zero from above, a fold), so t_second_min_w1
    jumps from a finite value to "none" there (measured at |T| = 12.5 N m: 38.3 s to NaN
    between -alpha = 28 and 30 deg) and the timing difference is not a continuous margin;
    the least w1' goes through zero continuously at the same boundary.
    """
    opts = DEFAULT_OPTIONS if options is None else options
    return _recovery_margins(craft, omega0, torque, dynamic_scalar(t_end), opts)


@eqx.filter_jit
def _recovery_margins(craft, omega0, torque, t_end, options):
    traj = simulate(craft, omega0, torque, t_end=t_end, options=options)
    metrics = metrics_from_trajectory(craft, traj)
    margin, t_m = _margins_from_trajectory(craft, traj, metrics)
    return RecoveryMargins(fast_margin=margin, w1_first_min=metrics.w1_first_min,
                           t_fast_margin=t_m, metrics=metrics)


