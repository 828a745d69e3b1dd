"""A fast batch engine for flat-spin recoveries: Taylor-series steps on lock-step lanes.

What it computes, per case (a constant body-fixed torque, a craft and an initial state;
the craft and the state may be shared by the batch or vary per case):

* ``t_sep`` [s] - first + to - sign change of dE_sep = (AC/2B)(k1 w3^2 - k3 w1^2)
  (001 eq. 20b), NaN if none by ``t_end``;
* ``t_first_min_w1``, ``t_second_min_w1`` [s] - the first two - to + sign changes of
  w1' = m1 - k1 w2 w3 (000 eq. 4a). A lane stops at its crossing, so each is NaN unless it
  occurs before ``t_sep`` (or, without a crossing, before ``t_end``);
* ``motion`` - the codes of :mod:`flatspin_jax.recovery.classify` (its ``motion_code_of``):
  no_recovery without a crossing, slow_recovery if the second w1 minimum precedes it,
  fast_recovery otherwise; ``unfinished`` (code -1, not a class) where the lane stopped
  before ``t_end`` without a crossing: its step budget ``max_steps`` or the loop's
  ``max_iters`` ran out (``ok`` False). Such a cell is never given a class.

**Torques with T1 < 0** are mapped into the papers' half-plane T1 >= 0 (001 sec. 3.1) by
the rotation by pi about z, R = diag(-1, -1, 1). The Euler equations (000 eq. 1, with
its eq. (1c) read as C w3' + (B - A) w1 w2 = T3)

    A w1' = T1 - (C - B) w2 w3,   B w2' = T2 + (C - A) w1 w3,   C w3' = T3 - (B - A) w1 w2

are invariant under (w1, w2, w3, T1, T2, T3) -> (-w1, -w2, w3, -T1, -T2, T3): the first two
change sign on both sides, the third has w1 w2 unchanged. So the trajectory under (T, w0)
is R times the trajectory under (R T, R w0): E, H^2 and dE_sep (squares of the rates) are
the same at every instant, so t_sep is too, and the motion class is defined on the mirror
(the paper's rule counts the minima of w1 for T1 > 0, i.e. of the rate about the axis
the torque recovers to; for T1 < 0 that is -w1, whose minima are the maxima of w1). Rows
with T1 < 0 are therefore run as (R T, R w0) (a flat spin w0 = (0, 0, W) is its own
mirror): ``motion`` and ``t_sep`` are those of the original torque; ``t_first_min_w1``
and ``t_second_min_w1`` are then the times of the minima of -w1 (the maxima of w1).
:func:`half_plane` is the map.

These are the rules of :func:`flatspin_jax.recovery.events.recovery_metrics` with
:func:`flatspin_jax.recovery.classify.motion_code` (the diffrax reference, which stays the
single-trajectory, differentiable path); this module makes large batches cheap and is
not differentiable.

**Why Taylor steps.** The Euler field w' = m - (k1 w2 w3, -k2 w1 w3, k3 w1 w2) is
quadratic, so the Taylor coefficients of the solution through a point follow from
Cauchy products (a, b, c = the coefficients of w1, w2, w3)

    a[n+1] = (m1 [n = 0] - k1 sum_j b[j] c[n-j]) / (n+1),  and cyclically,

1.5 p (p+1) multiply-adds for order p and no vector-field evaluations. The order
p = ceil(-ln(tol)/2) + 1 follows Jorba & Zou (2005) as in heyoka; the step is
h = min_{j = p-1, p} (tol s / |x_j|)^(1/j) exp(-0.7/(p-1)), s = max(1, |w|_inf), so the
last terms of the series are ~tol s (a local error ~tol relative to the rates once they
exceed 1 rad/s).

**Why it is fast under XLA.** A case is one lane of structure-of-arrays state (w1, w2,
w3, t) and a step is elementwise work over the lanes, a few hundred flops per lane.
XLA:CPU has no multi-output loop fusion: each output of a fused loop recomputes
everything it depends on, so a step with a dozen outputs (state, previous state,
counters, event records) would recompute its Taylor coefficients a dozen times. All
outputs of a step therefore go through :func:`_fuse`, a variadic reduce that XLA emits
as one vectorized loop (measured 2x faster than the best two-output form), and the
step size uses only multiplications (a bit-level first guess and one Newton step for
x^(-1/j)) instead of exp/log. (w1, w2) and (w3, t) are stored as complex pairs. Lanes
run in a lock-step ``while_loop``: a lane stops at its separatrix crossing (its class is
then fixed), and every ``refill_every`` steps finished lanes are written out and
refilled with waiting cases, longest expected first (:func:`_schedule`), so the long
runs (the divergent no-recovery quadrant runs the whole horizon at growing rates) do
not hold the other lanes idle.

**Events** follow the one in-step definition of :mod:`flatspin_jax.recovery.crossings`,
as in the diffrax path: a sign change of the condition at the step ends, or a dip inside
the step (values and rates at both ends exact from the series, the Hermite screen, then
the value at the extremum on the step polynomial: for w1', w3 and w2 after one Newton
step from the Hermite estimate, for dE_sep at the estimate; with at most one extremum per
step a step holds at most one w1 minimum). The class comes from
:func:`flatspin_jax.recovery.classify.motion_code_of`. Event times are found after the
loop from the saved step (state, t and the bracket, [t, t_e] or [t_e, t + h] for a dip):
the step polynomial is recomputed and the bracketed root refined by safeguarded Newton
(bisection fallback) to full precision; only the records that are needed are refined.

**The tail** (:func:`residual_batch`): dE_max(inf) and t_s with the error bounds and the
horizon rule of :mod:`flatspin_jax.recovery.converge`, and t(w3 = 0), t(w2 = 0). A lane
does not stop at its crossing: it runs through the horizons T_0 = t_end / 2, T_1 = t_end,
T_j = 2 T_(j-1) up to t_cap (a power-of-two multiple of t_end) and accumulates the running
sums of the 768 samples of each window [0.7 T_j, T_j] (:mod:`.tail`: the estimator of
:func:`~flatspin_jax.recovery.events.metrics_from_trajectory`, term for term). The samples
that fall inside a step are read off its Taylor polynomial (Horner at the sample time, the
coefficients are the step's own), and a step is clipped to end on a sample only where it
would otherwise hold more than ``_SAMPLES_PER_STEP`` of them (the last of a window, T_j,
is always a step end): a sample is the state at its time to the series' tolerance either
way, and only early in a window, where the steps are longer than the sample spacing, is
a step shortened. At T_j the
lane pauses; at the next refill its estimates get the bounds of
:func:`~flatspin_jax.recovery.converge.error_bound` from the estimates at T_(j-1) and
T_(j-2), exactly as evaluate_converged computes them (same floors, same tolerance test),
and the lane stops where they meet the tolerance, at t_cap, or (``crossing_by``) at a
horizon without a crossing; otherwise it resets its sums and goes on. A batch runs in two
passes: every case to at most ``_FIRST_PASS_HORIZONS`` t_end (800 s for 200 s), then the
few cases the rule would carry further again from t = 0 to t_cap on lanes of their own.
A lane's arithmetic does not depend on the other lanes, so the results are bit for bit
those of one pass; the lock-step loop no longer holds all its lanes for the longest case
(measured, 2 cores, the 10^4 Monte-Carlo samples of the design job's robust tilt: 14.5 s
in one pass, 9.9 s in two, 12.3 s with the first to 1600 s, 16.3 s to 400 s). A step of a
narrow loop costs ~30 us whatever its width (the 64^2 map's longest case, 65 792 steps
to 3200 s, takes 2.2 s on 16 lanes), so one long case still sets a floor. The w1 minima are
counted up to the crossing's step (the class is that of the horizon used); w3 = 0 (first,
either sign) and w2 = 0 (first after it) follow the same in-step rule, their rates at the
step ends from the Euler field and their extrema one Newton step from the Hermite
estimate (as for w1': a w3 dip only 1.3e-7 rad/s below zero, 001's paper craft at
T = (3.29, -9.25, 0) N m, t = 501.39 s, is missed at the estimate itself; a lane looks
for one of them at a time, so they share one condition per step); a w2 root after t_w3 in
the w3 step itself is searched after the loop on that step's polynomial cut at t_w3, as
events.find_event cuts its step. The tail's step is
~1.6x the classifier's work (measured: 380 against 206 ns per lane-step on 2 cores, one
sample per step); clipping every sample to a step end added up to 768 steps per horizon,
most of a 200 s run. With three samples a step (measured, 2 shared cores, the 10^4 cases of
design/monte_carlo.py: 2333 -> 1178 steps per case, the lock-step lane-steps 27 M -> 14 M,
~1.2x the work per lane-step, CPU time 10 -> 7 s; two samples gave 7.6 s, four were
slower). A batch whose time is its longest lane
gains less (the 64^2 map: that lane runs to 3200 s, where the steps are shorter than the
sample spacing: 68081 -> 65792 steps, wall time within the noise).

**Devices.** On CPU one device is used by default: XLA's thread pool already runs the
fused step on every core. With several accelerators (or ``devices=`` given) the batch
is dealt round-robin over them with ``jax.shard_map``, one independent lock-step loop
per device.

Units: inertias kg m^2, torques N m, rates rad/s, times s. float64 by default (needs
``jax_enable_x64``); ``dtype=jnp.float32`` selects float32 with default tol = 1e-6.
"""

from __future__ import annotations

import math
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import ArrayLike

from .. import programs
from ..physics.body import Spacecraft
from ..recovery.classify import motion_code_of
from ..recovery.converge import (
    RESOLUTION,
    T_S_ERROR_ORDER,
    T_S_RESOLUTION,
    check_tolerances,
    error_bound,
    numerical_floor,
    tolerance_met,
)
from ..recovery.crossings import BISECTION_ITERS, dip_screen, first_root, hermite_extremum
from . import tail as tail_sums

__all__ = ["TaylorResult", "TaylorResidual", "classify_batch", "residual_batch",
           "taylor_order", "batch_inputs", "half_plane", "tail_program", "DEFAULT_MAX_STEPS"]

#: Default Taylor-step budget per case. The paper-craft zone map (T1 in [1, 40], T2 in
#: [-40, 40] N m, 5 rpm, 200 s) needs at most a few thousand steps per cell (the divergent
#: quadrant, whose rates grow all the way to t_end, is the longest); a case that needs
#: more than this is a runaway (e.g. a horizon far past the spin-up) and is reported
#: ``unfinished`` instead of holding its lane for ever.
DEFAULT_MAX_STEPS = 1_000_000


