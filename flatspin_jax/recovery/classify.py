"""Motion classes of a recovery (001 sec. 3; the rule below is this package's reading of it).

* ``no_recovery`` - dE_sep stays > 0 over the horizon (periodic on the torque axes,
  divergent spin-up about z in the first quadrant, 001 Fig. 3);
* ``fast_recovery`` - the separatrix crossing comes before the second local minimum of
  w1, i.e. the transition happens within the first nutation revolution (on the T1 axis
  this is T1 > T1*, 001 sec. 3.2);
* ``slow_recovery`` - it comes later (001 Table 2: -alpha >= 65 deg at |T| = 16 N m).

Callers never re-implement it: :func:`motion_code` (a metrics record), :func:`motion_code_of`
(its three inputs as arrays, used by the Taylor engine too), :func:`is_fast`,
:func:`is_slow`, :func:`is_recovered`. The events it reads count also inside a solver
step (:mod:`.crossings`); ``recovery_margins``' ``fast_margin`` is > 0 exactly where it
says fast.

The rule reproduces 001 Table 2: at |T| = 16 N m the second w1 minimum precedes the
crossing from -alpha = 65 deg on (39.43 s < 39.91 s) and never does up to 60 deg.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from jaxtyping import Array

from .crossings import array_namespace

if TYPE_CHECKING:  # the batch engine imports this module without diffrax
    from .events import RecoveryMetrics

__all__ = ["NO_RECOVERY", "FAST_RECOVERY", "SLOW_RECOVERY", "UNFINISHED", "MOTION_NAMES",
           "motion_code", "motion_code_of", "motion_name", "is_fast", "is_slow", "is_recovered"]

NO_RECOVERY, FAST_RECOVERY, SLOW_RECOVERY = 0, 1, 2
#: Not a class: the code of a result whose solve did not finish (a step or iteration
#: budget ran out, the solver failed, or the input was invalid: ``ok`` False), so the class
#: is unknown. :func:`motion_code_of` returns it wherever ``ok`` is False, in both engines.
UNFINISHED = -1
MOTION_NAMES = {NO_RECOVERY: "no_recovery", FAST_RECOVERY: "fast_recovery",
                SLOW_RECOVERY: "slow_recovery", UNFINISHED: "unfinished"}


def motion_code_of(recovered, t_sep, t_second_min_w1, ok=True) -> Array:
    """The rule on its inputs (arrays of any shape, jax or numpy): ``recovered`` (a
    separatrix crossing within the horizon), ``t_sep`` [s], ``t_second_min_w1`` [s] (NaN:
    no second w1 minimum) and ``ok`` (the solve finished; else :data:`UNFINISHED`). Both
    engines call this, so the rule is written once (in numpy for numpy inputs)."""
    xp = array_namespace(recovered, t_sep, t_second_min_w1, ok)
    t2 = xp.asarray(t_second_min_w1)
    slow = xp.isfinite(t2) & (t2 < xp.asarray(t_sep))
    code = xp.where(xp.asarray(recovered), xp.where(slow, SLOW_RECOVERY, FAST_RECOVERY),
                    NO_RECOVERY)
    return xp.where(xp.asarray(ok), code, UNFINISHED).astype(xp.int32)


def motion_code(metrics: RecoveryMetrics) -> Array:
    """Integer motion class (traceable, vmappable) of a metrics record."""
    return motion_code_of(metrics.recovered, metrics.t_sep, metrics.t_second_min_w1,
                          metrics.ok)


def is_fast(metrics: RecoveryMetrics) -> Array:
    """True for a fast recovery (traceable, vmappable)."""
    return motion_code(metrics) == FAST_RECOVERY


def is_slow(metrics: RecoveryMetrics) -> Array:
    """True for a slow recovery (traceable, vmappable)."""
    return motion_code(metrics) == SLOW_RECOVERY


def is_recovered(metrics: RecoveryMetrics) -> Array:
    """True for any recovery, fast or slow (traceable, vmappable)."""
    code = motion_code(metrics)
    return (code == FAST_RECOVERY) | (code == SLOW_RECOVERY)


def motion_name(metrics: RecoveryMetrics) -> str:
    """Motion class name of one (unbatched, concrete) metrics record."""
    return MOTION_NAMES[int(motion_code(metrics))]
