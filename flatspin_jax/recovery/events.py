"""Recovery events and metrics of one trajectory, each differentiable.

Events are zeros of real-valued condition functions g(omega):

==================  =========================================  ==========================
event               condition g                                sign change
==================  =========================================  ==========================
local min of w1     w1' = m1 - k1 w2 w3 (000 eq. 4a)           - to +
separatrix (t_sep)  dE_sep = H^2/2B - E (001 eq. 20b)          + to - (first)
w3 = 0              w3                                         either (first)
w2 = 0 after it     w2                                         either (first after w3=0)
==================  =========================================  ==========================

How: one solve saves every accepted step; the conditions and their rates (from the Euler
field) at the saved step ends select the candidate steps, by the in-step definition of
:mod:`flatspin_jax.recovery.crossings` that the Taylor engine shares (a sign change at the
step ends, or a dip inside one step that reaches the other sign); the first candidate
that holds a root is found in time order and the root bisected on the dense
interpolant. Gradients come from one Newton step written with stop-gradients,

    t* = sg(t_r) - g(y(sg(t_r); theta)) / sg(dg/dt),    dg/dt = grad g . f(y),

whose value is t_r and whose derivative is the implicit-function-theorem derivative
-(dg/dtheta)/(dg/dt). Several events therefore come from a single solve, each with
correct gradients under ``grad``, ``jacfwd`` (with ``adjoint=diffrax.ForwardMode()``) and
``vmap``. An event not found within the horizon is NaN with ``found = False``.

**No event, no gradient.** A metric whose event did not occur is NaN, and so is its
derivative: :func:`metrics_from_trajectory` adds to each such field dE_max_end times a
mask that is 0 where its event was found and NaN where not (:func:`nan_unless`), so
``jax.grad`` of ``t_sep`` or ``dE_max_final`` without a crossing is NaN, not the 0.0 that
a bare ``jnp.where(found, x, nan)`` gives (an optimizer would read 0.0 as a flat optimum).
Where the event occurs the mask is exactly 0.0: values and derivatives are unchanged. The
mask is per trajectory, so under ``vmap`` only the lanes without the event get NaN
derivatives; under ``grad`` of one field and under ``jacfwd`` the always-defined fields
(``dE_max_initial``, ``dE_max_end``) and the fields of events that did occur keep finite
derivatives. A zero cotangent sent to a masked field does not remove its NaN (0 x NaN =
NaN): ``jnp.where(m.recovered, m.t_sep, 0.0)`` and ``jax.jacrev`` of a stack of fields
(each row sends zeros to the other fields) are NaN wherever a masked field's event is
missing. A consumer that selects on the found flags itself and wants the plain derivative
0 there uses ``metrics_from_trajectory(..., nan_gradients=False)``, as :mod:`.margins`
does; :func:`find_event` keeps the plain ``where`` for the same reason (its callers
select on ``found``).

Asymptotic metrics (after recovery, 001 secs. 4-5): with w1 ~ m1 (t - t_s) + periodic and
dE_max(t) oscillating about dE_max(inf) with amplitude ~1/w1, both estimators remove the
leading periodic term analytically (integration by parts of the alpha-phi equations, 001
eqs. 32-35) on samples of the tail window [0.7 t_end, t_end]:

* alpha(inf) ~ alpha(t) + (m2 w3 - m3 w2)/(alpha w1), dE_c = (BC/2A) alpha^2 (eq. 29); the
  remaining bias falls off as 1/w1^2, so dE_max(inf) is the intercept of the least-squares
  line dE_c = dE_inf + c / w1^2 (linear in the data, so differentiable);
* t_s ~ t - (w1 - d1)/m1 with d1 = k1 (k2 w3^2 - k3 w2^2)/(4 k2 k3 w1) (from eq. 35),
  averaged over the last tenth of the horizon.

Measured error at t_end = 200 s against 1500-3000 s runs (tests/test_paper_001.py): below
0.05 % for dE_max(inf) on every fast-recovery row of 001 Table 2 and for T = (10, -10) N m
(4.87532 vs 4.8753 N m), below 0.001 s for t_s. A recovery late in the horizon is not yet
asymptotic (001 Table 2 row 70 deg: 0.052 vs 0.084 N m): ``dE_max_final_spread``, the half
range of the corrected samples, bounds the error in every case we measured; treat a spread
comparable to the value as "extend t_end". :mod:`flatspin_jax.recovery.converge` does
that: an error bound from the estimates at nested horizons, and the horizon doubled per case
until the bound meets a tolerance. The Taylor engine reads this same estimator (the same
768 sample times, terms and fit) from running sums as its lanes pass the windows
(flatspin_jax/batch/tail.py).
"""

