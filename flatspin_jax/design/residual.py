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
exponentially decaying step size (``_adam.py``). Convergence: every start moves less
than ``tol_deg`` in one step, or ``max_steps``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..physics.body import Spacecraft
from ..physics.torque import polar_torque
from ..recovery.classify import FAST_RECOVERY, motion_code
from ..recovery.events import recovery_metrics
from ._adam import projected_adam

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
        lo.append([a])
        hi.append([b])
        x0.append([min(max(s, a), b)])
    boxes = (jnp.asarray(lo, dtype=jnp.result_type(float)),
             jnp.asarray(hi, dtype=jnp.result_type(float)))

    def loss(a, _box):
        return recovery_metrics(craft, omega0, _torque(magnitude, a[0]),
                                t_end=t_end).dE_max_final

    run = projected_adam(loss, x0, lambda a, box: jnp.clip(a, box[0], box[1]), boxes,
                         learning_rate=learning_rate, decay=decay, max_steps=max_steps,
                         tol=tol_deg, progress=progress, label="-alpha", unit="deg")
    converged, n = run.converged, run.steps
    x = jnp.asarray(run.x[:, 0])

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