class TaylorResult(eqx.Module):
    """Per-case results of :func:`classify_batch` (numpy arrays of shape (N,)).

    ``motion`` int32 codes (0 no, 1 fast, 2 slow recovery, -1 ``unfinished``: no class);
    times [s], NaN when the event did not occur before the lane stopped (module
    docstring); ``n_steps`` Taylor steps taken; ``ok`` True where the lane finished (a
    crossing, or ``t_end`` reached), False where its step budget ``max_steps`` or the
    loop's ``max_iters`` ran out first (then ``motion`` is ``unfinished``, ``t_sep`` NaN).
    """

    motion: np.ndarray
    t_sep: np.ndarray
    t_first_min_w1: np.ndarray
    t_second_min_w1: np.ndarray
    n_steps: np.ndarray
    ok: np.ndarray


def taylor_order(tol: float) -> int:
    """Jorba-Zou order ceil(-ln(tol)/2) + 1 for a local tolerance ``tol``."""
    return int(math.ceil(-math.log(tol) / 2.0)) + 1


# -- the Taylor step ---------------------------------------------------------------------


def _pairwise_sum(terms):
    """Sum of a list of arrays as a balanced tree (depth log2 n instead of n)."""
    while len(terms) > 1:
        terms = [terms[i] + terms[i + 1] for i in range(0, len(terms) - 1, 2)] + (
            [terms[-1]] if len(terms) % 2 else [])
    return terms[0]


def _coefficients(w1, w2, w3, m, k, order):
    """Taylor coefficients [a_0..a_p], [b_0..b_p], [c_0..c_p] of w1, w2, w3.

    The Cauchy sums are added as balanced trees: a running sum is a chain of n dependent
    additions, and coefficient n + 1 waits for all of them, so the step was bound by
    floating-point latency, not throughput (measured, 2 cores, the 256^2 zone map at
    200 s: 0.79 -> 0.69 s; same steps and classes, t_sep within 2e-13 relative).
    """
    m1, m2, m3 = m
    k1, k2, k3 = k
    a, b, c = [w1], [w2], [w3]
    for n in range(order):
        bc = _pairwise_sum([b[j] * c[n - j] for j in range(n + 1)])
        ac = _pairwise_sum([a[j] * c[n - j] for j in range(n + 1)])
        ab = _pairwise_sum([a[j] * b[n - j] for j in range(n + 1)])
        inv = 1.0 / (n + 1)
        if n == 0:
            a.append((m1 - k1 * bc) * inv)
            b.append((m2 + k2 * ac) * inv)
            c.append((m3 - k3 * ab) * inv)
        else:
            a.append((-k1 * inv) * bc)
            b.append((k2 * inv) * ac)
            c.append((-k3 * inv) * ab)
    return a, b, c


def _horner(coef, h):
    acc = coef[-1]
    for cn in coef[-2::-1]:
        acc = acc * h + cn
    return acc


def _ipow(y, e):
    r, base = None, y
    while e:
        if e & 1:
            r = base if r is None else r * base
        e >>= 1
        if e:
            base = base * base
    return r


def _recip_any(x):
    """1/x for any x with multiplications only (bit guess, four Newton steps: 12 % to
    below 1e-15); 0 and |x| outside [1e-150, 1e150] are clamped (event screens only)."""
    dt = x.dtype
    it = _int_type(dt)
    ax = jnp.clip(jnp.abs(x), 1e-150 if jnp.finfo(dt).bits >= 64 else 1e-30,
                  1e150 if jnp.finfo(dt).bits >= 64 else 1e30)
    y = lax.bitcast_convert_type(2 * _bias(dt) - lax.bitcast_convert_type(ax, it), dt)
    for _ in range(4):
        y = y * (2.0 - ax * y)
    return jnp.where(x < 0, -y, y)


def _sqrt_mul(x):
    """sqrt(x) for x >= 0 with multiplications only: x / sqrt(x) from the bit-level
    inverse square root guess (< 4 %) and four Newton steps (to ~1e-20); x below 1e-280
    (1e-30 in float32) counts as 0 (event screens only)."""
    dt = x.dtype
    it = _int_type(dt)
    big = jnp.finfo(dt).bits >= 64
    xc = jnp.clip(x, 1e-280 if big else 1e-30, 1e280 if big else 1e30)
    magic = (3 * _bias(dt)) // 2
    y = lax.bitcast_convert_type(magic - (lax.bitcast_convert_type(xc, it) >> 1), dt)
    for _ in range(4):
        y = y * (1.5 - 0.5 * xc * y * y)
    return jnp.where(x > (1e-280 if big else 1e-30), xc * y, 0.0)


def _int_type(dtype):
    return jnp.int64 if jnp.finfo(dtype).bits == 64 else jnp.int32


def _bias(dtype):
    fi = jnp.finfo(dtype)
    return (int(fi.maxexp) - 1) << int(fi.nmant)


def _inv_root(x, p):
    """x^(-1/p) for normal x > 0 with multiplications only (module docstring).

    First guess from the exponent bits (|error| < 7 %), then one Newton step (< 2 %): ample
    for a step size.
    """
    dt = x.dtype
    it = _int_type(dt)
    bias = _bias(dt)
    lg = (lax.bitcast_convert_type(x, it) - bias).astype(dt)
    y = lax.bitcast_convert_type((lg * (-1.0 / p)).astype(it) + bias, dt)
    return y * (1.0 + (1.0 - x * _ipow(y, p)) * (1.0 / p))


def _reciprocal(s):
    """1/s for s >= 1 with multiplications only (bit guess, three Newton steps)."""
    dt = s.dtype
    it = _int_type(dt)
    y = lax.bitcast_convert_type(2 * _bias(dt) - lax.bitcast_convert_type(s, it), dt)
    for _ in range(3):
        y = y * (2.0 - s * y)
    return y


def _step_size(a, b, c, order, tol):
    """Jorba-Zou-type step (module docstring), without exp/log/divide."""
    p = order

    def norm(j):
        return jnp.maximum(jnp.abs(a[j]), jnp.maximum(jnp.abs(b[j]), jnp.abs(c[j])))

    s = jnp.maximum(1.0, norm(0))
    q = _reciprocal(s) * (1.0 / tol)
    tiny = float(jnp.finfo(a[0].dtype).tiny) * 1e3
    r1 = _inv_root(jnp.maximum(norm(p - 1) * q, tiny), p - 1)
    r2 = _inv_root(jnp.maximum(norm(p) * q, tiny), p)
    return jnp.minimum(r1, r2) * math.exp(-0.7 / (p - 1))


def _fuse(arrays):
    """The same arrays, computed by one fused loop (a multi-output fusion).

    XLA:CPU fuses elementwise work into one loop per output and recomputes shared
    inputs in each, so a Taylor step with several outputs would recompute its
    coefficients once per output. A variadic reduce is emitted as one loop with all its
    results: reducing each array, broadcast over a new axis of size 2, with "keep the
    second" returns it unchanged from a single fused loop (2x faster step here).
    """
    ops = [jnp.broadcast_to(x[None], (2,) + x.shape) for x in arrays]
    inits = [jnp.zeros((), x.dtype) for x in arrays]
    return lax.reduce(ops, inits, lambda xs, ys: tuple(ys), (0,))


def _unpack(Z, W):
    return jnp.real(Z), jnp.imag(Z), jnp.real(W), jnp.imag(W)


# -- the lock-step lanes -----------------------------------------------------------------