from __future__ import annotations

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from ..physics.body import Spacecraft, delta_E_max, delta_E_sep
from ..physics.dynamics import euler_rates
from .crossings import bisect_sign, crosses, dip_screen, first_root
from .simulate import DEFAULT_OPTIONS, SolverOptions, Trajectory, dynamic_scalar, simulate

__all__ = [
    "RecoveryMetrics",
    "recovery_metrics",
    "metrics_from_trajectory",
    "find_event",
    "spin_up_side",
    "EventTime",
    "nan_unless",
    "with_nan_gradients",
    "Float32Warning",
]


class Float32Warning(UserWarning):
    """:func:`recovery_metrics` ran in float32 because ``jax_enable_x64`` is off."""


def nan_unless(found: ArrayLike, x: ArrayLike, anchor: ArrayLike) -> Array:
    """``x`` where ``found``, else NaN - with a NaN derivative there too.

    ``where(found, x, 0) + anchor * where(found, 0, nan)``. ``anchor`` is a finite scalar
    that depends differentiably on every input (the metrics use dE_max_end, the energy at
    the end of the solve). Found: ``x + anchor * 0 = x`` and the derivative
    ``dx + d(anchor) * 0 = dx``, both exactly. Not found: the value is NaN and so is the
    derivative ``d(anchor) * nan`` under ``grad`` (the cotangent reaches the inputs through
    the anchor: a plain ``where(found, x, nan)`` sends them 0, and so would a NaN factor on
    ``x``, whose own derivative is 0 where no event was located), ``jacfwd`` and ``jvp``.
    ``found`` is boolean, a constant of the differentiation.
    """
    found = jnp.asarray(found)
    x = jnp.asarray(x)
    mask = jnp.where(found, jnp.zeros((), x.dtype), jnp.full((), jnp.nan, x.dtype))
    return jnp.where(found, x, jnp.zeros((), x.dtype)) + jnp.asarray(anchor, x.dtype) * mask


class EventTime(eqx.Module):
    """A located event: time [s] (NaN if not found), found flag, index of its step."""

    t: Array
    found: Array
    index: Array


