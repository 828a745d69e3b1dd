"""Design searches with optax: the torque direction that recovers fast with the least
residual dE_max(inf).

First search (issue 4, "residual"): at a given |T| [N m] in the equatorial plane, the angle
alpha of T = |T| (cos alpha, sin alpha, 0) (001 Table 2 convention, alpha < 0 toward -y)
minimising dE_max(inf) subject to a *fast* recovery (classify.py).

Method. The fast-recovery set in alpha is found first by classifying a grid of directions
(one vmapped batch); it is a union of intervals and every start is projected onto the
interval it lies in, so the constraint is enforced by projection and the search never
leaves the fast zone (where, at 16 N m, the slow zone beyond -alpha ~ 62 deg has lower but
useless residuals, 001 Table 2 row 70). Then projected Adam on -alpha [deg], multi-start
batched with vmap, the whole step (loss, gradient, update, projection) jitted, with an
exponentially decaying step size. Convergence:
every start moves less than ``tol_deg`` in one step, or ``max_steps``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .body import Spacecraft
from .classify import FAST_RECOVERY, motion_code
from .events import recovery_metrics
from .torque import polar_torque

__all__ = ["ResidualResult", "fast_intervals", "residual_search"]


class ResidualResult(NamedTuple):
    """Outcome of :func:`residual_search` (angles in deg, torque in N m, dE in N m)."""

    alpha_deg: float
    torque: tuple[float, float, float]
    dE_max_final: float
    t_sep: float
    motion: str
    converged: bool
    steps: int
    starts_deg: list[float]
    finals_deg: list[float]
    finals_dE: list[float]
    fast_intervals_deg: list[tuple[float, float]]


def _torque(magnitude, neg_alpha_deg):
    return polar_torque(magnitude, -jnp.deg2rad(neg_alpha_deg))


def fast_intervals(craft, omega0, magnitude, *, lo_deg=0.0, hi_deg=90.0, n=91, t_end=200.0):
    """Intervals of -alpha [deg] in [lo, hi] whose grid points all recover fast, at |T| =
    ``magnitude`` [N m]. Interval ends are grid points (resolution (hi - lo)/(n - 1))."""
    grid = np.linspace(lo_deg, hi_deg, n)

    @jax.jit
    def classes(a):
        return jax.vmap(lambda x: motion_code(
            recovery_metrics(craft, omega0, _torque(magnitude, x), t_end=t_end)))(a)

    fast = np.asarray(classes(jnp.asarray(grid))) == FAST_RECOVERY
    out, start = [], None
    for i, f in enumerate(fast):
        if f and start is None:
            start = grid[i]
        if start is not None and (not f or i == n - 1):
            out.append((float(start), float(grid[i] if f else grid[i - 1])))
            start = None
    return out


def residual_search(
    craft: Spacecraft,
    omega0,
    magnitude: float,
    *,
    starts_deg=(40.0, 47.0, 54.0, 60.0),
    learning_rate: float = 1.0,
    decay: float = 0.96,
    max_steps: int = 150,
    tol_deg: float = 1e-3,
    t_end: float = 200.0,
    progress: bool = False,
) -> ResidualResult:
    """Minimise dE_max(inf) [N m] over the direction -alpha [deg] at |T| = ``magnitude``
    [N m], subject to a fast recovery (module docstring)."""
    if not (isinstance(magnitude, (int, float)) and math.isfinite(magnitude) and magnitude > 0):
        raise ValueError(f"torque magnitude must be a positive number [N m], got {magnitude!r}")
    intervals = fast_intervals(craft, omega0, magnitude, n=46, t_end=t_end)
    if not intervals:
        raise ValueError(f"no fast-recovery direction at |T| = {magnitude} N m")

    # Each start goes to the fast interval nearest to it; the interval is its box.
    lo, hi, x0 = [], [], []
    for s in starts_deg:
        a, b = min(intervals, key=lambda ab: 0.0 if ab[0] <= s <= ab[1] else
                   min(abs(s - ab[0]), abs(s - ab[1])))
        lo.append(a)
        hi.append(b)
        x0.append(min(max(s, a), b))
    lo, hi, x = (jnp.asarray(v, dtype=jnp.result_type(float)) for v in (lo, hi, x0))

    def loss(a):
        return recovery_metrics(craft, omega0, _torque(magnitude, a), t_end=t_end).dE_max_final

    # A decaying step damps Adam's oscillation about the optimum (measured: 135 steps at a
    # constant 0.5 deg, about 50 with this schedule).
    opt = optax.adam(optax.exponential_decay(learning_rate, transition_steps=1,
                                             decay_rate=decay, end_value=1e-3))
    state = jax.vmap(opt.init)(x)

    @eqx.filter_jit
    def step(x, state):
        val, g = jax.vmap(jax.value_and_grad(loss))(x)
        upd, state = jax.vmap(opt.update)(g, state)
        x_new = jnp.clip(optax.apply_updates(x, upd), lo, hi)
        return x_new, state, val

    converged, n = False, 0
    for n in range(1, max_steps + 1):
        x_new, state, val = step(x, state)
        moved = float(jnp.max(jnp.abs(x_new - x)))
        x = x_new
        if progress and (n % 10 == 0 or n == 1):
            print(f"  step {n:4d}: -alpha = {np.round(np.asarray(x), 3).tolist()} deg, "
                  f"dE_max(inf) = {np.round(np.asarray(val), 4).tolist()} N m", flush=True)
        if moved < tol_deg:
            converged = True
            break

    final = jax.vmap(lambda a: recovery_metrics(craft, omega0, _torque(magnitude, a),
                                                t_end=t_end))(x)
    codes = np.asarray(motion_code(final))
    dE = np.where(codes == FAST_RECOVERY, np.asarray(final.dE_max_final), np.inf)
    best = int(np.argmin(dE))
    a_best = float(x[best])
    T = _torque(magnitude, a_best)
    return ResidualResult(
        alpha_deg=-a_best,
        torque=tuple(float(t) for t in T),
        dE_max_final=float(dE[best]),
        t_sep=float(final.t_sep[best]),
        motion="fast_recovery" if codes[best] == FAST_RECOVERY else "other",
        converged=converged,
        steps=n,
        starts_deg=[float(s) for s in starts_deg],
        finals_deg=[float(v) for v in np.asarray(x)],
        finals_dE=[float(v) for v in np.asarray(final.dE_max_final)],
        fast_intervals_deg=intervals,
    )


# -- fast-recovery margins and the min-torque search (issue 4, second step) ----------------
#
# Appended below the residual search; see :func:`recovery_margins` and
# :func:`min_torque_search`.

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
    * ``metrics`` - the :class:`~flatspin_jax.events.RecoveryMetrics` of the same solve.
    """

    fast_margin: jax.Array
    w1_first_min: jax.Array
    t_fast_margin: jax.Array
    metrics: object