def _run_lanes(m1c, m2c, m3c, w0, k, t_end, tp=None, n_live=None, *, order, tol, lanes,
               refill_every, max_iters, max_steps, samples=1):
    """Integrate the cases (m1c.. of shape (Ncell,), rad/s^2) on ``lanes`` lock-step lanes.

    Only the first ``n_live`` (a traced int32 scalar; default Ncell) are run: the queue is
    padded to a size bucket (:func:`_bucket`) so that one compilation serves every batch
    size in it, and the padding is never integrated.

    Classification (``tp`` None): a lane stops at its crossing, at ``t_end`` or after
    ``max_steps`` steps (then its case is not ok). Returns per-case arrays: minima count,
    crossing flag, ok, steps, and the records (Z, W at the start of the step, end time)
    of the steps holding the first two w1 minima and the crossing.

    The tail (``tp`` a dict, :func:`residual_batch`): a lane runs on past its crossing
    through the horizons t_end / 2, t_end, 2 t_end, ... (module docstring, "The tail")
    and also records the steps of the first w3 = 0 and the first w2 = 0 after it.
    """
    dtype = m1c.dtype
    cdtype = jnp.result_type(dtype, jnp.complex64)
    ncell = m1c.shape[0]
    live_n = jnp.asarray(ncell if n_live is None else n_live, jnp.int32)
    L = lanes
    tail = tp is not None
    # Shared (scalar k, one (3,) w0) or per-case (k: three (Ncell,) arrays, w0: a tuple
    # of three (Ncell,) arrays) craft and initial state; the shared path is unchanged.
    per_k = jnp.ndim(k[0]) > 0
    per_w0 = isinstance(w0, (tuple, list))
    const = ("cell", "m1", "m2", "m3") + (("k1", "k2", "k3") if per_k else ())
    if tail:
        per_A = jnp.ndim(tp["A"]) > 0
        const = const + ("im1",) + (("A", "sE") if per_A else ())
    if not per_w0:
        Z0 = lax.complex(w0[0], w0[1]).astype(cdtype)
        W0 = lax.complex(w0[2], jnp.zeros((), dtype)).astype(cdtype)
    i32 = jnp.int32
    nan = jnp.asarray(jnp.nan, dtype)

    def fresh(cell):
        ci = jnp.minimum(cell, ncell - 1)
        zc = jnp.zeros((L,), cdtype)
        zr = jnp.zeros((L,), dtype)
        if per_w0:
            z0 = lax.complex(w0[0][ci], w0[1][ci]).astype(cdtype)
            wz = lax.complex(w0[2][ci], zr).astype(cdtype)
        else:
            z0, wz = zc + Z0, zc + W0
        extra = dict(k1=k[0][ci], k2=k[1][ci], k3=k[2][ci]) if per_k else {}
        if not tail:
            return dict(
                cell=cell, act=cell < live_n, Z=z0, W=wz, Zp=z0, Wp=wz,
                m1=m1c[ci], m2=m2c[ci], m3=m3c[ci], **extra,
                n_min=jnp.zeros((L,), i32), found=jnp.zeros((L,), bool),
                n_steps=jnp.zeros((L,), i32),
                r1Z=zc, r1W=zc, r1T=zr, r1L=zr, r1H=zr, r2Z=zc, r2W=zc, r2T=zr, r2L=zr,
                r2H=zr, sH=zr,
            )
        m1 = m1c[ci]
        if per_A:
            extra.update(A=tp["A"][ci], sE=tp["sE"][ci])
        recs = {f"{r}{f}": (zc if f in "ZW" else zr)
                for r in ("r1", "r2", "rs", "r3", "r4") for f in "ZWTLH"}
        return dict(
            cell=cell, act=cell < live_n, Z=z0, W=wz,
            m1=m1, m2=m2c[ci], m3=m3c[ci], **extra,
            im1=jnp.where(m1 > 0, 1.0 / jnp.where(m1 > 0, m1, 1.0), 0.0),
            n_min=jnp.zeros((L,), i32), found=jnp.zeros((L,), bool),
            f3=jnp.zeros((L,), bool), f4=jnp.zeros((L,), bool),
            n_steps=jnp.zeros((L,), i32), **recs,
            Tw=zr + 0.5 * t_end, j=jnp.zeros((L,), i32), ni=jnp.zeros((L,), i32),
            E1=zr + nan, E2=zr + nan, S1=zr + nan, S2=zr + nan,
            **{key: zr for key in tail_sums.SUM_KEYS},
        )

    def step(st):
        w1, w2, w3, t = _unpack(st["Z"], st["W"])
        m1, m2, m3 = st["m1"], st["m2"], st["m3"]
        kk = (st["k1"], st["k2"], st["k3"]) if per_k else k
        k1, k2, k3 = kk
        act = st["act"]
        a, b, c = _coefficients(w1, w2, w3, (m1, m2, m3), kk, order)
        h = _step_size(a, b, c, order, tol)
        if tail:
            # The window's samples ni, ni + 1, .. in this step: the first ``samples`` - 1
            # are evaluated on the step polynomial where they fall inside it; the step is
            # clipped to end on sample ic = ni + samples - 1 (the last one, T, at most) if
            # it reaches that far, so it holds at most ``samples`` samples and the horizon
            # is a step end (module docstring, "The tail").
            ni = st["ni"]
            live = act & (ni < tail_sums.N_SAMPLES)
            ic = jnp.minimum(ni + (samples - 1), tail_sums.N_SAMPLES - 1)
            t_c = tail_sums.sample_time(st["Tw"], ic)
            samp = live & (t + h >= t_c)
            h = jnp.where(samp, t_c - t, h)
            t_new = jnp.where(samp, t_c, t + h)
            inner = []
            for jj in range(samples - 1):
                tau_j = jnp.clip(tail_sums.sample_time(st["Tw"], ni + jj) - t, 0.0, h)
                inner += [lax.complex(_horner(a, tau_j), _horner(b, tau_j)),
                          _horner(c, tau_j)]
        else:
            last = h >= t_end - t
            h = jnp.where(last, t_end - t, h)
            t_new = jnp.where(last, t_end, t + h)
        n1, n2, n3 = _horner(a, h), _horner(b, h), _horner(c, h)
        # Events of this step, by the shared in-step definition (recovery/crossings.py):
        # a sign change of the condition at the step ends, or a dip between them that
        # passes the Hermite screen and whose extremum, refined on the step polynomial,
        # has the other sign. The values and rates of the conditions at both step ends
        # come from the series exactly.
        da = [(n + 1) * a[n + 1] for n in range(order)]  # w1' = m1 - k1 w2 w3
        dda = [(n + 1) * da[n + 1] for n in range(order - 1)]
        ddda = [(n + 1) * dda[n + 1] for n in range(order - 2)]
        g_a, g_b = da[0], _horner(da, h)
        r_a, r_b = dda[0], _horner(dda, h)
        dip = act & dip_screen(h, g_a, g_b, r_a, r_b, _recip_any, _sqrt_mul)
        tau, _ = hermite_extremum(h, g_a, g_b, jnp.where(dip, r_a, -1.0),
                                  jnp.where(dip, r_b, 1.0), _recip_any, _sqrt_mul)
        # One Newton step on w1'' from the Hermite estimate: the extremum value is flat
        # in its position, so its error is then far below the dip depths that matter.
        tau = jnp.clip(tau - _horner(dda, tau) * _recip_any(_horner(ddda, tau)), 0.0, h)
        g_m = _horner(da, tau)
        up, first = first_root(g_a, g_m, g_b, dip, "up")
        up = act & up
        if tail:  # the class counts the minima up to the crossing's step only
            up = up & ~st["found"]
        lo_m = jnp.where(dip & ~first, t + tau, t)
        hi_m = jnp.where(first, t + tau, t_new)
        # The crossing: dE_sep ~ k1 w3^2 - k3 w1^2, rate 2 (k1 w3 w3' - k3 w1 w1'). It
        # turns only where its rate T . (I/B - 1) w vanishes (w1 = 0 for T3 = 0), near the
        # no-recovery border; its extremum is taken at the Hermite estimate (the value is
        # second order in that position's error).
        d3 = [(n + 1) * c[n + 1] for n in range(order)]
        w3p_b = _horner(d3, h)
        s_a = k1 * w3 * w3 - k3 * w1 * w1
        s_b = k1 * n3 * n3 - k3 * n1 * n1
        q_a = 2.0 * (k1 * w3 * c[1] - k3 * w1 * a[1])
        q_b = 2.0 * (k1 * n3 * w3p_b - k3 * n1 * g_b)
        sdip = act & dip_screen(h, s_a, s_b, q_a, q_b, _recip_any, _sqrt_mul)
        stau, _ = hermite_extremum(h, s_a, s_b, jnp.where(sdip, q_a, -1.0),
                                   jnp.where(sdip, q_b, 1.0), _recip_any, _sqrt_mul)
        e1, e3 = _horner(a, stau), _horner(c, stau)
        down, sfirst = first_root(s_a, k1 * e3 * e3 - k3 * e1 * e1, s_b, sdip, "down")
        down = act & down
        sHv = jnp.where(sfirst, t + stau, t_new)
        if not tail:
            # Everything the state update needs, out of one fused loop: used directly by
            # the dozen selects below, the event chain (extremum, Newton step, value) would
            # be recomputed per output (measured: 5x more multiplies in the compiled step).
            n1, n2, n3, t_new, up, lo_m, hi_m, down, sHv, last = _fuse(
                [n1, n2, n3, t_new, up, lo_m, hi_m, down, sHv, last])
            new = dict(st)
            n_min = st["n_min"] + up.astype(i32)
            for tag, sel in (("r1", up & (n_min == 1)), ("r2", up & (n_min == 2))):
                new[tag + "Z"] = jnp.where(sel, st["Z"], new[tag + "Z"])
                new[tag + "W"] = jnp.where(sel, st["W"], new[tag + "W"])
                new[tag + "L"] = jnp.where(sel, lo_m, new[tag + "L"])
                new[tag + "H"] = jnp.where(sel, hi_m, new[tag + "H"])
                new[tag + "T"] = jnp.where(sel, t_new, new[tag + "T"])
            new["sH"] = jnp.where(down, sHv, st["sH"])
            new["n_min"] = n_min
            new["found"] = st["found"] | down
            new["n_steps"] = st["n_steps"] + act.astype(i32)
            # The step budget: a lane that spent it stops unfinished (ok False at harvest).
            new["act"] = act & ~down & ~last & (new["n_steps"] < max_steps)
            # A stopped lane keeps (Zp, Wp) = the start of its last step: for a crossing,
            # the record it is located in.
            new["Zp"] = jnp.where(act, st["Z"], st["Zp"])
            new["Wp"] = jnp.where(act, st["W"], st["Wp"])
            new["Z"] = jnp.where(act, lax.complex(n1, n2), st["Z"])
            new["W"] = jnp.where(act, lax.complex(n3, t_new), st["W"])
            changed = [key for key in new if key not in const]
            return dict(new, **dict(zip(changed, _fuse([new[key] for key in changed]),
                                        strict=True)))
        # The tail. w3 = 0 (first, either sign) and w2 = 0 (first after it), by the same
        # in-step rule, with the rates at both ends from the Euler field (as the diffrax
        # path takes them) and the extremum at the Hermite estimate refined by one Newton
        # step, as for w1'. A lane looks for one of the two at a time (w3 until it is
        # found, then w2), so one condition z per lane: z = w3, then w2. Only its
        # extremum and the value there need the series; the screen is recomputed from the
        # fused values below. A w2 root in the w3 step after t_w3 is found after the loop
        # (residual_batch).
        f3, f4 = st["f3"], st["f4"]
        live_z = act & ~(f3 & f4)

        def zero_screen(g0, g1, r0, r1):
            sdp = live_z & dip_screen(h, g0, g1, r0, r1, _recip_any, _sqrt_mul)
            te, _ = hermite_extremum(h, g0, g1, jnp.where(sdp, r0, -1.0),
                                     jnp.where(sdp, r1, 1.0), _recip_any, _sqrt_mul)
            return sdp, te

        def z_rate(v1, v2, v3):  # w3' (000 eq. 1), then w2'
            return jnp.where(f3, m2 + k2 * v1 * v3, m3 - k3 * v1 * v2)

        z_a, z_b = jnp.where(f3, w2, w3), jnp.where(f3, n2, n3)
        zr_a = z_rate(w1, w2, w3)
        _, tz = zero_screen(z_a, z_b, zr_a, z_rate(n1, n2, n3))
        # One Newton step on z' from the Hermite estimate, as for w1' above: a zero pair
        # 1e-7 rad/s deep (a grazing w3 = 0 after the recovery, where w3 swings by
        # ~0.1 rad/s) is far below the value's error at the estimate itself.
        cz = [jnp.where(f3, bn, cn) for bn, cn in zip(b, c, strict=True)]
        dz = [(n + 1) * cz[n + 1] for n in range(order)]
        ddz = [(n + 1) * dz[n + 1] for n in range(order - 1)]
        tz = jnp.clip(tz - _horner(dz, tz) * _recip_any(_horner(ddz, tz)), 0.0, h)
        gzm = _horner(cz, tz)
        # Everything the updates below use, out of one fused loop (as above): the new
        # state, the event values and brackets and the states at the inner samples, paired
        # as complex numbers. The zero event's screen is recomputed from its outputs
        # (cheap): a loop with more outputs is split by XLA, which recomputes the series in
        # each part (measured in the compiled step: 4.4x the operations and 5x the time
        # with the brackets and samples in it too, 1.14x the operations with the screens'
        # flags and extrema; unpaired, 16 outputs already split, 15 did not; paired, the
        # 12 of three samples per step and the 14 of four stay one loop, 16 split; 13
        # with a second zero condition took 1.7x the time).
        Zn, Wn, LH, HS, G, up, down, samp, *inner = _fuse(
            [lax.complex(n1, n2), lax.complex(n3, t_new), lax.complex(lo_m, hi_m),
             lax.complex(h, sHv), lax.complex(gzm, tz), up, down, samp, *inner])
        n1, n2, n3, t_new = _unpack(Zn, Wn)
        lo_m, hi_m = jnp.real(LH), jnp.imag(LH)
        h, sHv = jnp.real(HS), jnp.imag(HS)
        gzm, tz = jnp.real(G), jnp.imag(G)
        z_b = jnp.where(f3, n2, n3)
        sdp, _ = zero_screen(z_a, z_b, zr_a, z_rate(n1, n2, n3))
        hit_z, fst = first_root(z_a, gzm, z_b, sdp, "either")
        hit_z = live_z & hit_z
        lo_z, hi_z = jnp.where(sdp & ~fst, t + tz, t), jnp.where(fst, t + tz, t_new)
        hit3, hit4 = hit_z & ~f3, hit_z & f3
        # The samples inside the step, in order, then the one at its end where it ends on
        # one (tail.py); the step polynomial at a sample time inside the step is the
        # state there to the series' tolerance, as a step end is.
        sE = st["sE"] if per_A else tp["sE"]
        sums = {key: st[key] for key in tail_sums.SUM_KEYS}
        n_taken = samp.astype(i32)
        for jj in range(samples - 1):
            idx = ni + jj
            t_j = tail_sums.sample_time(st["Tw"], idx)
            take = live & (idx < ic) & (t_j <= t_new)
            zj, v3j = inner[2 * jj:2 * jj + 2]
            x, y, z = tail_sums.sample_terms(jnp.real(zj), jnp.imag(zj), v3j, t_j, (m1, m2, m3),
                                             kk, sE, st["im1"], _recip_any, _sqrt_mul)
            sums = tail_sums.add_sample(sums, take, idx, x, y, z)
            n_taken = n_taken + take.astype(i32)
        x, y, z = tail_sums.sample_terms(n1, n2, n3, t_new, (m1, m2, m3), kk, sE, st["im1"],
                                         _recip_any, _sqrt_mul)
        sums = tail_sums.add_sample(sums, samp, ic, x, y, z)
        new = dict(st)
        new.update(sums)
        n_min = st["n_min"] + up.astype(i32)
        cross = down & ~st["found"]
        for tag, sel, lo_e, hi_e in (("r1", up & (n_min == 1), lo_m, hi_m),
                                     ("r2", up & (n_min == 2), lo_m, hi_m),
                                     ("rs", cross, t, sHv), ("r3", hit3, lo_z, hi_z),
                                     ("r4", hit4, lo_z, hi_z)):
            new[tag + "Z"] = jnp.where(sel, st["Z"], new[tag + "Z"])
            new[tag + "W"] = jnp.where(sel, st["W"], new[tag + "W"])
            new[tag + "L"] = jnp.where(sel, lo_e, new[tag + "L"])
            new[tag + "H"] = jnp.where(sel, hi_e, new[tag + "H"])
            new[tag + "T"] = jnp.where(sel, t_new, new[tag + "T"])
        new["n_min"] = n_min
        new["found"] = st["found"] | down
        new["f3"] = f3 | hit3
        new["f4"] = f4 | hit4
        new["ni"] = ni + n_taken
        new["n_steps"] = st["n_steps"] + act.astype(i32)
        # A lane pauses at the end of its window (the last sample is the horizon) until
        # the harvest reads its estimate and decides (module docstring).
        new["act"] = (act & ~(samp & (new["ni"] >= tail_sums.N_SAMPLES))
                      & (new["n_steps"] < max_steps))
        # Classes only (residual_batch): a lane stops at its crossing's step, where its
        # class is decided (the minima are counted up to it), marked finished (ni past the
        # window, as the horizon rule marks it); its steps up to there are those of the
        # full run, so the class and t_sep are too.
        cls_done = act & new["found"] & (tp["classes_only"] > 0)
        new["act"] = new["act"] & ~cls_done
        new["ni"] = jnp.where(cls_done, tail_sums.N_SAMPLES + 1, new["ni"])
        new["Z"] = jnp.where(act, lax.complex(n1, n2), st["Z"])
        new["W"] = jnp.where(act, lax.complex(n3, t_new), st["W"])
        changed = [key for key in new if key not in const]
        return dict(new, **dict(zip(changed, _fuse([new[key] for key in changed]), strict=True)))

    def horizon_end(st, out):
        """The tail: lanes paused at a horizon T_j get its estimates and bounds (written
        to ``out`` from T_1 = t_end on) and either stop or go on to T_(j+1) = 2 T_j."""
        paused = (~st["act"]) & (st["ni"] == tail_sums.N_SAMPLES) & (st["cell"] < live_n)
        T, j, found = st["Tw"], st["j"], st["found"]
        has_m1 = st["m1"] > 0
        dE, ts = tail_sums.window_estimate({key: st[key] for key in tail_sums.SUM_KEYS},
                                           found, has_m1)
        A_l = st["A"] if per_A else tp["A"]
        T1 = st["m1"] * A_l
        t_pp = jnp.where(j >= 2, 0.25 * T, nan)
        b_dE = error_bound(dE, st["E1"], T, 0.5 * T, ts, value_prev2=st["E2"],
                           t_end_prev2=t_pp,
                           floor=numerical_floor(A_l, T1, T, ts) + RESOLUTION * jnp.abs(dE))
        b_ts = error_bound(ts, st["S1"], T, 0.5 * T, ts, value_prev2=st["S2"],
                           t_end_prev2=t_pp, floor=T_S_RESOLUTION, order=T_S_ERROR_ORDER)
        met = tolerance_met(dE, b_dE, ts, b_ts, tp["rtol"], tp["atol"], tp["t_s_atol"])
        met = met & (j >= 1)
        stop = met | (T >= tp["t_cap"]) | (~found & (T >= tp["cross_by"]))
        # Results of every horizon from t_end on: a lane cut off by its budget keeps
        # those of the last horizon it completed.
        rep = paused & (j >= 1)
        idx = jnp.where(rep, st["cell"], ncell)
        vals = dict(dE=dE, ts=ts, bdE=jnp.where(found, b_dE, nan),
                    bts=jnp.where(found & jnp.isfinite(ts), b_ts, nan), Tu=T,
                    conv=met & found)
        out = dict(out)
        for key, v in vals.items():
            out[key] = out[key].at[idx].set(v, mode="drop")
        go = paused & ~stop
        new = dict(st)
        new["E2"] = jnp.where(go, st["E1"], st["E2"])
        new["S2"] = jnp.where(go, st["S1"], st["S2"])
        new["E1"] = jnp.where(go, dE, st["E1"])
        new["S1"] = jnp.where(go, ts, st["S1"])
        new["j"] = jnp.where(go, j + 1, j)
        new["Tw"] = jnp.where(go, 2.0 * T, T)
        for key in tail_sums.SUM_KEYS:
            new[key] = jnp.where(go, 0.0, st[key])
        # Stopped by the rule: ni past the window marks it finished (ok at harvest).
        new["ni"] = jnp.where(go, 0, jnp.where(paused, tail_sums.N_SAMPLES + 1, st["ni"]))
        new["act"] = st["act"] | (go & (st["n_steps"] < max_steps))
        return new, out

    def harvest_refill(st, out, next_cell):
        if tail:
            st, out = horizon_end(st, out)
        fin = (~st["act"]) & (st["cell"] < live_n)
        idx = jnp.where(fin, st["cell"], ncell)  # out of range: dropped
        out = dict(out)
        if tail:
            # Finished = stopped by the horizon rule; a lane cut off by its step budget
            # (or paused at a horizon with its budget spent) is not.
            src = dict(st, ok=st["ni"] == tail_sums.N_SAMPLES + 1)
        else:
            t_stop = jnp.imag(st["W"])
            # Finished = a crossing or the horizon reached (the last step lands on t_end
            # exactly); a lane stopped by its step budget has neither.
            ok = st["found"] | (t_stop >= t_end)
            src = dict(st, ok=ok, rsZ=st["Zp"], rsW=st["Wp"], rsT=t_stop,
                       rsL=jnp.imag(st["Wp"]), rsH=st["sH"])
        for key in out:
            if key in src:
                out[key] = out[key].at[idx].set(src[key], mode="drop")
        free = ~st["act"]
        rank = jnp.cumsum(free.astype(i32), dtype=i32) - 1
        cell = jnp.where(free, next_cell + rank, st["cell"])
        n_free = jnp.sum(free.astype(i32), dtype=i32)
        f = fresh(cell)
        keys = list(st)
        st = dict(zip(keys, _fuse([jnp.where(free, f[key], st[key]) for key in keys]), strict=True))
        return st, out, next_cell + n_free

    zc = jnp.zeros((ncell,), cdtype)
    zr = jnp.zeros((ncell,), dtype)
    rec_keys = ("r1", "r2", "rs") + (("r3", "r4") if tail else ())
    out0 = dict(
        n_min=jnp.zeros((ncell,), i32), found=jnp.zeros((ncell,), bool),
        ok=jnp.zeros((ncell,), bool), n_steps=jnp.zeros((ncell,), i32),
        **{f"{r}{f}": (zc if f in "ZW" else zr) for r in rec_keys for f in "ZWTLH"},
    )
    if tail:
        out0.update(f3=out0["found"], f4=out0["found"], conv=out0["found"],
                    **{key: zr + nan for key in ("dE", "ts", "bdE", "bts", "Tu")})

    def cond(carry):
        st, _, next_cell, it = carry
        return (jnp.any(st["act"]) | (next_cell < live_n)) & (it < max_iters)

    def body(carry):
        st, out, next_cell, it = carry
        # Two steps per loop iteration: each iteration of XLA's loop costs a fixed
        # overhead (the loop test, and the copy of every state array back into the
        # loop's buffers, one small kernel each), about a fifth of a step of 2048 lanes.
        # Measured, 2 cores: the 256^2 zone map 0.69 -> 0.61 s, the design job's 10^4
        # Monte-Carlo samples (tail) 3.4 -> 2.8 s; unrolling 4 or 8 steps was no faster
        # and compiles longer.
        st = lax.fori_loop(0, refill_every, lambda _, s: step(s), st, unroll=2)
        st, out, next_cell = harvest_refill(st, out, next_cell)
        return st, out, next_cell, it + refill_every

    carry = (fresh(jnp.arange(L, dtype=i32)), out0, jnp.asarray(L, i32), jnp.asarray(0, i32))
    st, out, _, it = lax.while_loop(cond, body, carry)
    # Lanes still running at max_iters keep ok = False; report their steps.
    idx = jnp.where(st["cell"] < live_n, st["cell"], ncell)
    out["n_steps"] = out["n_steps"].at[idx].set(st["n_steps"], mode="drop")
    return out, it