def find_event(
    traj: Trajectory,
    cond,
    direction: str = "either",
    *,
    after_index: ArrayLike | None = None,
    after_time: ArrayLike | None = None,
) -> EventTime:
    """First zero of ``cond(omega)`` along ``traj`` with the given sign ``direction``
    ('down' = + to -, 'up' = - to +, 'either'), optionally only in steps after
    ``after_index`` and roots after ``after_time`` [s]. Differentiable (module docstring).

    Inside-step roots count (:mod:`flatspin_jax.recovery.crossings`): the candidates are
    the steps with a sign change at their ends and the steps whose dip passes the
    Hermite screen; a ``while_loop`` visits them in time order, refines each on the
    dense interpolant (the extremum as the root of dg/dt, then g there) and stops at the
    first that holds a root of ``direction``, which is then bisected. Candidates are few,
    so the loop is short; the padded step buffer is only scanned, never bisected.
    """
    sg = jax.lax.stop_gradient
    ts, ys = sg(traj.ts), sg(traj.ys)
    inertia, torque = sg(traj.inertia), sg(traj.torque)
    n = ts.shape[0] - 1
    valid = jnp.isfinite(ts)
    safe_ys = jnp.where(valid[:, None], ys, ys[0])

    def rate(y):  # dg/dt from the Euler field, not from the interpolant
        return jax.jvp(cond, (y,), (euler_rates(inertia, torque, y),))[1]

    def g_at(t):
        return cond(sg(traj.evaluate(t)))

    def rate_at(t):
        return rate(sg(traj.evaluate(t)))

    g = jax.vmap(cond)(safe_ys)
    d = jax.vmap(rate)(safe_ys)
    g = jnp.where(valid, g, jnp.nan)  # NaN compares False: no event in the padding
    d = jnp.where(valid, d, jnp.nan)
    safe_ts = jnp.where(valid, ts, 0.0)
    h = safe_ts[1:] - safe_ts[:-1]
    g_a, g_b, d_a, d_b = g[:-1], g[1:], d[:-1], d[1:]
    cand = crosses(g_a, g_b, direction) | dip_screen(h, g_a, g_b, d_a, d_b)
    idx = jnp.arange(n)
    start = jnp.zeros((), idx.dtype)
    if after_index is not None:
        start = jnp.maximum(start, jnp.asarray(after_index, idx.dtype))
    t_after = None
    if after_time is not None:
        t_after = sg(jnp.asarray(after_time, ts.dtype))
        after_ok = valid[1:] & (ts[1:] > t_after)
        # The step holding after_time is cut there: its ends say nothing about its
        # remaining part, so it is always a candidate.
        first_after = jnp.argmax(after_ok & (idx >= start))
        cand = cand | ((idx == first_after) & jnp.any(after_ok))
        cand = cand & after_ok
    cand = cand & (idx >= start) & valid[1:]

    def visit(i):
        """Refine candidate step i: (found, lo, hi, g(lo)) of its first wanted root."""
        a, b = ts[i], ts[i + 1]
        ga, gb, da, db = g[i], g[i + 1], d[i], d[i + 1]
        if t_after is not None:
            cut = t_after > a
            a = jnp.where(cut, t_after, a)
            ga = jnp.where(cut, g_at(a), ga)
            da = jnp.where(cut, rate_at(a), da)
        split = (da * db < 0) & (b > a)
        t_m = bisect_sign(rate_at, a, b, da)
        t_m = jnp.where(split, t_m, b)
        g_m = g_at(t_m)
        found, in_first = first_root(ga, g_m, gb, split, direction)
        lo = jnp.where(split & ~in_first, t_m, a)
        hi = jnp.where(in_first, t_m, b)
        g_lo = jnp.where(split & ~in_first, g_m, ga)
        return found, lo, hi, g_lo

    zero = jnp.zeros((), ts.dtype)

    def loop_cond(state):
        return ~state[1]

    def loop_body(state):
        i0, _, _, _, _, _, _ = state
        pending = cand & (idx >= i0)
        anyc = jnp.any(pending)
        i = jnp.argmax(pending)
        found, lo, hi, g_lo = visit(i)
        found = found & anyc
        return (i + 1, ~anyc | found, found, lo, hi, g_lo, i)

    init = (start, jnp.asarray(False), jnp.asarray(False), zero, zero, zero,
            jnp.zeros((), idx.dtype))
    _, _, found, lo, hi, g_lo, i = jax.lax.while_loop(loop_cond, loop_body, init)
    lo = jnp.where(found, lo, zero)
    hi = jnp.where(found, hi, zero)
    t_root = bisect_sign(g_at, lo, hi, g_lo)

    # Newton step with stop-gradients: value t_root, derivative by the implicit function
    # theorem. dg/dt uses the exact vector field, not the interpolant.
    y_root = traj.evaluate(t_root)
    y_sg = sg(y_root)
    dgdt = sg(rate(y_sg))
    usable = found & (dgdt != 0)
    safe_dgdt = jnp.where(usable, dgdt, 1.0)
    t_star = t_root - jnp.where(usable, cond(y_root) / safe_dgdt, 0.0)
    return EventTime(t=jnp.where(found, t_star, jnp.nan), found=found, index=i)


class RecoveryMetrics(eqx.Module):
    """Recovery events and metrics of one trajectory (all times in s, rates in rad/s,
    energies in N m). NaN marks an event that did not occur within the horizon.

    The motion class follows from these in :mod:`flatspin_jax.recovery.classify`. ``ok`` is False
    if the solver failed, the inertias are invalid or the initial state is not about the
    major axis (dE_sep(0) <= 0).
    """

    t_first_min_w1: Array
    w1_first_min: Array
    t_second_min_w1: Array
    t_sep: Array
    w1_at_sep: Array
    t_w3_zero: Array
    t_w2_zero: Array
    t_s: Array
    dE_max_initial: Array
    dE_max_final: Array
    dE_max_final_spread: Array
    dE_max_end: Array
    recovered: Array
    n_steps: Array
    ok: Array


def _safe_div(num, den, ok):
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), jnp.nan)


def with_nan_gradients(m: RecoveryMetrics) -> RecoveryMetrics:
    """``m`` with every event-dependent field passed through :func:`nan_unless` (module
    docstring): NaN value and NaN derivative where its event did not occur."""
    found_min1 = jnp.isfinite(jax.lax.stop_gradient(m.t_first_min_w1))
    found_min2 = jnp.isfinite(jax.lax.stop_gradient(m.t_second_min_w1))
    found_w3 = jnp.isfinite(jax.lax.stop_gradient(m.t_w3_zero))
    found_w2 = jnp.isfinite(jax.lax.stop_gradient(m.t_w2_zero))
    found_ts = jnp.isfinite(jax.lax.stop_gradient(m.t_s))
    rec = m.recovered
    a = m.dE_max_end

    def nu(found, x):
        return nan_unless(found, x, a)

    return eqx.tree_at(
        lambda r: (r.t_first_min_w1, r.w1_first_min, r.t_second_min_w1, r.t_sep, r.w1_at_sep,
                   r.t_w3_zero, r.t_w2_zero, r.t_s, r.dE_max_final, r.dE_max_final_spread),
        m,
        (nu(found_min1, m.t_first_min_w1), nu(found_min1, m.w1_first_min),
         nu(found_min2, m.t_second_min_w1), nu(rec, m.t_sep), nu(rec, m.w1_at_sep),
         nu(found_w3, m.t_w3_zero), nu(found_w2, m.t_w2_zero), nu(found_ts, m.t_s),
         nu(rec, m.dE_max_final), nu(rec, m.dE_max_final_spread)),
    )


