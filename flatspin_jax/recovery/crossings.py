"""What counts as an event inside one integration step: the one definition both engines use.

An event is a sign change of a real condition g(t) = g(omega(t)) along the trajectory
(:mod:`flatspin_jax.recovery.events`); it is a property of the trajectory, not of the step
grid, so a sign change that starts and ends inside one step counts too. Both engines (the
diffrax solve with its dense interpolant, and the Taylor engine
:mod:`flatspin_jax.batch.taylor` with its step polynomial) know exactly, at each step end,
the value g and the rate g' = grad g . f(omega) (from the Euler field, 000 eq. 1). Per step
[t_a, t_b] of length h:

1. **Sign change at the ends** (:func:`crosses`): the step holds one root.
2. **A dip** (:func:`dip_screen`): g has the same sign s at both ends, moves toward zero at
   the left end (s g'_a < 0) and away from it at the right end (s g'_b > 0), so the step
   holds one interior extremum. The cubic Hermite interpolant of (g, g') at the ends
   (:func:`hermite_extremum`) estimates its value g_e. For g ~ an oscillation of
   frequency w the estimate is off by at most 7 % (h w = 1), 2 % (h w = 0.5) of the
   height of the lower step end above the extremum (measured over every position of the
   extremum in the step; ~(h w)^2/15), and h w <= 0.5 for the longest steps of either
   engine (below). A dip that reaches zero therefore has s g_e <= 0.07 min(s g_a, s g_b),
   so the screen ``s g_e <= 0.5 min(s g_a, s g_b)`` keeps every such dip (a factor > 7
   to spare) and drops the many harmless extrema of g far from zero.
3. **Refinement** on the true solution (dense interpolant or step polynomial): the
   extremum t_e is the root of g' and g(t_e) is evaluated there. If it has the other sign,
   the step holds two roots, one in [t_a, t_e] and one in [t_e, t_b]
   (:func:`first_root`); otherwise none.

Assumption (stated for both engines): at most one extremum of each condition per step,
so each step is at most two monotone pieces. Checked on the paper craft (A, B, C = 200,
300, 400 kg m^2, 5 rpm flat spin, |T| = 13.5 to 32.4 N m at the fast/slow borders and
elsewhere, 200 s): every Dopri8 step (rtol 1e-10) holds at most one extremum of w1' and of
dE_sep (tests/test_border.py, 64 samples per step); the Taylor steps (tol 1e-13, up to
h = 2.1 s, h w <= 0.5 for the nutation frequency w) too, up to the crossing, where a lane
stops. After the recovery w1' ~ m1 plus a small ripple, and one long Taylor step can hold
a min/max pair of that ripple far from zero (measured: 32.4 N m, -alpha = 82.8 deg,
t = 89.7 s, w1' within 0.0202 +- 3e-5 rad/s^2), which no event can come from.

Pure ``jax.numpy``, no diffrax: the Taylor engine imports it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["crosses", "dip_screen", "hermite_extremum", "first_root", "bisect_sign",
           "DIP_SCREEN_FACTOR"]

#: A dip is refined when its Hermite estimate reaches below this fraction of the smaller
#: end value (module docstring, item 2).
DIP_SCREEN_FACTOR = 0.5


def array_namespace(*xs):
    """``numpy`` when no argument is a JAX array (or tracer), else ``jax.numpy``: the
    host-side callers (the batch engine's post-processing) then run in numpy, without one
    compiled program per array shape."""
    return jnp if any(isinstance(x, jax.Array) for x in xs) else np


def crosses(g_a, g_b, direction: str):
    """True where g goes from g_a to g_b through zero with the given ``direction``
    ('down' = + to -, 'up' = - to +, 'either'). A zero at the right end counts, a zero at
    the left end does not (it belongs to the previous piece)."""
    down = (g_a > 0) & (g_b <= 0)
    up = (g_a < 0) & (g_b >= 0)
    if direction == "down":
        return down
    if direction == "up":
        return up
    if direction == "either":
        return down | up
    raise ValueError(f"direction must be 'up', 'down' or 'either', got {direction!r}")


def _divide(x):
    return 1.0 / jnp.where(x != 0, x, 1.0)


def hermite_extremum(h, g_a, g_b, d_a, d_b, recip=None, sqrt=None):
    """Interior extremum of the cubic Hermite interpolant of (g, g') on [0, h].

    ``g_a, g_b`` values and ``d_a, d_b`` rates (per unit time) at the step ends, with
    d_a, d_b of opposite signs (one extremum inside). Returns (tau_e, g_e): its offset
    from the left end, in [0, h], and its value. ``recip(x)`` = 1/x and ``sqrt`` default
    to jnp's; the Taylor engine passes multiplication-only ones, which keep its step one
    fused loop."""
    recip = _divide if recip is None else recip
    sqrt = jnp.sqrt if sqrt is None else sqrt
    ha, hb = h * d_a, h * d_b
    # p'(s) h = a s^2 + b s + c on s in [0, 1], with p'(0) h = ha and p'(1) h = hb of
    # opposite signs: exactly one root in [0, 1]; the cancellation-free quadratic formula
    # gives both roots, the one in [0, 1] is taken.
    dg = g_a - g_b
    a = 6.0 * dg + 3.0 * (ha + hb)
    b = -6.0 * dg - 4.0 * ha - 2.0 * hb
    c = ha
    sq = sqrt(jnp.maximum(b * b - 4.0 * a * c, 0.0))
    q = -0.5 * (b + jnp.where(b >= 0, sq, -sq))
    r2 = c * recip(q)
    r1 = q * recip(a)
    lin = ha * recip(ha - hb)  # a = 0: p' linear in s
    ok2 = (q != 0) & (r2 >= 0) & (r2 <= 1)
    ok1 = (a != 0) & (r1 >= 0) & (r1 <= 1)
    s = jnp.clip(jnp.where(ok2, r2, jnp.where(ok1, r1, lin)), 0.0, 1.0)
    h00 = (1.0 + 2.0 * s) * (1.0 - s) ** 2
    h10 = s * (1.0 - s) ** 2
    h01 = s * s * (3.0 - 2.0 * s)
    h11 = s * s * (s - 1.0)
    g_e = h00 * g_a + h10 * ha + h01 * g_b + h11 * hb
    return s * h, g_e


def dip_screen(h, g_a, g_b, d_a, d_b, recip=None, sqrt=None):
    """True where the step may hold two roots inside (module docstring, item 2): same
    nonzero sign s at both ends, moving toward zero at the left end and away at the right,
    and a Hermite extremum estimate within ``DIP_SCREEN_FACTOR`` of zero (``recip``,
    ``sqrt``: as in :func:`hermite_extremum`)."""
    s = jnp.sign(g_a)
    interior = (s != 0) & (s * g_b > 0) & (s * d_a < 0) & (s * d_b > 0)
    _, g_e = hermite_extremum(h, g_a, g_b, jnp.where(interior, d_a, -s),
                              jnp.where(interior, d_b, s), recip, sqrt)
    near = s * g_e <= DIP_SCREEN_FACTOR * jnp.minimum(s * g_a, s * g_b)
    return interior & near


def first_root(g_a, g_m, g_b, split, direction: str):
    """The first root of the given ``direction`` in a step made of the monotone pieces
    [t_a, t_m] and [t_m, t_b] (``split``; t_m the refined extremum, g_m = g(t_m)) or of
    the single piece [t_a, t_b] (not ``split``; g_m ignored).

    Returns (found, in_first): found where a piece holds such a root; in_first where it
    is the first piece (bracket [t_a, t_m]), otherwise the bracket is [t_m, t_b] (split)
    or [t_a, t_b] (not split)."""
    one = crosses(g_a, g_m, direction)
    two = crosses(g_m, g_b, direction)
    whole = crosses(g_a, g_b, direction)
    found = array_namespace(g_a, g_m, g_b, split).where(split, one | two, whole)
    in_first = split & one
    return found, in_first


#: Halvings of a step interval: below double-precision spacing of the times.
BISECTION_ITERS = 52


def bisect_sign(fun, lo, hi, f_lo, iters: int = BISECTION_ITERS):
    """Midpoint of [lo, hi] shrunk around a sign change of ``fun`` by ``iters`` halvings
    (``f_lo = fun(lo)``). For locating only: the result's gradient is stopped."""

    def body(_, bracket):
        a, b, fa = bracket
        m = 0.5 * (a + b)
        fm = fun(m)
        same = jnp.sign(fm) == jnp.sign(fa)
        return jnp.where(same, m, a), jnp.where(same, b, m), jnp.where(same, fm, fa)

    a, b, _ = jax.lax.fori_loop(0, iters, body, (lo, hi, f_lo))
    return jax.lax.stop_gradient(0.5 * (a + b))