@partial(jax.jit, static_argnames=("order", "tol", "lanes", "refill_every", "max_iters",
                                   "max_steps", "samples"))
def _lanes_jit(m1c, m2c, m3c, w0, k, t_end, tp=None, n_live=None, *, order, tol, lanes,
               refill_every, max_iters, max_steps, samples=1):
    # n_live arrives as this device's (1,) slice (shard_map) or a (1,) array.
    n_live = None if n_live is None else n_live[0]
    out, it = _run_lanes(m1c, m2c, m3c, w0, k, t_end, tp, n_live, order=order, tol=tol,
                         lanes=lanes,
                         refill_every=refill_every, max_iters=max_iters, max_steps=max_steps,
                         samples=samples)
    return out, it[None]


def _lanes_program(m1c, m2c, m3c, w0, k, t_end, tp, n_live, kw):
    """:func:`_lanes_jit` with its static options ``kw`` (a dict of ints and floats) as an
    argument: the one-device batch, compiled through flatspin_jax/programs.py (a command
    keeps it on disk; the options are in the program's key)."""
    return _lanes_jit(m1c, m2c, m3c, w0, k, t_end, tp, n_live, **kw)


# -- event location inside a saved step ----------------------------------------------------


def _value_and_rate(coef, tau):
    """A series and its tau-derivative at tau (Horner on the coefficient list)."""
    p, dp = coef[-1], jnp.zeros_like(tau)
    for cn in coef[-2::-1]:
        dp = dp * tau + p
        p = p * tau + cn
    return p, dp