def _margins_from_trajectory(craft, traj, metrics):
    from .dynamics import euler_rates
    from .events import find_event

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
    from .simulate import DEFAULT_OPTIONS, dynamic_scalar

    opts = DEFAULT_OPTIONS if options is None else options
    return _recovery_margins(craft, omega0, torque, dynamic_scalar(t_end), opts)


@eqx.filter_jit
def _recovery_margins(craft, omega0, torque, t_end, options):
    from .events import metrics_from_trajectory
    from .simulate import simulate

    traj = simulate(craft, omega0, torque, t_end=t_end, options=options)
    metrics = metrics_from_trajectory(craft, traj)
    margin, t_m = _margins_from_trajectory(craft, traj, metrics)
    return RecoveryMargins(fast_margin=margin, w1_first_min=metrics.w1_first_min,
                           t_fast_margin=t_m, metrics=metrics)


class MinTorqueResult(NamedTuple):
    """Outcome of :func:`min_torque_search` (torque in N m, angles in deg, times in s).

    ``magnitude`` is the feasible end of the final bracket (a fast recovery at
    ``alpha_deg``); ``bracket`` = (infeasible, feasible) magnitudes; ``fast_margin`` the
    smooth margin [rad/s^2] there (:func:`recovery_margins`, >= 0 up to ``tol``).
    """

    magnitude: float
    alpha_deg: float
    torque: tuple[float, float, float]
    t_sep: float
    motion: str
    fast_margin: float
    dE_max_final: float
    bracket: tuple[float, float]
    converged: bool
    iterations: int


