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
from .classify import is_fast
from .crossings import bisect_sign, hermite_extremum
from .events import find_event, metrics_from_trajectory, spin_up_side, with_nan_gradients
from .simulate import DEFAULT_OPTIONS, dynamic_scalar, simulate

__all__ = ["RecoveryMargins", "recovery_margins"]


class RecoveryMargins(NamedTuple):
    """Smooth fast-recovery margins of one trajectory (:func:`recovery_margins`).

    * ``fast_margin`` [rad/s^2] - > 0 exactly for a fast recovery (classify.py), < 0 for
      a slow one, continuous across the fast/slow border; NaN without a crossing (no
      recovery). Built from mu, the least w1' over the window [first peak of w1' after
      the first w1 minimum, t_sep] (w1' at that peak if the crossing comes first, |m1|
      without a w1 minimum before the crossing), and the timing term
      tau = c (t_2min - t_sep), t_2min the second w1 minimum, c = |w1''(t_2min)| with
      its gradient stopped (so tau ~ -w1'(t_sep) [rad/s^2] when t_2min is near t_sep):

      - fast: mu if mu > 0, else min(-mu, tau) (-mu without a second minimum in the
        horizon). mu <= 0 here means w1' turned negative before t_sep but the second
        minimum (its return to zero) comes after the crossing;
      - slow: max(mu, tau) (both < 0).

      It goes through zero where the class changes: at a fold (the second minimum is
      born inside the window, mu -> 0) and where t_2min passes t_sep (tau -> 0). It also
      touches zero inside the fast zone where w1' turns negative right at t_sep (mu -> 0
      from both sides), as the least w1' alone did.
    * ``w1_first_min`` [rad/s] - w1 at its first minimum. >= 0 is 001 sec. 3.3's
      *sufficient* condition (the transition at the first minimum, T > T** for T2 > 0,
      T1 > T1* on the T1 axis); in the 4th quadrant (T2 < 0) fast recoveries also occur
      with w1_first_min < 0 (measured: |T| = 12.5 N m, -alpha = 30-40 deg, w1_first_min
      = -0.063 to -0.033 rad/s), so it is not the classify rule. For T1 < 0 the minimum
      is that of -w1 and w1 is reported as it is, so the condition reads w1_first_min
      <= 0 there (:func:`~flatspin_jax.recovery.events.spin_up_side`).
    * ``t_fast_margin`` [s] - the time of the least w1' (``fast_margin``).
    * ``metrics`` - the :class:`~flatspin_jax.recovery.events.RecoveryMetrics` of the same solve.
    """

    fast_margin: jax.Array
    w1_first_min: jax.Array
    t_fast_margin: jax.Array
    metrics: object


def _least_rate(traj, w1dot, w1ddot, t_a, t_b):
    """(t, value) of the least w1' on [t_a, t_b] (stopped times; the value is evaluated
    by the caller). Candidates: the window ends, the saved step ends inside the window and
    the interior minima of w1' in the steps (w1'' from - to + between the step ends, at
    most one per step: :mod:`.crossings`), ranked by their cubic Hermite estimates; the
    least is refined by bisection on w1'' (the dense interpolant)."""
    sg = jax.lax.stop_gradient
    ts, ys = sg(traj.ts), sg(traj.ys)
    valid = jnp.isfinite(ts)
    safe_ys = jnp.where(valid[:, None], ys, ys[0])
    g = jnp.where(valid, jax.vmap(w1dot)(safe_ys), jnp.inf)
    d = jnp.where(valid, jax.vmap(w1ddot)(safe_ys), jnp.nan)
    safe_ts = jnp.where(valid, ts, t_b)
    inside = (safe_ts >= t_a) & (safe_ts <= t_b) & valid
    g_end = jnp.where(inside, g, jnp.inf)
    a, b = safe_ts[:-1], safe_ts[1:]
    h = b - a
    has_min = valid[1:] & (d[:-1] < 0) & (d[1:] > 0)
    tau, g_e = hermite_extremum(h, g[:-1], g[1:], jnp.where(has_min, d[:-1], -1.0),
                                jnp.where(has_min, d[1:], 1.0))
    t_e = a + tau
    g_e = jnp.where(has_min & (t_e >= t_a) & (t_e <= t_b), g_e, jnp.inf)
    i = jnp.argmin(g_e)
    lo = jnp.clip(a[i], t_a, t_b)
    hi = jnp.clip(b[i], t_a, t_b)

    def rate2(t):
        return w1ddot(sg(traj.evaluate(t)))

    f_lo = rate2(lo)
    t_in = bisect_sign(rate2, lo, hi, f_lo)
    t_in = jnp.where((f_lo < 0) & (rate2(hi) > 0), t_in, jnp.where(f_lo >= 0, lo, hi))
    g_in = jnp.where(jnp.isfinite(g_e[i]), w1dot(sg(traj.evaluate(t_in))), jnp.inf)
    j = jnp.argmin(g_end)
    t_j = safe_ts[j]
    g_ends = [w1dot(sg(traj.evaluate(t_a))), w1dot(sg(traj.evaluate(t_b))), g_in, g_end[j]]
    times = [t_a, t_b, t_in, t_j]
    k = jnp.argmin(jnp.stack(g_ends))
    return sg(jnp.stack(times)[k]), k