def _locate(Z, W, lo_t, hi_t, m1, m2, m3, kind, k, *, order, iters):
    """Event time [s] in the step from state (Z, W) = (w1 + i w2, w3 + i t0): zero of
    w1' (``kind`` 0), of k1 w3^2 - k3 w1^2 (1), of w3 (2) or of w2 (3), bracketed in
    [lo_t, hi_t]."""
    w1, w2, w3, t0 = _unpack(Z, W)
    k1, k2, k3 = k
    lo0 = lo_t - t0
    h = hi_t - t0
    a, b, c = _coefficients(w1, w2, w3, (m1, m2, m3), k, order)
    # The step's coefficients in one fused loop, and each Newton iteration in one (_fuse):
    # XLA otherwise fused each consumer with its own copy of the coefficient chain
    # (measured, 2 cores, blocks of 8192 records: 4.5 against 6.3 ms per block, half the
    # compiled code, 1.2 against 2.0 s to compile).
    n = len(a)
    coef = _fuse(a + b + c)
    a, b, c = coef[:n], coef[n:2 * n], coef[2 * n:]

    def g(tau):
        (v1, d1), (v2, d2), (v3, d3) = (_value_and_rate(x, tau) for x in (a, b, c))
        # w1'' from the series, for the w1' condition
        dd = jnp.zeros_like(tau)
        for j in range(n - 1, 1, -1):
            dd = dd * tau + j * (j - 1) * a[j]
        gsep = k1 * v3 * v3 - k3 * v1 * v1
        dsep = 2.0 * (k1 * v3 * d3 - k3 * v1 * d1)
        gv = jnp.where(kind == 1, gsep, jnp.where(kind == 2, v3, jnp.where(kind == 3, v2, d1)))
        dv = jnp.where(kind == 1, dsep, jnp.where(kind == 2, d3, jnp.where(kind == 3, d2, dd)))
        return gv, dv

    g0, _ = g(lo0)
    g1, _ = g(h)
    den = g0 - g1
    tau0 = jnp.where(den != 0, lo0 + (h - lo0) * g0 / jnp.where(den != 0, den, 1.0),
                     0.5 * (lo0 + h))
    tau0 = jnp.clip(tau0, lo0, h)

    def newton(_, st):
        lo, hi, tau = st
        gv, dg = g(tau)
        same = jnp.sign(gv) == jnp.sign(g0)
        lo = jnp.where(same, tau, lo)
        hi = jnp.where(same, hi, tau)
        tn = tau - gv / jnp.where(dg != 0, dg, 1.0)
        inside = (tn >= lo) & (tn <= hi)
        return tuple(_fuse([lo, hi, jnp.where(inside, tn, 0.5 * (lo + hi))]))

    # A fixed number of iterations: stopping a block early where its records have
    # converged was no faster (their times then frozen, so that a record's result does
    # not depend on its block: measured on the 256^2 map, 0.12 s against 0.11 s).
    _, _, tau = lax.fori_loop(0, iters, newton, (lo0, h, tau0))
    return t0 + tau


# -- public entry point --------------------------------------------------------------------


def classify_batch(
    craft: Spacecraft,
    omega0: ArrayLike,
    torques: ArrayLike,
    *,
    t_end: float = 200.0,
    tol: float | None = None,
    order: int | None = None,
    dtype=None,
    lanes: int | None = None,
    refill_every: int = 8,
    max_iters: int = 10_000_000,
    max_steps: int = DEFAULT_MAX_STEPS,
    minima_times: bool = True,
    schedule: str | None = "auto",
    devices=None,
) -> TaylorResult:
    """Classify the recoveries from ``omega0`` [rad/s] under each constant body-fixed
    torque ``torques[i]`` [N m] (shape (N, 3)) over 0 <= t <= ``t_end`` [s].

    Per-case parameters: ``craft`` may have batched leaves (A, B, C each a scalar or of
    shape (N,)) and ``omega0`` may be (N, 3); they broadcast against the torques (a
    size-1 batch axis, e.g. torques of shape (1, 3), broadcasts too). Case i then uses
    craft i, state i and torque i. With one craft and one (3,) state the inertia
    coefficients and the state are shared scalars of the compiled loop, as before; per-
    case ones ride along in each lane (refilled with its case).

    ``tol``: local Taylor tolerance (default 1e-13 in float64, 1e-6 in float32); ``order``
    overrides the Jorba-Zou order. ``lanes`` cases run in lock-step per device (None:
    the largest power of two <= N per device, / 8, clipped to [256, 2048]) and finished
    lanes are refilled every ``refill_every`` steps; ``max_iters`` bounds the lock-step
    iterations per device and
    ``max_steps`` the Taylor steps per case: a case cut off by either is ``unfinished``
    (``ok`` False, module docstring), never a class. Rows with T1 < 0 are run as their
    mirror (:func:`half_plane`, module docstring).
    ``minima_times=False`` skips locating the w1 minima (only those that share the
    crossing's step are located, where they decide the class; ``t_first_min_w1`` and
    ``t_second_min_w1`` are then NaN): the classes and t_sep are the same, and a zone
    map, which reports neither minimum, refines less than half the records (the 256^2
    map: 45 310 instead of 104 407). ``schedule="auto"`` starts the cases expected to run
    longest first (see :func:`_schedule`), ``None`` keeps the input order; it changes
    only the wall time, never a result. The batch splits evenly over ``devices``
    (default: all local accelerators; on CPU one device, whose thread pool already uses
    every core). Returns a :class:`TaylorResult` of numpy arrays; compilation happens
    on the first call for each size bucket of N per device (:func:`_bucket`) and options.
    """
    out, ctx = _run_batch(craft, omega0, torques, t_end=t_end, tol=tol, order=order,
                          dtype=dtype, lanes=lanes, refill_every=refill_every,
                          max_iters=max_iters, max_steps=max_steps, schedule=schedule,
                          devices=devices)
    m, k, kc, order, double, devices, n, npdt = (
        ctx[key] for key in ("m", "k", "kc", "order", "double", "devices", "n", "npdt"))

    found, n_min = out["found"], out["n_min"]
    nan = np.asarray(np.nan, npdt)
    t_sep = np.full(n, nan)
    t1 = np.full(n, nan)
    t2 = np.full(n, nan)
    # Records to refine: every crossing; the second minimum where it shares the
    # crossing's step (then it decides the class) or when minima times are wanted; the
    # first minimum only then (the rule reads the second).
    same2 = found & (n_min >= 2) & (out["r2T"] == out["rsT"])
    jobs = [("rs", found, True)]
    jobs.append(("r2", (n_min >= 2) if minima_times else same2, False))
    jobs.append(("r1", (n_min >= 1) if minima_times else np.zeros(n, bool), False))
    idx_all, is_sep, Zs, Ws, Ls, Hs = [], [], [], [], [], []
    for tag, sel, sep in jobs:
        idx = np.nonzero(sel)[0]
        idx_all.append(idx)
        is_sep.append(np.full(idx.shape, sep))
        Zs.append(out[tag + "Z"][idx])
        Ws.append(out[tag + "W"][idx])
        Ls.append(out[tag + "L"][idx])
        Hs.append(out[tag + "H"][idx])
    rec = np.concatenate(idx_all)
    times = _locate_host(np.concatenate(Zs), np.concatenate(Ws), np.concatenate(Ls),
                         np.concatenate(Hs), m[rec], np.concatenate(is_sep),
                         k if kc is None else kc[rec], order, double, devices[0])
    _join(ctx["pending"])
    pos = 0
    for idx, dest in zip(idx_all, (t_sep, t2, t1), strict=True):
        dest[idx] = times[pos:pos + idx.size]
        pos += idx.size
    # A minimum in the crossing step counts only if it precedes the crossing.
    t1 = np.where(found & (t1 > t_sep), nan, t1)
    t2 = np.where(found & (t2 > t_sep), nan, t2)
    # Without minima times, a second minimum before the crossing's step still decides:
    # its bracket end (before the crossing's step) stands in for its time.
    t2_rule = np.where(np.isfinite(t2), t2,
                       np.where((n_min >= 2) & ~same2, out["r2H"], nan))
    # A lane cut off by a budget has no class (its crossing may still be ahead).
    motion = np.asarray(motion_code_of(found, t_sep, t2_rule, out["ok"]))
    if not minima_times:  # not located: the few located for the rule are not reported
        t1, t2 = np.full(n, nan), np.full(n, nan)
    return TaylorResult(motion=motion.astype(np.int32), t_sep=t_sep, t_first_min_w1=t1,
                        t_second_min_w1=t2, n_steps=out["n_steps"], ok=out["ok"])


#: Window samples a tail step may hold (module docstring, "The tail"): all but the last
#: on the step polynomial, the last at the step's end. 1 clips every sample to a step end.
_SAMPLES_PER_STEP = 3

#: The tail's first pass runs every case to at most this many times ``t_end``
#: (:func:`residual_batch`); the cases that need longer horizons go on in a second pass.
_FIRST_PASS_HORIZONS = 4

#: Scalar options of the tail, in the order the lanes receive them (:func:`_run_lanes`).
_TAIL_OPTIONS = ("t_cap", "cross_by", "rtol", "atol", "t_s_atol", "classes_only")


