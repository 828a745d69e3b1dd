"""Motion classes of a recovery (001 sec. 3, DESIGN.md).

* ``no_recovery`` - dE_sep stays > 0 over the horizon (periodic on the torque axes,
  divergent spin-up about z in the first quadrant, 001 Fig. 3);
* ``fast_recovery`` - the separatrix crossing comes before the second local minimum of
  w1, i.e. the transition happens within the first nutation revolution (on the T1 axis
  this is T1 > T1*, 001 sec. 3.2);
* ``slow_recovery`` - it comes later (001 Table 2: -alpha >= 65 deg at |T| = 16 N m).

The rule reproduces 001 Table 2: at |T| = 16 N m the second w1 minimum precedes the
crossing from -alpha = 65 deg on (39.43 s < 39.91 s) and never does up to 60 deg.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp
from jaxtyping import Array

if TYPE_CHECKING:  # the batch engine imports this module without diffrax
    from .events import RecoveryMetrics

__all__ = ["NO_RECOVERY", "FAST_RECOVERY", "SLOW_RECOVERY", "MOTION_NAMES", "motion_code",
           "motion_name"]

NO_RECOVERY, FAST_RECOVERY, SLOW_RECOVERY = 0, 1, 2
MOTION_NAMES = {NO_RECOVERY: "no_recovery", FAST_RECOVERY: "fast_recovery",
                SLOW_RECOVERY: "slow_recovery"}


def motion_code(metrics: RecoveryMetrics) -> Array:
    """Integer motion class (traceable, vmappable)."""
    slow = jnp.isfinite(metrics.t_second_min_w1) & (metrics.t_second_min_w1 < metrics.t_sep)
    return jnp.where(metrics.recovered, jnp.where(slow, SLOW_RECOVERY, FAST_RECOVERY),
                     NO_RECOVERY)


def motion_name(metrics: RecoveryMetrics) -> str:
    """Motion class name of one (unbatched, concrete) metrics record."""
    return MOTION_NAMES[int(motion_code(metrics))]