def _margins_from_trajectory(craft, traj, metrics):
    inertia, torque = traj.inertia, traj.torque
    sg = jax.lax.stop_gradient
    side = spin_up_side(torque)

    def w1dot(y):  # of side w1, as the events (events.spin_up_side)
        return side * euler_rates(inertia, torque, y)[0]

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
    t_b = sg(jnp.where(window, t_sep_safe, 1.0))
    t_w, k = _least_rate(traj, w1dot, w1ddot, t_a, t_b)
    # At t_sep the (differentiable) crossing time carries its own derivative; elsewhere
    # the envelope theorem applies (the derivative of a minimum value is the partial
    # derivative at the stopped minimiser).
    t_w = jnp.where(window & (k == 1), t_sep_safe, t_w)
    mu = w1dot(traj.evaluate(t_w))
    # The crossing before the first peak of w1' after the first w1 minimum: the window is
    # empty and mu is that peak value (continuous with the window minimum as t_sep ->
    # peak). No w1 minimum before the crossing: |m1| = |T1|/A (w1' at t = 0).
    t_left = jnp.where(peak.found, peak.t, 0.0)
    at_peak = w1dot(traj.evaluate(t_left))
    m1 = jnp.abs(torque[0] / inertia[0])
    mu = jnp.where(window, mu, jnp.where(has_min1 & peak.found, at_peak, m1))
    t_m = jnp.where(window, t_w, jnp.where(has_min1 & peak.found, t_left, 0.0))
    # Agreement with the class rule (recovery_margins docstring): the timing term
    # c (t_2min - t_sep), c = w1''(t_2min) stopped, takes over where w1' is negative in
    # the window but the second minimum still comes after the crossing (fast) or where
    # it precedes the crossing (slow).
    t2 = metrics.t_second_min_w1
    has2 = jnp.isfinite(t2)
    t2_safe = jnp.where(has2, t2, 0.0)
    c = sg(jnp.maximum(jnp.abs(w1ddot(traj.evaluate(sg(t2_safe)))), 1e-300))
    timing = c * (t2_safe - t_sep_safe)
    fast = is_fast(metrics)
    pos = jnp.where(mu > 0, mu, jnp.where(has2, jnp.minimum(-mu, timing), -mu))
    neg = jnp.where(mu < 0, jnp.maximum(mu, timing), timing)
    margin = jnp.where(fast, pos, neg)
    return (jnp.where(recovered, margin, jnp.nan), jnp.where(recovered, t_m, jnp.nan))


def recovery_margins(craft: Spacecraft, omega0, torque, *, t_end=200.0, options=None):
    """Fast-recovery margins (:class:`RecoveryMargins`) of the recovery from ``omega0``
    [rad/s] under the constant body-fixed ``torque`` [N m] over [0, ``t_end``] s.

    Differentiable in ``craft``, ``omega0`` and ``torque``; for ``jax.jacfwd`` pass
    ``options=SolverOptions(adjoint=diffrax.ForwardMode())`` (as for recovery_metrics).
    Why not t_second_min_w1 - t_sep alone: the fast zone ends where the second w1
    minimum is *born* (w1' touches zero from above, a fold), so t_second_min_w1 jumps
    from a finite value to "none" there (measured at |T| = 12.5 N m: 38.3 s to NaN
    between -alpha = 28 and 30 deg) and the timing difference is not a continuous
    margin; the least w1' goes through zero continuously at that boundary. Where the
    second minimum instead moves through t_sep (|T| = 32.4 N m, -alpha ~ 82.8 deg), the
    least w1' is negative on both sides and the timing term carries the sign.

    The least w1' is found on the step grid (:mod:`.crossings`): the window ends, the
    saved step ends inside it and the in-step minima of w1' (w1'' from - to + between
    step ends), ranked by their Hermite estimates, the least refined by bisection on
    w1'' on the dense interpolant.
    """
    opts = DEFAULT_OPTIONS if options is None else options
    return _recovery_margins(craft, omega0, torque, dynamic_scalar(t_end), opts)


@eqx.filter_jit
def _recovery_margins(craft, omega0, torque, t_end, options):
    traj = simulate(craft, omega0, torque, t_end=t_end, options=options)
    # The margins select on the events' found flags themselves: they read the plain
    # metrics (no 0 x NaN from an unselected side), the caller gets the NaN-gradient ones.
    metrics = metrics_from_trajectory(craft, traj, nan_gradients=False)
    margin, t_m = _margins_from_trajectory(craft, traj, metrics)
    metrics = with_nan_gradients(metrics)
    return RecoveryMargins(fast_margin=margin, w1_first_min=metrics.w1_first_min,
                           t_fast_margin=t_m, metrics=metrics)