class TaylorResidual(eqx.Module):
    """Per-case results of :func:`residual_batch` (numpy arrays of shape (N,)).

    The classification of :class:`TaylorResult` (``motion``, ``t_sep``, ``t_first_min_w1``,
    ``t_second_min_w1`` [s]: the events up to the crossing, at the horizon used), the
    events ``t_w3_zero`` (first w3 = 0, either sign) and ``t_w2_zero`` (first w2 = 0 after
    it) [s], and the tail: ``dE_max_final`` = dE_max(inf) [N m] and ``t_s`` [s] at the
    horizon ``t_end_used`` [s], with the bounds ``dE_max_final_bound`` [N m] and
    ``t_s_bound`` [s] on their errors (those of :mod:`flatspin_jax.recovery.converge`),
    ``converged`` (both bounds within the tolerance). NaN where the event did not occur
    (every tail field without a crossing; ``t_s`` and its bound also where T1 = 0).
    ``n_steps`` Taylor steps; ``ok`` False where a budget (``max_steps``, ``max_iters``)
    ran out before the horizon rule stopped the lane: the tail fields are then those of
    the last horizon it completed (NaN if none from t_end on, ``t_end_used`` NaN),
    ``converged`` False, and ``motion`` ``unfinished`` unless the crossing was found.
    """

    motion: np.ndarray
    t_sep: np.ndarray
    t_first_min_w1: np.ndarray
    t_second_min_w1: np.ndarray
    t_w3_zero: np.ndarray
    t_w2_zero: np.ndarray
    t_s: np.ndarray
    dE_max_final: np.ndarray
    dE_max_final_bound: np.ndarray
    t_s_bound: np.ndarray
    t_end_used: np.ndarray
    converged: np.ndarray
    n_steps: np.ndarray
    ok: np.ndarray

    @property
    def recovered(self) -> np.ndarray:
        """A separatrix crossing within the horizon used."""
        return np.isfinite(self.t_sep)