def spin_up_side(torque):
    """-1 where T1 < 0, else +1: the side of the w1 axis the torque spins the craft up to.

    The Euler equations are invariant under (w1, w2, T1, T2) -> -(w1, w2, T1, T2) (000
    eq. 1), which maps a flat spin about z onto itself, so a torque with T1 < 0 drives
    the mirror image of the motion under (-T1, -T2, T3). The recovery's events and
    estimates are defined on ``side * w1`` (the w1 minima of 001 sec. 3 are minima of
    side w1; the tail estimates test side w1 > 0), so T1 < 0 gets its mirror's times and
    residuals, as in the batch engine (:func:`flatspin_jax.batch.taylor.half_plane`); the
    rates themselves are reported as they are (w1 < 0 for T1 < 0)."""
    return jnp.where(jnp.asarray(torque)[..., 0] < 0, -1.0, 1.0)


@eqx.filter_jit
def metrics_from_trajectory(
    craft: Spacecraft, traj: Trajectory, *, tail_fraction: float = 0.3, tail_samples: int = 768,
    nan_gradients: bool = True,
) -> RecoveryMetrics:
    """Events and asymptotic metrics of a solved trajectory (module docstring).

    ``nan_gradients`` (default True): the fields of events that did not occur have NaN
    derivatives as well as NaN values (:func:`with_nan_gradients`); False keeps the plain
    ``where`` (derivative 0 there), for callers that select on ``found`` themselves and
    would otherwise pick up ``0 x NaN`` from the unselected side.
    """
    inertia, torque = traj.inertia, traj.torque
    m = torque / inertia
    k1, k2, k3 = craft.k1, craft.k2, craft.k3
    side = spin_up_side(torque)

    def w1_rate(y):  # of side w1: its minima are the w1 minima of the mirror for T1 < 0
        return side * euler_rates(inertia, torque, y)[0]

    def sep(y):
        return delta_E_sep(craft, y)

    first_min = find_event(traj, w1_rate, "up")
    second_min = find_event(traj, w1_rate, "up", after_index=first_min.index + 1)
    second_min = EventTime(
        t=jnp.where(first_min.found, second_min.t, jnp.nan),
        found=first_min.found & second_min.found,
        index=second_min.index,
    )
    crossing = find_event(traj, sep, "down")
    w3_zero = find_event(traj, lambda y: y[2], "either")
    w2_zero = find_event(traj, lambda y: y[1], "either", after_index=w3_zero.index,
                         after_time=jnp.where(w3_zero.found, w3_zero.t, 0.0))
    w2_zero = EventTime(
        t=jnp.where(w3_zero.found, w2_zero.t, jnp.nan),
        found=w3_zero.found & w2_zero.found,
        index=w2_zero.index,
    )

    def value_at(ev):
        t = jnp.where(ev.found, ev.t, 0.0)
        return jnp.where(ev.found, traj.evaluate(t)[0], jnp.nan)

    # Tail window [t_end (1 - f), t_end]: analytic removal of the leading periodic term,
    # then a fit of the remaining 1/w1^2 bias (module docstring).
    t_end = traj.t_end
    tw = jnp.linspace(t_end * (1.0 - tail_fraction), t_end, tail_samples)
    yw = jax.vmap(traj.evaluate)(tw)
    w1, w2, w3 = yw[:, 0], yw[:, 1], yw[:, 2]
    dE_raw = delta_E_max(craft, yw)
    alpha = jnp.sqrt(2.0 * craft.A * dE_raw / (craft.B * craft.C))
    # The correction and the t_s estimate are invariant under the mirror; only the side
    # of the spin-up is tested (spin_up_side).
    spun_up = (side * w1 > 0) & (alpha > 0)
    alpha_c = alpha + jnp.where(
        spun_up, (m[1] * w3 - m[2] * w2) / jnp.where(spun_up, alpha * w1, 1.0), 0.0
    )
    dE_c = (craft.B * craft.C / (2.0 * craft.A)) * alpha_c**2
    recovered = crossing.found
    # The corrected samples still carry a bias ~ c / w1^2 (next order of the integration by
    # parts): fit dE_c = dE_inf + c x with x = 1/w1^2 by least squares (linear in the data,
    # hence differentiable) and extrapolate to x = 0.
    x = jnp.where(spun_up, 1.0 / jnp.where(spun_up, w1, 1.0) ** 2, 0.0)
    xc = x - jnp.mean(x)
    sxx = jnp.sum(xc**2)
    fit_ok = sxx > 1e-30
    slope = jnp.where(fit_ok, jnp.sum(xc * dE_c) / jnp.where(fit_ok, sxx, 1.0), 0.0)
    dE_final = jnp.mean(dE_c) - slope * jnp.mean(x)
    spread = 0.5 * (jnp.max(dE_c) - jnp.min(dE_c))

    ahead = side * w1 > 0
    d1 = jnp.where(
        ahead, k1 * (k2 * w3**2 - k3 * w2**2) / (4.0 * k2 * k3 * jnp.where(ahead, w1, 1.0)), 0.0
    )
    has_m1 = m[0] != 0
    last = tail_samples // 3  # t_s: the latest third of the window is accurate enough
    t_s = jnp.mean((tw - _safe_div(w1 - d1, m[0], has_m1))[-last:])
    t_s = jnp.where(recovered & has_m1, t_s, jnp.nan)

    ok = traj.ok & craft.is_valid() & (delta_E_sep(craft, traj.ys[0]) > 0)

    out = RecoveryMetrics(
        t_first_min_w1=first_min.t,
        w1_first_min=value_at(first_min),
        t_second_min_w1=second_min.t,
        t_sep=crossing.t,
        w1_at_sep=value_at(crossing),
        t_w3_zero=w3_zero.t,
        t_w2_zero=w2_zero.t,
        t_s=t_s,
        dE_max_initial=delta_E_max(craft, traj.ys[0]),
        dE_max_final=jnp.where(recovered, dE_final, jnp.nan),
        dE_max_final_spread=jnp.where(recovered, spread, jnp.nan),
        dE_max_end=delta_E_max(craft, traj.evaluate(t_end)),
        recovered=recovered,
        n_steps=traj.n_steps,
        ok=ok,
    )
    return with_nan_gradients(out) if nan_gradients else out


