"""The equatorial direction searches: the direction alpha of T = |T| (cos alpha, sin alpha,
0) [N m] (001 Table 2 convention, alpha < 0 toward -y) that minimises dE_max(inf) [N m] or
t_sep [s] at a given |T|, subject to a *fast* recovery (classify.py).

:func:`polar_optima` is the one search over alpha; :func:`residual_search` (least
dE_max(inf) at one |T|) and :func:`~.pareto.pareto_front` (both objectives at many |T|)
are its two callers. Method:

1. *Fast set.* One batch of the Taylor engine (:func:`polar_metrics`) classifies an
   ``n_alpha`` grid of directions at every magnitude; the fast set of each magnitude is a
   union of grid intervals, whose ends are then refined by bisection on the classification
   between the last fast and the first non-fast grid point (all ends of all magnitudes in
   one engine batch per bisection step) to ``boundary_tol_deg`` (:func:`fast_boxes`). The
   constraint is enforced by projection onto these intervals, so the search never leaves
   the fast zone (where, at 16 N m, the slow zone beyond -alpha ~ 62 deg has lower but
   useless residuals, 001 Table 2 row 70).
2. *Starts.* In every fast interval, the grid's local minima of the objective (at most
   ``max_starts`` per magnitude and objective, best first): dE_max(inf) is multimodal in
   alpha (its Fresnel-like oscillation, 001 sec. 5: at 24 N m local minima near -69 and
   -76 deg), each refined on two local engine grids (+-1 grid spacing at a tenth of it,
   then +-a tenth at a hundredth, clipped to its interval; all lanes in one batch per
   level, :func:`refine_lanes`), so that a start lies within ~0.01 deg of its local
   optimum.
3. *Search.* All starts are the lanes of ONE batched projected-Adam run (``adam.py``) on
   :func:`polar_loss` (the diffrax metrics, forward-mode gradient), so every direction
   search shares one compilation of the step: lane data are the lane's |T|, its interval
   (the box) and its objective; projection is clipping onto the box.
4. *Pick.* Per magnitude and objective the best fast point among the final points, the
   refined starts and the grid points (so the answer is never worse than the grid).

Convergence: the run has converged when every lane moves less than ``tol_deg`` in one step
within ``max_steps``; lanes at a box end (optimum on the fast boundary) converge by the
projection. From the refined starts Adam needs only a small first step: 0.02 deg
decaying by 0.85 a step moves a lane up to 0.13 deg (ten times the starts' distance to
their optimum) and falls below ``tol_deg`` within 9 steps (measured on the paper craft's
default Pareto front, max_starts=1: 5 steps and 4.7 s warm, against 27 steps and 19 s from
the grid points with a first step of 0.5 deg; the front's dE_max(inf) the same to 1e-4 N m
or lower, the grid-started run having stopped up to 0.03 deg short). The accuracy of an
interval end is 2 ``boundary_tol_deg`` (0.02 deg).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..batch.grid import grid_evaluation
from ..physics.body import Spacecraft
from ..physics.torque import polar_torque
from ..programs import device_array
from ..recovery.classify import FAST_RECOVERY, MOTION_NAMES
from ..recovery.evaluate import as_inertia
from ..recovery.events import recovery_metrics
from .adam import (
    FORWARD,
    AdamOptions,
    clip_to_box,
    forward_grad,
    prefetch_step,
    projected_adam,
)

__all__ = ["ResidualResult", "PolarOptima", "fast_intervals", "residual_search", "polar_optima",
           "polar_loss", "polar_data", "polar_torques", "polar_metrics", "fast_boxes",
           "refine_ends", "local_minima_starts", "refine_lanes", "runs"]


class ResidualResult(NamedTuple):
    """Outcome of :func:`residual_search` (angles in deg, torque in N m, dE in N m, t in s).

    ``alpha_deg`` (signed, < 0 toward -y), ``torque``, ``dE_max_final``, ``t_sep`` and
    ``motion`` of the best fast direction (the Taylor engine's numbers at ``t_end``);
    ``converged`` and ``steps`` of the Adam run; per lane (-alpha [deg], 001 Table 2's
    column) the refined ``starts_deg``, the ``finals_deg`` and their ``finals_dE``;
    ``fast_intervals_deg`` the fast intervals of -alpha, ends bisected."""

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
    w0 = device_array(omega0, jnp.result_type(float))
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
    return {"inertia": device_array(as_inertia(craft), f), "omega0": device_array(omega0, f),
            "t_end": device_array(t_end, f)}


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
    (classify.py), at |T| = ``magnitude`` [N m]: the grid classified by the Taylor engine
    at ``t_end`` (:func:`polar_metrics`, as every search over alpha), interval ends at
    grid points (resolution (hi - lo)/(n - 1); :func:`polar_optima` bisects them
    further). ``evaluation``: a precomputed evaluation of the grid (anything with a
    boolean ``fast``, e.g. :func:`~flatspin_jax.recovery.evaluate.evaluate`'s)."""
    grid = np.linspace(lo_deg, hi_deg, n)
    if evaluation is not None:
        fast = np.asarray(evaluation.fast)
    else:
        fast = polar_metrics(as_inertia(craft), np.asarray(omega0, float), magnitude, -grid,
                             t_end=t_end, classes_only=True)[2] == FAST_RECOVERY
    return [(float(grid[a]), float(grid[b])) for a, b in runs(fast)]


def polar_metrics(inertia, omega0, magnitude, alpha_deg, *, t_end=200.0, classes_only=False):
    """dE_max(inf) [N m], t_sep [s] and motion code of a batch of recoveries.

    Each argument broadcasts to a common batch: ``inertia`` (..., 3) [kg m^2] (A, B, C),
    ``omega0`` (..., 3) [rad/s], ``magnitude`` [N m] and ``alpha_deg`` [deg] of the
    equatorial torque T = |T| (cos alpha, sin alpha, 0). Returns numpy arrays of the batch
    shape (NaN where there is no crossing), from the Taylor engine at the fixed horizon
    ``t_end`` [s] (:func:`~flatspin_jax.batch.grid.grid_evaluation`: the evaluator's
    numbers, ~10x faster; the Adam loss stays on the differentiable diffrax solve).
    ``classes_only``: the motion codes (and t_sep) alone, the lanes stopped at their
    crossings (grid_evaluation): dE_max(inf) NaN.
    """
    ev = grid_evaluation(inertia, omega0, polar_torques(magnitude, alpha_deg), t_end=t_end,
                         classes_only=classes_only)
    return ev.dE_max_final, ev.t_sep, ev.code


def refine_ends(is_fast, inside, outside, tol):
    """Bisection of interval ends: ``inside`` (k,) fast points, ``outside`` (k,) non-fast
    neighbours; ``is_fast(points) -> bool (k,)`` classifies a batch. Returns fast ends
    1-2 ``tol`` inside the boundary (all k ends advance together, one batch per
    step)."""
    a0, b = np.asarray(inside, float), np.asarray(outside, float)
    a = a0
    if a.size == 0:
        return a
    while np.max(np.abs(b - a)) > tol:
        m = 0.5 * (a + b)
        f = np.asarray(is_fast(m), bool)
        a, b = np.where(f, m, a), np.where(f, b, m)
    # Back off one tol inward: the end then has a margin clearly > 0.
    return np.where(np.abs(a - a0) > tol, a - np.sign(b - a) * tol, a0)


def fast_boxes(grid, fast, is_fast, tol):
    """Fast intervals of each row of ``fast`` (rows, n) over ``grid`` (n,), their ends
    refined by :func:`refine_ends` with ``is_fast(rows, points)``.

    Returns, per row, a list of (lo, hi, i0, i1): the refined interval [lo, hi] and the
    grid indices of its first and last fast point."""
    rows, ins, outs, where = [], [], [], []
    for r in range(fast.shape[0]):
        rows.append([])
        for i0, i1 in runs(fast[r]):
            rows[r].append([grid[i0], grid[i1], i0, i1])
            # An end inside the grid has a non-fast neighbour to bisect toward.
            for side, i, j in ((0, i0, i0 - 1), (1, i1, i1 + 1)):
                if 0 <= j < len(grid):
                    ins.append(grid[i])
                    outs.append(grid[j])
                    where.append((r, len(rows[r]) - 1, side))
    if ins:
        which = np.array([w[0] for w in where])
        ends = refine_ends(lambda pts: is_fast(which, pts), ins, outs, tol)
        for (r, j, side), e in zip(where, ends, strict=True):
            rows[r][j][side] = float(e)
    return [[(float(lo), float(hi), i0, i1) for lo, hi, i0, i1 in row] for row in rows]


def local_minima_starts(values, boxes, max_starts):
    """Grid indices of the local minima of ``values`` (n,) inside each box (i0..i1),
    best first, at most ``max_starts``, with the index of the box of each."""
    cand = []
    for k, (_, _, i0, i1) in enumerate(boxes):
        seg = values[i0:i1 + 1]
        for j in range(len(seg)):
            left = seg[j - 1] if j > 0 else np.inf
            right = seg[j + 1] if j < len(seg) - 1 else np.inf
            if np.isfinite(seg[j]) and seg[j] <= left and seg[j] <= right:
                cand.append((float(seg[j]), i0 + j, k))
    cand.sort()
    return [(i, k) for _, i, k in cand[:max_starts]]


def refine_lanes(metrics, magnitude, x0, lo, hi, objective, half_width, *, k: int = 21,
                  levels: int = 2):
    """Local engine grids around the lanes' starts: each level k directions over
    +-``half_width`` [deg] about each start, clipped to its box [lo, hi], all lanes in one
    batch of ``metrics(magnitude, alpha) -> (dE, t_sep, code)``; a start moves to its best
    fast value of its ``objective`` (0: dE_max(inf), 1: t_sep) and the next level spans
    one spacing of this one. Returns (x (n,), value (n,) inf where nothing fast was found
    and the start is unchanged, dE, t_sep, code at x)."""
    x = np.asarray(x0, float).copy()
    mag, lo, hi = (np.asarray(v, float) for v in (magnitude, lo, hi))
    obj = np.asarray(objective)
    n = len(x)
    best = np.full(n, np.inf)
    at = [np.full(n, np.nan), np.full(n, np.nan), np.full(n, -1)]
    rows = np.arange(n)
    h = float(half_width)
    for _ in range(levels):
        off = h * np.linspace(-1.0, 1.0, k)
        off[k // 2] = 0.0  # the start itself
        cand = np.clip(x[:, None] + off[None, :], lo[:, None], hi[:, None])
        dE, t, code = metrics(mag[:, None], cand)
        v = np.where(obj[:, None] == 0, dE, t)
        v = np.where((code == FAST_RECOVERY) & np.isfinite(v), v, np.inf)
        j = np.argmin(v, axis=1)
        vj = v[rows, j]
        better = vj < best
        x = np.where(better, cand[rows, j], x)
        best = np.where(better, vj, best)
        for q, arr in enumerate((dE, t, code)):
            at[q] = np.where(better, arr[rows, j], at[q])
        h = 2 * h / (k - 1)
    return x, best, *at


class PolarOptima(NamedTuple):
    """Outcome of :func:`polar_optima` (angles alpha in deg, dE in N m, t in s).

    * ``grid_alpha_deg`` (n,), ``grid_dE``, ``grid_t_sep``, ``grid_code`` (m, n): the
      classification grid, per magnitude;
    * ``boxes``: per magnitude its fast intervals [(lo, hi, i0, i1)], refined ends and the
      grid indices of the first and last fast point (empty: no fast grid direction);
    * ``best``: {(objective, k): (value, alpha, dE_max(inf), t_sep, motion code)}, per
      objective (0: dE_max(inf), 1: t_sep) and magnitude index k, the best fast point
      (value inf, the rest NaN and code -1 where none is fast);
    * per Adam lane: ``lane_objective``, ``lane_magnitude`` (index k), ``starts_deg`` (the
      refined starts), ``finals_deg``, ``finals_dE`` and ``finals_code`` (the engine's
      numbers at the final points);
    * ``converged``, ``steps``: of the Adam run (True, 0 without a lane).
    """

    grid_alpha_deg: np.ndarray
    grid_dE: np.ndarray
    grid_t_sep: np.ndarray
    grid_code: np.ndarray
    boxes: list
    best: dict
    lane_objective: list
    lane_magnitude: list
    starts_deg: np.ndarray
    finals_deg: np.ndarray
    finals_dE: np.ndarray
    finals_code: np.ndarray
    converged: bool
    steps: int


def polar_optima(craft, omega0, magnitudes, *, objectives=(0, 1), n_alpha: int = 46,
                 alpha_range_deg=(-90.0, 0.0), max_starts: int = 3,
                 learning_rate: float = 0.02, decay: float = 0.85, max_steps: int = 60,
                 tol_deg: float = 5e-3, boundary_tol_deg: float = 0.01, t_end: float = 200.0,
                 pad_lanes: int | None = None, progress: bool = False) -> PolarOptima:
    """The best fast direction alpha [deg] of each objective (0: dE_max(inf) [N m], 1:
    t_sep [s]) at each of ``magnitudes`` (m,) [N m] from ``omega0`` [rad/s] (validated
    by the callers), by the method of the module docstring. ``craft``: a
    :class:`Spacecraft` or inertias (3,) [kg m^2]. ``pad_lanes``: run at least this many
    Adam lanes (copies of the first), so that searches whose number of local minima
    differs share one compiled step."""
    inertia = np.asarray(as_inertia(craft), float)
    w0n = np.asarray(omega0, float)
    mags = np.asarray(magnitudes, float)
    grid = np.linspace(*alpha_range_deg, n_alpha)
    m = len(mags)

    f = np.dtype(jnp.result_type(float))  # numpy arrays of jax's float: no conversion program
    options = AdamOptions(learning_rate=learning_rate, decay=decay, max_steps=max_steps,
                          tol=tol_deg)
    data = polar_data(inertia, w0n, t_end)

    def metrics(mag, alpha, classes_only=False):
        return polar_metrics(inertia, w0n, mag, alpha, t_end=t_end, classes_only=classes_only)

    if pad_lanes:
        # The number of lanes is known: the Adam step compiles in the background while
        # the engine's grids below run, where a command keeps its programs (measured on
        # a 2-core machine, flatspin optimize --magnitude 16 from an empty cache: 18 ->
        # 15 s together with the engine's own prefetch, batch/taylor.py).
        k = int(pad_lanes)
        mid = np.full((k, 1), 0.5 * (grid[0] + grid[-1]), f)
        prefetch_step(polar_loss, mid, clip_to_box,
                      {"magnitude": np.full(k, mags[0], f), "lo": np.full((k, 1), grid[0], f),
                       "hi": np.full((k, 1), grid[-1], f), "objective": np.zeros(k, f)},
                      data, options=options)

    # 1. classification grid, all magnitudes at once; fast intervals with refined ends.
    g_dE, g_t, g_code = metrics(mags[:, None], grid[None, :])
    fast = g_code == FAST_RECOVERY
    # The bisection of the interval ends needs the classes alone (classes_only).
    boxes = fast_boxes(grid, fast,
                       lambda rows, pts: metrics(mags[rows], pts, True)[2] == FAST_RECOVERY,
                       boundary_tol_deg)

    # 2. starts: grid local minima of each objective inside each fast interval. Lane data:
    # its |T|, its box and which objective it minimises.
    lane_k, lane_lo, lane_hi, lane_obj, x0 = [], [], [], [], []
    best = {}
    for o in objectives:
        grid_vals = (g_dE, g_t)[o]
        for k in range(m):
            vals = np.where(fast[k], grid_vals[k], np.inf)
            i = int(np.argmin(vals))
            best[o, k] = ((vals[i], grid[i], g_dE[k, i], g_t[k, i], g_code[k, i])
                          if np.isfinite(vals[i]) else (np.inf, np.nan, np.nan, np.nan, -1))
            for i, j in local_minima_starts(vals, boxes[k], max_starts):
                lane_k.append(k)
                lane_lo.append(boxes[k][j][0])
                lane_hi.append(boxes[k][j][1])
                lane_obj.append(o)
                x0.append(grid[i])
    n = len(x0)
    if n == 0:
        empty = np.zeros(0)
        return PolarOptima(grid, g_dE, g_t, g_code, boxes, best, [], [], empty, empty, empty,
                           np.zeros(0, int), True, 0)
    # Starts refined on local engine grids (+-1 grid spacing at 1/10 of it, then +-1/10
    # at 1/100): within ~0.01 deg of their optimum, so Adam starts with a small step
    # (``learning_rate``) and converges in a few steps.
    lane_mag = mags[lane_k]
    xr, vr, dr, tr, cr = refine_lanes(metrics, lane_mag, x0, lane_lo, lane_hi, lane_obj,
                                      grid[1] - grid[0])
    for lane, (o, k) in enumerate(zip(lane_obj, lane_k, strict=True)):
        if vr[lane] < best[o, k][0]:
            best[o, k] = (vr[lane], xr[lane], dr[lane], tr[lane], cr[lane])
    pad = max(0, (pad_lanes or 0) - n)

    def lanes_of(v, column=False):  # numpy (n + pad,) or (n + pad, 1); jax converts
        v = np.asarray(v, f)
        v = np.concatenate([v, np.full(pad, v[0], f)])
        return v[:, None] if column else v

    lanes = {"magnitude": lanes_of(lane_mag), "lo": lanes_of(lane_lo, True),
             "hi": lanes_of(lane_hi, True), "objective": lanes_of(lane_obj)}
    if progress:
        print(f"  {n} lanes ({lane_obj.count(0)} dE_max(inf), {lane_obj.count(1)} t_sep) over "
              f"{len(set(lane_k))} magnitudes", flush=True)
    # 3. one batched projected-Adam run over all lanes of every objective (Adam scales
    # each lane's step by its own gradient statistics, so the objectives' units do not mix).
    run = projected_adam(polar_loss, lanes_of(xr, True), clip_to_box, lanes, data,
                         options=options, progress=progress, label="alpha", unit="deg")
    xf = run.x[:n, 0]
    f_dE, f_t, f_code = metrics(lane_mag, xf)
    # 4. per magnitude and objective, the best fast point among finals, starts and grid.
    for lane, (o, k) in enumerate(zip(lane_obj, lane_k, strict=True)):
        v = (f_dE, f_t)[o][lane]
        if f_code[lane] == FAST_RECOVERY and np.isfinite(v) and v < best[o, k][0]:
            best[o, k] = (v, xf[lane], f_dE[lane], f_t[lane], f_code[lane])
    return PolarOptima(grid, g_dE, g_t, g_code, boxes, best, lane_obj, lane_k, xr, xf, f_dE,
                       f_code, run.converged, run.steps)


def residual_search(
    craft: Spacecraft,
    omega0,
    magnitude: float,
    *,
    n_alpha: int = 46,
    max_starts: int = 3,
    learning_rate: float = 0.02,
    decay: float = 0.85,
    max_steps: int = 60,
    tol_deg: float = 5e-3,
    boundary_tol_deg: float = 0.01,
    t_end: float = 200.0,
    progress: bool = False,
) -> ResidualResult:
    """Minimise dE_max(inf) [N m] over the direction alpha [deg] in the fourth quadrant
    (-90 to 0 deg, ``n_alpha`` grid points) at |T| = ``magnitude`` [N m], subject to a
    fast recovery: :func:`polar_optima` with one magnitude and one objective. Returns a
    :class:`ResidualResult` whose ``starts_deg``, ``finals_deg`` and
    ``fast_intervals_deg`` are in -alpha [deg] (001 Table 2's column)."""
    check_magnitude(magnitude)
    w0 = check_state(omega0)
    check_alpha_grid((-90.0, 0.0), n_alpha)
    if not (isinstance(max_starts, int) and max_starts >= 1 and max_steps >= 1 and tol_deg > 0
            and boundary_tol_deg > 0):
        raise ValueError("need an integer max_starts >= 1, max_steps >= 1, tol_deg > 0 and "
                         "boundary_tol_deg > 0")
    r = polar_optima(craft, w0, [float(magnitude)], objectives=(0,), n_alpha=n_alpha,
                     max_starts=max_starts, learning_rate=learning_rate, decay=decay,
                     max_steps=max_steps, tol_deg=tol_deg, boundary_tol_deg=boundary_tol_deg,
                     t_end=t_end, pad_lanes=max_starts, progress=progress)
    if not r.boxes[0]:
        raise ValueError(f"no fast-recovery direction at |T| = {magnitude} N m")
    _, alpha, dE, t_sep, code = r.best[0, 0]
    return ResidualResult(
        alpha_deg=float(alpha),
        torque=tuple(float(t) for t in polar_torques(magnitude, alpha)),
        dE_max_final=float(dE),
        t_sep=float(t_sep),
        motion=MOTION_NAMES[int(code)],
        converged=r.converged,
        steps=r.steps,
        starts_deg=[-float(a) for a in r.starts_deg],
        finals_deg=[-float(a) for a in r.finals_deg],
        finals_dE=[float(v) for v in r.finals_dE],
        fast_intervals_deg=sorted((-hi, -lo) for lo, hi, _, _ in r.boxes[0]),
    )