def residual_batch(
    craft: Spacecraft,
    omega0: ArrayLike,
    torques: ArrayLike,
    *,
    t_end: float = 200.0,
    t_cap: float = 3200.0,
    rtol: float = 1e-3,
    atol: float = 1e-4,
    t_s_atol: float = 1e-2,
    crossing_by: float | None = None,
    tol: float | None = None,
    order: int | None = None,
    dtype=None,
    lanes: int | None = None,
    refill_every: int = 8,
    max_iters: int = 100_000_000,
    max_steps: int = 4 * DEFAULT_MAX_STEPS,
    schedule="auto",
    devices=None,
    classes_only: bool = False,
    pad_to: int | None = None,
) -> TaylorResidual:
    """dE_max(inf), t_s (with their error bounds), t(w3 = 0), t(w2 = 0) and the class of
    the recoveries from ``omega0`` [rad/s] under each constant body-fixed torque
    ``torques[i]`` [N m] (shape (N, 3)): the horizon rule of
    :func:`flatspin_jax.recovery.converge.evaluate_converged` on the Taylor lanes (module
    docstring, "The tail").

    Each lane runs through the horizons t_end / 2, ``t_end``, 2 ``t_end``, ... [s]; at
    each from ``t_end`` on the estimates of its window (:mod:`.tail`, the estimator of
    :func:`~flatspin_jax.recovery.events.metrics_from_trajectory`) get the bounds of
    :func:`~flatspin_jax.recovery.converge.error_bound` from the two horizons before, and
    the lane stops where both meet max(rtol |dE|, ``atol`` [N m]) and max(rtol |t_s|,
    ``t_s_atol`` [s]), or at ``t_cap`` [s] (which must be ``t_end`` times a power of two:
    the windows of the horizons are then disjoint), or at the first horizon >=
    ``crossing_by`` [s] without a crossing (default ``t_cap``, the rule of
    evaluate_converged; ``crossing_by=t_end`` gives the classes of
    :func:`classify_batch` at ``t_end`` and spares the no-recovery lanes the long run).
    ``max_steps`` (Taylor steps per case) and ``max_iters`` bound a lane (``ok`` False,
    :class:`TaylorResidual`). The craft, state and engine options are those of
    :func:`classify_batch` (per-case craft and states, T1 < 0 run as the mirror, whose
    tail estimates are those of the original motion: E and H^2 are the same), except
    ``lanes`` (default the largest power of two <= N per device, / 16, in [64, 1024]: the
    lanes' lengths differ far more; with one horizon, ``t_cap = t_end``, a quarter of that
    power of two, in [64, 1024]; ``lanes`` sets the first pass's, the second pass takes
    the default for its own number of cases, module docstring "The tail") and
    ``schedule``, which may also be an array (N,) of expected lengths, run longest first
    (NaN first), e.g. the crossing times ``classify_batch(...).t_sep`` (a late crossing needs a
    long tail; measured on the recovering cells of the 64^2 and
    128^2 maps: within the noise of "auto", +-20 %). float64 is the validated path;
    ``dtype=jnp.float32`` runs (tol 1e-6), but the window sums then carry rounding errors
    that the bounds do not cover (measured: 1e-5 relative in dE_max(inf) at 200 s, 0.6 %
    for 001 Table 2 row 65 at 800 s). ``classes_only=True`` stops each lane at its
    crossing's step: the same class, t_sep and ``t_second_min_w1`` as the full run (the
    same program and steps up to there) at a fraction of the cost, for a caller that
    needs no residual; every other event and tail field is then NaN and ``converged``
    False. ``pad_to`` (at least N): the size bucket and lanes of a batch of that many
    cases, of which only the N given run, so that a caller whose batches vary in size
    shares one compiled program without computing padding. Returns a
    :class:`TaylorResidual` of numpy arrays; compilation happens on the first call for
    each size bucket of N per device (:func:`_bucket`) and options.
    """
    t_end, t_cap = float(t_end), float(t_cap)
    if not (math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end must be a positive number of seconds, got t_end={t_end}")
    ratio = t_cap / t_end if math.isfinite(t_cap) else math.nan
    doublings = round(math.log2(ratio)) if ratio >= 1 else -1
    if doublings < 0 or t_end * 2.0**doublings != t_cap:
        raise ValueError(f"t_cap must be t_end = {t_end} s times a power of two (the "
                         f"horizons' windows must not overlap), got t_cap={t_cap}")
    cross_by = t_cap if crossing_by is None else float(crossing_by)
    if not t_end <= cross_by <= t_cap:
        raise ValueError(f"crossing_by must lie in [t_end, t_cap] = [{t_end}, {t_cap}] s, "
                         f"got crossing_by={crossing_by}")
    check_tolerances(rtol, atol, t_s_atol)
    if not isinstance(classes_only, (bool, np.bool_)):
        raise ValueError(f"classes_only must be True or False, got {classes_only!r}")
    if pad_to is not None and (isinstance(pad_to, bool)
                               or not isinstance(pad_to, (int, np.integer)) or pad_to < 1):
        raise ValueError(f"pad_to must be None or a positive int, got {pad_to!r}")
    opts = dict(t_cap=t_cap, cross_by=cross_by, rtol=float(rtol), atol=float(atol),
                t_s_atol=float(t_s_atol), classes_only=float(bool(classes_only)))
    def run(craft_, omega0_, torques_, t_cap_, schedule_, lanes_, pad_to_=None):
        return _run_batch(craft_, omega0_, torques_, t_end=t_end, tol=tol, order=order,
                          dtype=dtype, lanes=lanes_, refill_every=refill_every,
                          max_iters=max_iters, max_steps=max_steps, schedule=schedule_,
                          devices=devices, tail={key: (t_cap_ if key == "t_cap" else opts[key])
                                                 for key in _TAIL_OPTIONS}, pad_to=pad_to_)

    # Two passes (module docstring, "The tail"): every case to the horizon t_first, then
    # the few that the rule would carry further, from t = 0 to t_cap on lanes of their own.
    # A lane's arithmetic does not depend on the others, so the results are those of one
    # pass; only the lock-step schedule changes.
    t_first = min(t_cap, _FIRST_PASS_HORIZONS * t_end)
    out, ctx = run(craft, omega0, torques, t_first, schedule, lanes, pad_to)
    if t_first < t_cap:
        go_on = (out["ok"] & (out["Tu"] == t_first) & ~out["conv"]
                 & (out["found"] | (t_first < cross_by)))
        idx = np.nonzero(go_on)[0]
        if idx.size:
            inertia, w0_all, n_all = batch_inputs(craft, omega0, np.asarray(torques, float))
            sub_craft = craft if inertia.ndim == 1 else Spacecraft(
                *(np.ascontiguousarray(inertia[idx, j]) for j in range(3)))
            sub_w0 = w0_all if w0_all.ndim == 1 else w0_all[idx]
            sub_T = np.broadcast_to(np.asarray(torques, float), (n_all, 3))[idx]
            sub_sched = schedule if isinstance(schedule, str) or schedule is None else (
                np.asarray(schedule, float)[idx])
            out2, _ = run(sub_craft, sub_w0, sub_T, t_cap, sub_sched, None)
            for key, v in out2.items():
                out[key][idx] = v
    m, k, kc, order, double, devices, n, npdt = (
        ctx[key] for key in ("m", "k", "kc", "order", "double", "devices", "n", "npdt"))
    found, n_min, f3, f4 = out["found"], out["n_min"], out["f3"], out["f4"]
    nan = np.asarray(np.nan, npdt)
    # Every event record is refined (kinds of _locate: 0 w1 minimum, 1 crossing, 2 w3,
    # 3 w2); the minima are counted up to the crossing's step only. Classes only: the
    # crossing and the second minimum (the rule reads it), nothing after the crossing.
    none = np.zeros(n, bool)
    jobs = (("rs", found, 1), ("r2", n_min >= 2, 0),
            ("r1", none if classes_only else n_min >= 1, 0),
            ("r3", none if classes_only else f3, 2), ("r4", none if classes_only else f4, 3))
    times = {}
    idx_all, kinds, cols = [], [], {f: [] for f in "ZWLH"}
    for tag, sel, kind in jobs:
        idx = np.nonzero(sel)[0]
        idx_all.append(idx)
        kinds.append(np.full(idx.shape, kind))
        for f in "ZWLH":
            cols[f].append(out[tag + f][idx])
    rec = np.concatenate(idx_all)
    located = _locate_host(*(np.concatenate(cols[f]) for f in "ZWLH"), m[rec],
                           np.concatenate(kinds), k if kc is None else kc[rec], order,
                           double, devices[0])
    _join(ctx["pending"])
    pos = 0
    for (tag, _, _), idx in zip(jobs, idx_all, strict=True):
        times[tag] = np.full(n, nan)
        times[tag][idx] = located[pos:pos + idx.size]
        pos += idx.size
    t_sep, t1, t2, t3, t4 = (times[tag] for tag in ("rs", "r1", "r2", "r3", "r4"))
    t1 = np.where(found & (t1 > t_sep), nan, t1)
    t2 = np.where(found & (t2 > t_sep), nan, t2)
    # w2 = 0 after t_w3 inside the w3 step itself: that step, cut at t_w3 (as the diffrax
    # path cuts it, events.find_event after_time), is searched first.
    idx3 = np.nonzero(f3 & ~classes_only)[0]
    if idx3.size:
        hit, lo, hi = _zero_after(out["r3Z"][idx3], out["r3W"][idx3], t3[idx3],
                                  out["r3T"][idx3], m[idx3].astype(np.float64),
                                  [float(v) for v in k] if kc is None else kc[idx3], order)
        sel = idx3[hit]
        if sel.size:
            t4[sel] = _locate_host(out["r3Z"][sel], out["r3W"][sel], lo[hit], hi[hit],
                                   m[sel], np.full(sel.shape, 3),
                                   k if kc is None else kc[sel], order, double, devices[0])
    t4 = np.where(np.isfinite(t3), t4, nan)
    ok = out["ok"]
    motion = np.asarray(motion_code_of(found, t_sep, t2, ok | found))
    if classes_only:  # no tail was read (a lane stopped at its crossing)
        for key in ("ts", "dE", "bdE", "bts", "Tu"):
            out[key] = np.full(n, nan)
        out["conv"] = np.zeros(n, bool)
    return TaylorResidual(
        motion=motion.astype(np.int32), t_sep=t_sep, t_first_min_w1=t1, t_second_min_w1=t2,
        t_w3_zero=t3, t_w2_zero=t4, t_s=out["ts"], dE_max_final=out["dE"],
        dE_max_final_bound=out["bdE"], t_s_bound=out["bts"], t_end_used=out["Tu"],
        converged=out["conv"] & ok, n_steps=out["n_steps"], ok=ok)


def _zero_after(Z, W, t_a, t_b, m, k, order):
    """The first w2 = 0 (either sign) in (t_a, t_b] of the steps from (Z, W) [one row per
    case], by the in-step rule (recovery/crossings.py) on the step polynomial: (found, lo,
    hi) with the bracket [lo, hi] [s] for :func:`_locate`. The extremum is the root of w2'
    bisected on the polynomial, as events.find_event does on the dense interpolant. numpy
    (the rows are few and this runs once: no compilation); ``k`` three scalars or (n, 3)."""
    w1, w2, w3 = np.real(Z), np.imag(Z), np.real(W)
    t0 = np.imag(W)
    kk = tuple(k) if not isinstance(k, np.ndarray) else tuple(k[:, i] for i in range(3))
    kk = tuple(np.asarray(v, np.float64) for v in kk)
    _, b_coef, _ = _coefficients(w1, w2, w3, (m[:, 0], m[:, 1], m[:, 2]), kk, order)
    d_coef = [(n + 1) * b_coef[n + 1] for n in range(order)]

    def val(tau):
        return _horner(b_coef, tau)

    def rate(tau):
        return _horner(d_coef, tau)

    a = np.where(np.isfinite(t_a), t_a, t_b) - t0
    b = t_b - t0
    split = (rate(a) * rate(b) < 0) & (b > a)
    lo, hi, r_lo = a.copy(), b.copy(), rate(a)
    for _ in range(BISECTION_ITERS):
        mid = 0.5 * (lo + hi)
        r_mid = rate(mid)
        same = np.sign(r_mid) == np.sign(r_lo)
        lo, hi, r_lo = np.where(same, mid, lo), np.where(same, hi, mid), np.where(same, r_mid, r_lo)
    tm = np.where(split, 0.5 * (lo + hi), b)
    found, in_first = (np.asarray(x) for x in first_root(val(a), val(tm), val(b), split,
                                                         "either"))
    lo = np.where(split & ~in_first, tm, a)
    hi = np.where(in_first, tm, b)
    return found & np.isfinite(t_a) & (b > a), t0 + lo, t0 + hi


def _run_batch(craft, omega0, torques, *, t_end, tol, order, dtype, lanes, refill_every,
               max_iters, max_steps, schedule, devices, tail=None, pad_to=None):
    """Validate, mirror, queue and run a batch on the lock-step lanes (:func:`_run_lanes`).

    ``tail``: None (classification) or the tail's scalar options (t_cap, cross_by, rtol,
    atol, t_s_atol, classes_only). ``pad_to``: queue and lanes as for a batch of that many
    cases (at least N; only the N run). Returns (out, ctx): the lanes' per-case arrays
    (numpy, input order) and what the event location needs (m, k or per-case kc, order,
    double, devices, n)."""
    torques = np.asarray(torques, dtype=np.float64)
    if torques.ndim != 2 or torques.shape[1] != 3:
        raise ValueError(f"torques must have shape (N, 3), got {torques.shape}")
    inertia, w0_np, n = batch_inputs(craft, omega0, torques)
    if pad_to is not None and pad_to < n:
        raise ValueError(f"pad_to must be at least the batch's {n} cases, got {pad_to}")
    _check_finite("torques", torques)
    _check_finite("omega0", w0_np)
    _check_finite("craft inertia (A, B, C)", inertia)
    for name, v in (("max_steps", max_steps), ("max_iters", max_iters)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 < v < 2**31:
            raise ValueError(f"{name} must be an int in [1, 2^31), got {v!r}")
    if torques.shape[0] != n:
        torques = np.broadcast_to(torques, (n, 3))
    torques, w0_np, _ = half_plane(torques, w0_np)
    if dtype is None:
        dtype = jnp.result_type(float)
    dtype = jnp.dtype(dtype)
    double = jnp.finfo(dtype).bits >= 64
    if tol is None:
        tol = 1e-13 if double else 1e-6
    if not 0 < tol < 1:
        raise ValueError(f"need 0 < tol < 1, got {tol}")
    order = taylor_order(tol) if order is None else int(order)
    if order < 2:
        raise ValueError(f"order must be >= 2, got {order}")
    npdt = np.dtype(dtype.name)
    if inertia.ndim == 1:  # one craft: scalar coefficients (the fast shared path)
        A, B, C = (float(v) for v in inertia)
        k = tuple(jnp.asarray(v, dtype) for v in ((C - B) / A, (C - A) / B, (B - A) / C))
        kc = None
        m = (torques / np.array([A, B, C])).astype(npdt)
    else:  # per-case craft: (N, 3) inertias, per-case coefficients
        A, B, C = inertia.T
        kc = np.stack([(C - B) / A, (C - A) / B, (B - A) / C], axis=1).astype(npdt)
        k = None
        m = (torques / inertia).astype(npdt)
    w0 = jnp.asarray(w0_np.astype(npdt)) if w0_np.ndim == 1 else None
    te = jnp.asarray(t_end, dtype)
    if devices is None:
        # XLA:CPU already spreads the fused step over the host's cores from one device
        # (measured: 2 cores busy); splitting over forced host devices was slower.
        devs = jax.local_devices()
        devices = devs[:1] if devs[0].platform == "cpu" else devs
    devices = list(devices)
    nd = len(devices)
    per = -(-max(n, pad_to or 0) // nd)
    # The queue of each device is padded to a size bucket and only its first cases run
    # (``n_live``), so one compilation serves every batch size of a bucket; the lanes
    # follow from the bucket, so they are the same for all sizes in it.
    size = _bucket(per)
    if lanes is None and tail is None:  # measured on the 128^2 and 256^2 zone maps (2-core CPU)
        lanes = int(min(2048, max(256, (size // 2) // 8)))
    elif lanes is None and tail["t_cap"] == t_end:
        # One horizon (the design searches' grids, batch/grid.py): every lane runs to
        # t_end, so lanes of about equal length; more lanes per case, fewer lock-step
        # iterations (measured on 2 cores, 200 s, perturbed paper craft: 2048 cases 0.46 s
        # with 512 lanes against 0.73 s with 128, 7680 cases 1.81 s with 1024 against 2.19 s
        # with 256; 46 cases 0.075 s with 128 against 0.071 s with 64).
        lanes = int(min(1024, max(64, size // 8)))
    elif lanes is None:
        lanes = _tail_lanes(size)
    kw = dict(order=order, tol=float(tol), lanes=int(max(1, min(lanes, size))),
              refill_every=int(refill_every), max_iters=int(max_iters),
              max_steps=int(max_steps))
    if tail is not None:
        kw["samples"] = int(_SAMPLES_PER_STEP)
    # Queue order: expected-longest first (so no long case starts late and idles the
    # other lanes at the end), then dealt round-robin to the devices so each gets the
    # same mix. src[pos] = the case at queue position pos (padding repeats the last).
    queue = _schedule(m, w0_np, schedule)
    src_pos = np.arange(size * nd).reshape(size, nd).T.reshape(-1)
    valid = src_pos < n
    src = queue[np.minimum(src_pos, n - 1)]
    # Cases per device: device d holds the queue positions d, d + nd, ..., first.
    n_live = np.sum(valid.reshape(nd, size), axis=1).astype(np.int32)
    mp = m[src]
    if nd == 1:
        put = partial(jax.device_put, device=devices[0])
    else:
        mesh = jax.sharding.Mesh(np.asarray(devices), ("d",))
        put = partial(jax.device_put,
                      device=jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("d")))
    cols = [put(mp[:, i]) for i in range(3)]
    w0_arg = w0 if w0 is not None else tuple(
        put(np.ascontiguousarray(w0_np[src, i].astype(npdt))) for i in range(3))
    k_arg = k if kc is None else tuple(put(np.ascontiguousarray(kc[src, i])) for i in range(3))
    tp = None
    if tail is not None:
        # the inertia scales of the tail's estimates and floors: A and B C / 2A
        if inertia.ndim == 1:
            A_, B_, C_ = (float(v) for v in inertia)
            tp = dict(A=jnp.asarray(A_, dtype), sE=jnp.asarray(B_ * C_ / (2 * A_), dtype))
        else:
            Ai, Bi, Ci = inertia[src].T
            tp = dict(A=put(np.ascontiguousarray(Ai.astype(npdt))),
                      sE=put(np.ascontiguousarray((Bi * Ci / (2 * Ai)).astype(npdt))))
        tp.update({key: jnp.asarray(v, dtype) for key, v in tail.items()})
    live = put(n_live)
    pending = None
    if nd == 1 and programs.keeping():
        # The event refinement that follows the lanes compiles meanwhile in the background
        # where a command keeps its programs (flatspin_jax/programs.py): one dummy record.
        w = w0_np if w0_np.ndim == 1 else w0_np[0]
        cdt = np.result_type(npdt, np.complex64)
        pending = _locate_host(np.asarray([w[0] + 1j * w[1]], cdt),
                               np.asarray([w[2] + 0j], cdt), np.zeros(1, npdt),
                               np.full(1, 1e-3, npdt), m[:1], np.zeros(1, bool),
                               k if kc is None else kc[:1], order, double, devices[0],
                               prefetch=True)
    if nd == 1:
        # XLA's fusion emitters: the lock-step loop runs 1.6x faster with them
        # (flatspin_jax/programs.py, EMITTERS).
        out, _ = programs.call("taylor_lanes", _lanes_program, *cols, w0_arg, k_arg, te, tp,
                               live, kw, emitters="fusion")
    else:
        f = _sharded(mesh, kw, w0 is None, kc is not None, tp is not None,
                     inertia.ndim == 2)
        out, _ = f(*cols, w0_arg, k_arg, te, tp, live)
    def unqueue(x):
        x = np.asarray(x)
        y = np.empty((n,) + x.shape[1:], x.dtype)
        y[src[valid]] = x[valid]
        return y

    out = {key: unqueue(v) for key, v in out.items()}
    ctx = dict(m=m, k=k, kc=kc, order=order, double=double, devices=devices, n=n, npdt=npdt,
               pending=pending)
    return out, ctx


def half_plane(torques, omega0):
    """Map the rows with T1 < 0 into the half-plane T1 >= 0 by the rotation by pi about z
    (module docstring): (T1, T2, T3) -> (-T1, -T2, T3) and (w1, w2, w3) -> (-w1, -w2, w3).

    ``torques`` (N, 3) [N m]; ``omega0`` (3,) or (N, 3) [rad/s]. Returns (torques,
    omega0, flipped): new arrays (the inputs are not modified), omega0 per case (N, 3)
    only where a mirrored row changes it (a state with w1 = w2 = 0 is its own mirror),
    ``flipped`` (N,) bool the rows that were mapped.
    """
    T = np.array(torques, dtype=np.float64)
    w0 = np.asarray(omega0, dtype=np.float64)
    flip = T[:, 0] < 0
    if not flip.any():
        return T, w0, flip
    T[flip, :2] *= -1.0
    if w0.ndim == 2 or w0[0] != 0 or w0[1] != 0:
        w0 = np.array(np.broadcast_to(w0, T.shape))
        w0[flip, :2] *= -1.0
    return T, w0, flip


def _check_finite(name, x):
    x = np.asarray(x)
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        where = f" at row {int(bad[0])}" if x.ndim == 2 else ""
        raise ValueError(f"{name} must be finite, got {x[tuple(bad)]}{where}"
                         + (f": {x[bad[0]].tolist()}" if x.ndim == 2 else ""))


def batch_inputs(craft, omega0, torques):
    """Validate and broadcast the batch axes of the craft, state and torques.

    Returns (inertia, w0, N): inertia (3,) for one craft or (N, 3) when ``craft``'s
    leaves A, B, C have shape (N,) (or (1,)); w0 (3,) for one state or (N, 3); N the
    common batch size (torques (N, 3) or (1, 3)).
    """
    leaves = [np.asarray(v, dtype=np.float64) for v in (craft.A, craft.B, craft.C)]
    n = torques.shape[0]
    sizes = [n]
    for name, v in zip("ABC", leaves, strict=True):
        if v.ndim > 1:
            raise ValueError(f"craft.{name} must be a scalar or shape (N,), got {v.shape}")
        if v.ndim == 1:
            sizes.append(v.shape[0])
    w0 = np.asarray(omega0, dtype=np.float64)
    if w0.shape != (3,) and (w0.ndim != 2 or w0.shape[1] != 3):
        raise ValueError(f"omega0 must have shape (3,) or (N, 3), got {w0.shape}")
    if w0.ndim == 2:
        sizes.append(w0.shape[0])
    big = {s for s in sizes if s != 1}
    if len(big) > 1:
        raise ValueError(f"batch sizes do not broadcast: torques {torques.shape}, "
                         f"craft {[v.shape for v in leaves]}, omega0 {w0.shape}")
    n = big.pop() if big else 1
    if all(v.ndim == 0 for v in leaves):
        inertia = np.array([float(v) for v in leaves])
    else:
        inertia = np.stack([np.broadcast_to(v, (n,)) for v in leaves], axis=1)
    if w0.ndim == 2:
        w0 = np.broadcast_to(w0, (n, 3))
    return inertia, w0, n


def _schedule(m, w0, schedule):
    """Queue order of the cases (a permutation of range(N)).

    An array (N,): the cases by decreasing value, NaN first (e.g. the crossing times of
    :func:`classify_batch` for :func:`residual_batch`: a late crossing needs a long
    tail, none the longest).

    "auto": the divergent no-recovery cases run the whole horizon at growing rates and
    cost the most steps; from a spin about +-z they are those with m2 w3(0) > 0 (001
    Fig. 2, first quadrant for +z). Sorting by m2 sign(w3(0)) descending, then by |m|
    descending, puts them first and leaves the cheap fast recoveries for the end.
    ``w0`` is one (3,) state or per-case states (N, 3): the sign is then each case's
    own w3(0) (m is per case already, so per-case inertias need nothing more).
    """
    n = m.shape[0]
    if schedule is None:
        return np.arange(n)
    if not isinstance(schedule, str):
        prio = np.asarray(schedule, dtype=np.float64)
        if prio.shape != (n,):
            raise ValueError(f"a schedule array needs shape ({n},), got {prio.shape}")
        return np.argsort(-np.where(np.isnan(prio), np.inf, prio), kind="stable")
    if schedule != "auto":
        raise ValueError(f"schedule must be 'auto' or None, got {schedule!r}")
    w3 = np.asarray(w0, dtype=np.float64)[..., 2]
    sgn = np.where(w3 >= 0, 1.0, -1.0)
    key2 = m[:, 1] * sgn
    key3 = np.sqrt(np.sum(m.astype(np.float64) ** 2, axis=1))
    return np.lexsort((-key3, -key2)).astype(np.int64)


def _tail_lanes(size: int) -> int:
    """The default lanes of a tail run (several horizons) whose queue bucket is ``size``.
    The tail's lanes differ in length by 20x (a 3200 s horizon against 200 s) and the
    batch takes at least as many lock-step iterations as its longest lane: fewer lanes per
    case (measured on the recovering cells of a 64^2 map; and on 10^4 Monte-Carlo cases to
    800 s: 4.8 s with 512 lanes, 5.3 s with 1024)."""
    return int(min(1024, max(64, (size // 2) // 16)))


def tail_program(n: int) -> tuple[int, int]:
    """(cases, lanes) of the compiled program that a one-device :func:`residual_batch` of
    ``n`` cases with several horizons runs on: a fixed-horizon batch of at most ``n``
    cases passed ``pad_to=cases, lanes=lanes`` runs on the same program (e.g. the design
    job's robust search and the Monte-Carlo after it share one compilation)."""
    return int(n), _tail_lanes(_bucket(int(n)))


#: Smallest queue bucket per device (:func:`_bucket`).
MIN_BUCKET = 1024


def _bucket(n: int) -> int:
    """Queue length per device for n cases: the least power of two above n, at least
    :data:`MIN_BUCKET`. Each bucket is one compilation of the lanes' loop (5-10 s on 2
    cores); padding costs only memory, as padded cases are never run. Strictly above n,
    so that the default lanes (from half the bucket) are those of the largest power of two
    <= n, as they were chosen for the measured zone maps."""
    return max(MIN_BUCKET, 1 << int(n).bit_length())


#: Records refined per call of :func:`_locate`: every batch goes in blocks of this size
#: (the last padded), so the refinement compiles once (3-4 s on 2 cores) for every
#: number of records; a padded record costs a few microseconds.
LOCATE_BLOCK = 8192


def _locate_program(Z, W, lo_t, hi_t, m1, m2, m3, kind, k, kw):
    """:func:`_locate` with its static options ``kw`` as an argument (flatspin_jax/programs.py,
    as :func:`_lanes_program`)."""
    return _locate(Z, W, lo_t, hi_t, m1, m2, m3, kind, k, **kw)


def _locate_host(Z, W, Lo, Hi, m, kind, k, order, double, device, prefetch=False):
    """Refine the records in blocks of :data:`LOCATE_BLOCK` (the last padded with copies
    of the last record). ``prefetch``: compile the block's program in the background
    instead (:func:`flatspin_jax.programs.prefetch`), return its thread (or None).

    ``kind``: the condition of each record (:func:`_locate`; a bool array: the crossing
    or a w1 minimum). ``k``: the shared coefficients (three scalars) or per-record ones,
    shape (n, 3)."""
    kind = np.asarray(kind).astype(np.int32)
    n = Z.shape[0]
    if n == 0:
        return np.zeros((0,), Hi.dtype)
    size = -(-n // LOCATE_BLOCK) * LOCATE_BLOCK
    pad = size - n

    def padded(x):
        return np.concatenate([x, np.repeat(x[-1:], pad, axis=0)]) if pad else x

    Z, W, Lo, Hi, m, kind = (padded(x) for x in (Z, W, Lo, Hi, m, kind))
    per_k = isinstance(k, np.ndarray)
    if per_k:
        k = padded(k)
    out = []
    for s in range(0, size, LOCATE_BLOCK):
        blk = slice(s, s + LOCATE_BLOCK)
        args = [jax.device_put(np.ascontiguousarray(x), device)
                for x in (Z[blk], W[blk], Lo[blk], Hi[blk], m[blk, 0], m[blk, 1], m[blk, 2],
                          kind[blk])]
        kb = (tuple(jax.device_put(np.ascontiguousarray(k[blk, i]), device)
                    for i in range(3)) if per_k else k)
        kw = dict(order=order, iters=12 if double else 8)
        if prefetch:
            return programs.prefetch("taylor_locate", _locate_program, *args, kb, kw,
                                     emitters="fusion")
        out.append(programs.call("taylor_locate", _locate_program, *args, kb, kw,
                                 emitters="fusion"))
    return np.concatenate([np.asarray(r) for r in out])[:n]


def _join(thread) -> None:
    """Wait for a prefetch thread (None: nothing started), so that no compilation of a
    batch outlives its call (a batch without an event record never reaches the program)."""
    if thread is not None:
        thread.join()


_SHARDED_CACHE: dict = {}


def _sharded(mesh, kw, per_w0=False, per_k=False, tail=False, per_inertia=False):
    key = (tuple(d.id for d in mesh.devices.flat), tuple(sorted(kw.items())), per_w0, per_k,
           tail, per_inertia)
    if key not in _SHARDED_CACHE:
        P = jax.sharding.PartitionSpec
        body = partial(_lanes_jit, **kw)
        spec_w0 = P("d") if per_w0 else P()
        spec_k = P("d") if per_k else P()
        spec_tp = None
        if tail:
            spec_tp = dict(A=P("d") if per_inertia else P(), sE=P("d") if per_inertia else P(),
                           **{name: P() for name in _TAIL_OPTIONS})
        f = jax.shard_map(body, mesh=mesh,
                          in_specs=(P("d"), P("d"), P("d"), spec_w0, spec_k, P(), spec_tp,
                                    P("d")),
                          out_specs=(P("d"), P("d")), check_vma=False)
        _SHARDED_CACHE[key] = jax.jit(f)
    return _SHARDED_CACHE[key]