def recovery_metrics(
    craft: Spacecraft,
    omega0: ArrayLike,
    torque: ArrayLike,
    *,
    t_end: ArrayLike = 200.0,
    options: SolverOptions = DEFAULT_OPTIONS,
    tail_fraction: float = 0.3,
    tail_samples: int = 768,
) -> RecoveryMetrics:
    """Simulate one recovery and return its :class:`RecoveryMetrics`.

    Differentiable in ``craft``, ``omega0`` and ``torque`` [N m]; vmap it for batches.
    For forward mode (``jax.jacfwd``) pass ``options=SolverOptions(adjoint=
    diffrax.ForwardMode())``.

    Precision: float64 needs ``jax.config.update("jax_enable_x64", True)`` (the library
    never sets it). With the flag off JAX computes in float32 (event times to ~1e-3 s
    instead of ~1e-8 s, :class:`SolverOptions`); a call from outside ``jit`` then warns
    with :class:`Float32Warning`, naming the flag. float32 on purpose stays possible:
    silence it with ``warnings.simplefilter("ignore", Float32Warning)``.
    """
    leaves = jax.tree_util.tree_leaves((craft, omega0, torque, t_end))
    if not jax.config.jax_enable_x64 and not any(isinstance(x, jax.core.Tracer)
                                                 for x in leaves):
        # Warn, not refuse: float32 is a valid choice (under vmap/jit callers pass
        # tracers and are not warned per call), but a float32 result must not look like
        # the float64 one the papers' tolerances assume.
        warnings.warn(
            'recovery_metrics runs in float32: jax_enable_x64 is off (turn it on with '
            'jax.config.update("jax_enable_x64", True); to keep float32, ignore '
            'flatspin_jax.recovery.events.Float32Warning)', Float32Warning, stacklevel=2)
    return _recovery_metrics(craft, omega0, torque, dynamic_scalar(t_end), options,
                             tail_fraction, tail_samples)


@eqx.filter_jit
def _recovery_metrics(craft, omega0, torque, t_end, options, tail_fraction, tail_samples):
    traj = simulate(craft, omega0, torque, t_end=t_end, options=options)
    return metrics_from_trajectory(
        craft, traj, tail_fraction=tail_fraction, tail_samples=tail_samples
    )