def min_torque_search(
    craft: Spacecraft,
    omega0,
    *,
    alpha_range_deg: tuple[float, float] = (-90.0, 0.0),
    n_alpha: int = 46,
    magnitude_bracket: tuple[float, float] | None = None,
    tol: float = 1e-3,
    alpha_tol_deg: float = 1e-3,
    max_iter: int = 60,
    t_end: float = 200.0,
    progress: bool = False,
) -> MinTorqueResult:
    """Smallest equatorial torque |T| [N m] (and its direction alpha [deg], T = |T| (cos
    alpha, sin alpha, 0)) that still gives a fast recovery (classify.py rule).

    Formulation. With the smooth margin m(|T|, alpha) = ``fast_margin`` of
    :func:`recovery_margins` (> 0 exactly where the recovery is fast, continuous across
    the fast/slow boundary), the fast set at |T| is {alpha : m > 0}, an interval that
    shrinks to a point at the minimum: h(|T|) = max_alpha m(|T|, alpha) changes sign at
    the minimal |T|, and the direction there is the maximiser. So:

    * inner: h(|T|) by a vmapped grid of ``n_alpha`` directions over ``alpha_range_deg``
      (the default covers the 4th quadrant, T1 > 0 > T2, where 001 sec. 3.4 places fast
      recoveries below T1*), then golden-section refinement of the best grid point's
      neighbours until the alpha bracket is < ``alpha_tol_deg``;
    * outer: a sign-changing bracket [|T|_lo, |T|_hi] (default [0.25, 1.05] T1*, with
      T1* from 000 eqs. 25-27: h(1.05 T1*) > 0 on the T1 axis), narrowed by the Illinois
      variant of regula falsi on h (bisection while h is NaN, i.e. no recovery at any
      grid direction) until |T|_hi - |T|_lo < ``tol`` [N m].

    Converged means the bracket met ``tol``. The returned ``magnitude`` is |T|_hi, the
    feasible end, and ``alpha_deg`` its maximiser (a fast recovery). The grid only has to
    land in the basin of the maximiser (m is unimodal in alpha near the minimum, measured
    on the paper craft); the grid resolution does not limit the accuracy.
    ``progress=True`` prints one line per iteration.
    """
    from .analytic.minor_axis import critical_torque

    w0 = jnp.asarray(omega0)
    lo_a, hi_a = (float(v) for v in alpha_range_deg)
    if not (math.isfinite(lo_a) and math.isfinite(hi_a) and lo_a < hi_a):
        raise ValueError(f"alpha_range_deg must be an increasing pair, got {alpha_range_deg!r}")
    if not tol > 0:
        raise ValueError(f"tol must be positive [N m], got {tol!r}")
    if magnitude_bracket is None:
        t_star = float(critical_torque(craft, w0)[0])
        magnitude_bracket = (0.25 * t_star, 1.05 * t_star)
    m_lo, m_hi = (float(v) for v in magnitude_bracket)
    if not 0 < m_lo < m_hi:
        raise ValueError(f"magnitude_bracket must satisfy 0 < lo < hi, got {magnitude_bracket!r}")
    grid = jnp.asarray(np.linspace(lo_a, hi_a, n_alpha))
    step = (hi_a - lo_a) / (n_alpha - 1)

    def margin(mag, a_deg):
        return recovery_margins(craft, w0, polar_torque(mag, jnp.deg2rad(a_deg)),
                                t_end=t_end).fast_margin

    grid_margins = jax.jit(jax.vmap(margin, in_axes=(None, 0)))
    one_margin = jax.jit(margin)

    def finite(v):
        return v if math.isfinite(v) else -math.inf

    def h(mag):
        """max over alpha of the margin at |T| = mag: (value, maximiser [deg])."""
        gm = np.asarray(grid_margins(jnp.asarray(mag), grid))
        gm = np.where(np.isfinite(gm), gm, -np.inf)
        i = int(np.argmax(gm))
        if not np.isfinite(gm[i]):
            return -math.inf, float(grid[i])
        a, b = max(float(grid[i]) - step, lo_a), min(float(grid[i]) + step, hi_a)
        r = (math.sqrt(5.0) - 1.0) / 2.0
        x1, x2 = b - r * (b - a), a + r * (b - a)
        f1, f2 = finite(float(one_margin(mag, x1))), finite(float(one_margin(mag, x2)))
        while b - a > alpha_tol_deg:
            if f1 >= f2:
                b, x2, f2 = x2, x1, f1
                x1 = b - r * (b - a)
                f1 = finite(float(one_margin(mag, x1)))
            else:
                a, x1, f1 = x1, x2, f2
                x2 = a + r * (b - a)
                f2 = finite(float(one_margin(mag, x2)))
        best = max((f1, x1), (f2, x2), (float(gm[i]), float(grid[i])))
        return best

    h_hi, a_hi = h(m_hi)
    if not h_hi > 0:
        raise ValueError(f"no fast-recovery direction at the upper bracket |T| = {m_hi} N m")
    h_lo, _ = h(m_lo)
    if h_lo > 0:
        raise ValueError(f"the lower bracket |T| = {m_lo} N m already recovers fast")

    side, n, converged = 0, 0, False
    for n in range(1, max_iter + 1):
        if m_hi - m_lo < tol:
            converged = True
            break
        if math.isfinite(h_lo):
            # Illinois: halve the weight of an end that is kept twice in a row.
            w_lo = h_lo * (0.5 if side == -1 else 1.0)
            w_hi = h_hi * (0.5 if side == +1 else 1.0)
            m_new = m_lo + (m_hi - m_lo) * (-w_lo) / (w_hi - w_lo)
            m_new = min(max(m_new, m_lo + 1e-3 * (m_hi - m_lo)), m_hi - 1e-3 * (m_hi - m_lo))
        else:
            m_new = 0.5 * (m_lo + m_hi)
        h_new, a_new = h(m_new)
        if h_new > 0:
            m_hi, h_hi, a_hi, side = m_new, h_new, a_new, -1
        else:
            m_lo, h_lo, side = m_new, h_new, +1
        if progress:
            print(f"  iter {n:3d}: |T| in [{m_lo:.6f}, {m_hi:.6f}] N m, alpha = {a_hi:.4f} "
                  f"deg, max margin = {h_new:+.3e} rad/s^2", flush=True)
    else:
        converged = m_hi - m_lo < tol

    T = polar_torque(m_hi, jnp.deg2rad(a_hi))
    met = recovery_margins(craft, w0, T, t_end=t_end)
    code = int(motion_code(met.metrics))
    return MinTorqueResult(
        magnitude=float(m_hi),
        alpha_deg=float(a_hi),
        torque=tuple(float(t) for t in T),
        t_sep=float(met.metrics.t_sep),
        motion={0: "no_recovery", 1: "fast_recovery", 2: "slow_recovery"}[code],
        fast_margin=float(met.fast_margin),
        dE_max_final=float(met.metrics.dE_max_final),
        bracket=(float(m_lo), float(m_hi)),
        converged=converged,
        iterations=n,
    )
