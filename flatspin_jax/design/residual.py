"""Design searches with optax: the torque direction that recovers fast with the least
residual dE_max(inf).

The residual search: at a given |T| [N m] in the equatorial plane, the angle
alpha of T = |T| (cos alpha, sin alpha, 0) (001 Table 2 convention, alpha < 0 toward -y)
minimising dE_max(inf) subject to a *fast* recovery (classify.py).

Method. The fast-recovery set in alpha is found first by classifying a grid of directions
(one vmapped batch); it is a union of intervals and every start is projected onto the
interval it lies in, so the constraint is enforced by projection and the search never
leaves the fast zone (where, at 16 N m, the slow zone beyond -alpha ~ 62 deg has lower but
useless residuals, 001 Table 2 row 70). Then projected Adam on -alpha [deg], multi-start
batched with vmap, the whole step (loss, forward-mode gradient, update, projection)
jitted, with an exponentially decaying step size (``adam.py``). Convergence: every start
moves less than ``tol_deg`` in one step, or ``max_steps``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..physics.body import Spacecraft
from ..physics.torque import polar_torque
from ..recovery.evaluate import as_inertia, evaluate
from ..recovery.events import recovery_metrics
from .adam import FORWARD, AdamOptions, clip_to_box, forward_grad, projected_adam

__all__ = ["ResidualResult", "fast_intervals", "residual_search", "polar_loss", "polar_data",
           "polar_torques", "runs"]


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


def check_magnitude(magnitude) -> None:
    """Validate a torque magnitude |T| [N m]: a positive finite number."""
    if not (isinstance(magnitude, (int, float)) and math.isfinite(magnitude) and magnitude > 0):
        raise ValueError(f"torque magnitude must be a positive number [N m], got {magnitude!r}")


def check_alpha_grid(alpha_range_deg, n_alpha) -> tuple[float, float]:
    """Validate the grid of directions alpha [deg] of a polar search: an increasing finite
    pair (lo, hi), returned as floats, and ``n_alpha`` >= 3 points."""
    lo_a, hi_a = (float(v) for v in alpha_range_deg)
    if not (math.isfinite(lo_a) and math.isfinite(hi_a) and lo_a < hi_a):
        raise ValueError(f"alpha_range_deg must be an increasing pair, got {alpha_range_deg!r}")
    if not (isinstance(n_alpha, int) and n_alpha >= 3):
        raise ValueError(f"n_alpha must be an integer >= 3, got {n_alpha!r}")
    return lo_a, hi_a


def check_state(omega0) -> jax.Array:
    """``omega0`` [rad/s] as a (3,) array of the default float type; ValueError on
    another shape."""
    w0 = jnp.asarray(omega0, dtype=jnp.result_type(float))
    if w0.shape != (3,):
        raise ValueError(f"omega0 needs 3 components [rad/s], got shape {w0.shape}")
    return w0


def polar_torques(magnitude, alpha_deg) -> np.ndarray:
    """T = |T| (cos alpha, sin alpha, 0) [N m] for broadcast ``magnitude`` [N m] and
    ``alpha_deg`` [deg] (001 Table 2 convention), numpy (..., 3)."""
    m, a = np.broadcast_arrays(np.asarray(magnitude, float), np.radians(alpha_deg))
    return np.stack([m * np.cos(a), m * np.sin(a), np.zeros_like(m)], axis=-1)


@forward_grad
def polar_loss(x, lane, data):
    """Objective of one equatorial-direction lane: x = (alpha,) [deg] of T = |T| (cos
    alpha, sin alpha, 0); ``lane`` = {"magnitude" [N m], "objective" (0: dE_max(inf)
    [N m], 1: t_sep [s]), "lo", "hi" (its box, deg)}; ``data`` = {"inertia" (3,)
    [kg m^2], "omega0" (3,) [rad/s], "t_end" [s]}. Module level with its data as
    arguments, so every direction search (residual, Pareto) shares one compiled Adam
    step; forward-mode gradient (:func:`~.adam.forward_grad`)."""
    i = data["inertia"]
    r = recovery_metrics(Spacecraft(i[0], i[1], i[2]), data["omega0"],
                         polar_torque(lane["magnitude"], jnp.deg2rad(x[0])),
                         t_end=data["t_end"], options=FORWARD)
    return jnp.where(lane["objective"] == 0, r.dE_max_final, r.t_sep)


def polar_data(craft, omega0, t_end) -> dict:
    """The shared ``data`` of :func:`polar_loss`."""
    f = jnp.result_type(float)
    return {"inertia": jnp.asarray(as_inertia(craft), f), "omega0": jnp.asarray(omega0, f),
            "t_end": jnp.asarray(t_end, f)}


def runs(mask) -> list[tuple[int, int]]:
    """Index pairs (first, last) of the runs of True in a 1-D boolean array."""
    out, start = [], None
    for i, v in enumerate(mask):
        if v and start is None:
            start = i
        if start is not None and (not v or i == len(mask) - 1):
            out.append((start, i if v else i - 1))
            start = None
    return out


def fast_intervals(craft, omega0, magnitude, *, lo_deg=0.0, hi_deg=90.0, n=91, t_end=200.0,
                   evaluation=None):
    """Intervals of -alpha [deg] in [lo, hi] whose grid points all recover fast
    (classify.py), at |T| = ``magnitude`` [N m]. Interval ends are grid points (resolution
    (hi - lo)/(n - 1)). ``evaluation``: a precomputed :func:`evaluate` of the grid."""
    grid = np.linspace(lo_deg, hi_deg, n)
    ev = evaluation if evaluation is not None else evaluate(
        craft, omega0, polar_torques(magnitude, -grid), t_end=t_end)
    return [(float(grid[a]), float(grid[b])) for a, b in runs(ev.fast)]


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
    check_magnitude(magnitude)
    intervals = fast_intervals(craft, omega0, magnitude, n=46, t_end=t_end)
    if not intervals:
        raise ValueError(f"no fast-recovery direction at |T| = {magnitude} N m")

    # Each start goes to the fast interval nearest to it; the interval is its box. The
    # search runs on the signed alpha = -(-alpha) (Adam is equivariant under the sign
    # flip, so the iterates are those of a search on -alpha, mirrored).
    lo, hi, x0 = [], [], []
    for s in starts_deg:
        a, b = min(intervals, key=lambda ab: 0.0 if ab[0] <= s <= ab[1] else
                   min(abs(s - ab[0]), abs(s - ab[1])))
        lo.append([-b])
        hi.append([-a])
        x0.append([-min(max(s, a), b)])
    f = jnp.result_type(float)
    k = len(x0)
    lanes = {"magnitude": jnp.full((k,), float(magnitude), f), "objective": jnp.zeros((k,), f),
             "lo": jnp.asarray(lo, f), "hi": jnp.asarray(hi, f)}
    run = projected_adam(polar_loss, x0, clip_to_box, lanes, polar_data(craft, omega0, t_end),
                         options=AdamOptions(learning_rate=learning_rate, decay=decay,
                                             max_steps=max_steps, tol=tol_deg),
                         progress=progress, label="alpha", unit="deg")
    x = -run.x[:, 0]  # -alpha [deg]

    final = evaluate(craft, omega0, polar_torques(magnitude, -x), t_end=t_end)
    dE = np.where(final.fast, final.dE_max_final, np.inf)
    best = int(np.argmin(dE))
    return ResidualResult(
        alpha_deg=-float(x[best]),
        torque=tuple(float(t) for t in final.torque[best]),
        dE_max_final=float(dE[best]),
        t_sep=float(final.t_sep[best]),
        motion="fast_recovery" if final.fast[best] else "other",
        converged=run.converged,
        steps=run.steps,
        starts_deg=[float(s) for s in starts_deg],
        finals_deg=[float(v) for v in x],
        finals_dE=[float(v) for v in final.dE_max_final],
        fast_intervals_deg=intervals,
    )
