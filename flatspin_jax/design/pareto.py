"""Pareto front of the equatorial recovery torque: magnitude |T| against residual and time.

For each torque magnitude |T| [N m] two single-objective searches over the direction
alpha [deg] of T = |T| (cos alpha, sin alpha, 0) (001 Table 2 convention, alpha < 0
toward -y), both subject to a *fast* recovery (classify.py):

* the least residual nutation dE_max(inf) [N m] (as :func:`~.residual.residual_search`);
* the earliest separatrix crossing t_sep [s].

A larger |T| costs more thrust; a smaller dE_max(inf) or t_sep is better, so the
trade-offs are the non-dominated points of (|T|, dE_max(inf)) and of (|T|, t_sep), both
to be minimised (:func:`non_dominated`).

Method (:func:`pareto_front`):

1. *Fast set.* One batch of the Taylor engine (:func:`polar_metrics`) classifies an
   ``n_alpha`` grid of directions at every magnitude; the fast set of each magnitude is a
   union of grid intervals, whose ends are then refined by bisection on the classification
   between the last fast and the first non-fast grid point (all ends of all magnitudes in
   one engine batch per bisection step) to ``boundary_tol_deg`` (fast: classify.py's
   motion code). A magnitude without a fast grid direction is flagged (``feasible``
   False) and left out of the fronts.
2. *Starts.* In every fast interval, the grid's local minima of the objective (at most
   ``max_starts`` per magnitude, best first): dE_max(inf) is multimodal in alpha (its
   Fresnel-like oscillation, 001 sec. 5: at 24 N m local minima near -69 and -76 deg),
   each refined on two local engine grids (+-1 grid spacing at a tenth of it, then +-a
   tenth at a hundredth, clipped to its interval; all lanes in one batch per level), so
   that a start lies within ~0.01 deg of its local optimum.
3. *Search.* All starts of all magnitudes and of both objectives are the lanes of ONE
   batched projected-Adam run (``adam.py``) on the residual search's loss
   (:func:`~.residual.polar_loss`, forward-mode gradient), so the residual search and the
   front share one compilation of the step: lane data are the lane's |T|, its
   interval (the box) and its objective; projection is clipping onto the box, so every
   iterate stays in the fast set.
4. *Pick.* Per magnitude the best fast point among the final points and the grid points
   (so the answer is never worse than the grid).

Convergence: the run has converged when every lane moves less than ``tol_deg`` in one step
within ``max_steps``; lanes at a box end (optimum on the fast boundary) converge by the
projection. From the refined starts Adam needs only a small first step: 0.02 deg
decaying by 0.85 a step moves a lane up to 0.13 deg (ten times the starts' distance to
their optimum) and falls below ``tol_deg`` within 9 steps (measured on the paper craft's
default front, max_starts=1: 5 steps and 4.7 s warm, against 27 steps and 19 s from the
grid points with a first step of 0.5 deg; the front's dE_max(inf) the same to 1e-4 N m or
lower, the grid-started run having stopped up to 0.03 deg short). The accuracy of an
interval end is 2 ``boundary_tol_deg`` (0.02 deg).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ..batch.grid import grid_evaluation
from ..physics.body import Spacecraft
from ..physics.torque import polar_torque
from ..recovery.classify import FAST_RECOVERY, MOTION_NAMES
from .adam import AdamOptions, clip_to_box, projected_adam
from .residual import (
    check_alpha_grid,
    check_state,
    polar_data,
    polar_loss,
    polar_torques,
    runs,
)

__all__ = ["ParetoResult", "pareto_front", "non_dominated", "polar_metrics"]

# -- batch helpers -----------------------------------------------------------------------


def polar_metrics(inertia, omega0, magnitude, alpha_deg, *, t_end=200.0):
    """dE_max(inf) [N m], t_sep [s] and motion code of a batch of recoveries.

    Each argument broadcasts to a common batch: ``inertia`` (..., 3) [kg m^2] (A, B, C),
    ``omega0`` (..., 3) [rad/s], ``magnitude`` [N m] and ``alpha_deg`` [deg] of the
    equatorial torque T = |T| (cos alpha, sin alpha, 0). Returns numpy arrays of the batch
    shape (NaN where there is no crossing), from the Taylor engine at the fixed horizon
    ``t_end`` [s] (:func:`~flatspin_jax.batch.grid.grid_evaluation`: the evaluator's
    numbers, ~10x faster; the Adam loss stays on the differentiable diffrax solve).
    """
    ev = grid_evaluation(inertia, omega0, polar_torques(magnitude, alpha_deg), t_end=t_end)
    return ev.dE_max_final, ev.t_sep, ev.code


def _refine_ends(is_fast, inside, outside, tol):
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


def _fast_boxes(grid, fast, is_fast, tol):
    """Fast intervals of each row of ``fast`` (rows, n) over ``grid`` (n,), their ends
    refined by :func:`_refine_ends` with ``is_fast(rows, points)``.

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
        ends = _refine_ends(lambda pts: is_fast(which, pts), ins, outs, tol)
        for (r, j, side), e in zip(where, ends, strict=True):
            rows[r][j][side] = float(e)
    return [[(float(lo), float(hi), i0, i1) for lo, hi, i0, i1 in row] for row in rows]


def _local_minima_starts(values, boxes, max_starts):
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


def _refine_lanes(metrics, magnitude, x0, lo, hi, objective, half_width, *, k: int = 21,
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


def non_dominated(cost, objective) -> np.ndarray:
    """Boolean mask of the non-dominated points of (cost, objective), both minimised.

    Point i is dominated if some j is no worse in both and better in one. NaN points are
    never on the front (and dominate nothing)."""
    c = np.asarray(cost, float)
    f = np.asarray(objective, float)
    ok = np.isfinite(c) & np.isfinite(f)
    out = np.zeros(c.shape, bool)
    for i in np.flatnonzero(ok):
        le = ok & (c <= c[i]) & (f <= f[i])
        lt = (c < c[i]) | (f < f[i])
        out[i] = not np.any(le & lt)
    return out


# -- the front -------------------------------------------------------------------------------


class ParetoResult(NamedTuple):
    """Outcome of :func:`pareto_front` (torque in N m, angles in deg, dE in N m, t in s).

    Per-magnitude arrays (length m, NaN where ``feasible`` is False):

    * ``magnitudes`` - |T| [N m], increasing; ``feasible`` - a fast grid direction exists;
    * ``fast_intervals_deg`` - per magnitude, the fast intervals [(lo, hi), ...] of alpha;
    * ``alpha_dE_deg``, ``dE_max_final``, ``t_sep_at_dE`` - the least-residual design;
    * ``alpha_t_deg``, ``t_sep``, ``dE_at_t`` - the earliest-crossing design;
    * ``on_front_dE``, ``on_front_t`` - non-dominated masks.

    ``front`` / ``front_t_sep``: the non-dominated designs as dicts {magnitude, alpha_deg,
    torque [T1, T2, T3], dE_max_final, t_sep, motion}. ``grid_*``: the classification grid
    (alpha [deg], and per magnitude dE_max(inf), t_sep, motion code). ``converged`` /
    ``steps``: of the Adam run (both objectives' lanes). ``settings``: the inputs.
    """

    magnitudes: np.ndarray
    feasible: np.ndarray
    fast_intervals_deg: list
    alpha_dE_deg: np.ndarray
    dE_max_final: np.ndarray
    t_sep_at_dE: np.ndarray
    alpha_t_deg: np.ndarray
    t_sep: np.ndarray
    dE_at_t: np.ndarray
    on_front_dE: np.ndarray
    on_front_t: np.ndarray
    front: list
    front_t_sep: list
    converged: bool
    steps: int
    grid_alpha_deg: np.ndarray
    grid_dE: np.ndarray
    grid_t_sep: np.ndarray
    grid_motion: np.ndarray
    settings: dict

    def to_json(self) -> dict:
        """Plain floats, ints, bools and lists (NaN as None), for ``json.dump``."""

        def plain(v):
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            if isinstance(v, (list, tuple, np.ndarray)):
                return [plain(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
            if isinstance(v, (bool, np.bool_)):
                return bool(v)
            if isinstance(v, (int, np.integer)):
                return int(v)
            if isinstance(v, (float, np.floating)):
                return float(v) if math.isfinite(v) else None
            return v

        return {k: plain(v) for k, v in self._asdict().items()}


def _design(magnitude, alpha_deg, dE, t_sep, code):
    T = polar_torque(magnitude, math.radians(alpha_deg))
    return {"magnitude": float(magnitude), "alpha_deg": float(alpha_deg),
            "torque": [float(t) for t in T], "dE_max_final": float(dE),
            "t_sep": float(t_sep), "motion": MOTION_NAMES[int(code)]}


def pareto_front(
    craft: Spacecraft,
    omega0,
    *,
    magnitudes=None,
    n_alpha: int = 46,
    alpha_range_deg: tuple[float, float] = (-90.0, 0.0),
    max_starts: int = 3,
    learning_rate: float = 0.02,
    decay: float = 0.85,
    max_steps: int = 60,
    tol_deg: float = 5e-3,
    boundary_tol_deg: float = 0.01,
    t_end: float = 200.0,
    progress: bool = False,
) -> ParetoResult:
    """Pareto fronts (|T|, dE_max(inf)) and (|T|, t_sep) of fast equatorial recoveries
    (module docstring) from ``omega0`` [rad/s].

    ``magnitudes`` [N m]: default 10 values from 0.8 T1* to 2 T1* (T1* the critical torque
    on the x axis, 000 eqs. 25-27: 16.22 N m for the paper craft's 5 rpm flat spin; the
    minimum fast |T| there is 12.41 N m, min_torque.py, so 0.8 T1* = 12.98 N m is just
    above it). ``alpha_range_deg``: the directions searched (default the 4th quadrant
    T1 > 0 > T2, where both optima lie: measured at 13-32 N m, the t_sep optimum moves
    from -39 toward -8 deg, dE_max(inf) optima at -50 to -80 deg); ``n_alpha`` grid
    points over it. ``learning_rate`` [deg] and ``decay`` per step of the Adam step size.
    """
    from ..analytic.minor_axis import critical_torque

    w0 = check_state(omega0)
    lo_a, hi_a = check_alpha_grid(alpha_range_deg, n_alpha)
    if not (max_starts >= 1 and max_steps >= 1 and tol_deg > 0 and boundary_tol_deg > 0):
        raise ValueError("need max_starts >= 1, max_steps >= 1, tol_deg > 0, boundary_tol_deg > 0")
    if magnitudes is None:
        t_star = float(critical_torque(craft, w0)[0])
        magnitudes = np.linspace(0.8, 2.0, 10) * t_star
    mags = np.sort(np.atleast_1d(np.asarray(magnitudes, dtype=float)))
    if mags.ndim != 1 or mags.size == 0 or not np.all(np.isfinite(mags) & (mags > 0)):
        raise ValueError(f"magnitudes must be positive finite numbers [N m], got {magnitudes!r}")
    if np.any(np.diff(mags) == 0):
        raise ValueError("magnitudes must be distinct")

    inertia = np.asarray(craft.inertia, float)
    w0n = np.asarray(w0)
    grid = np.linspace(lo_a, hi_a, n_alpha)
    m = len(mags)

    def metrics(mag, alpha):
        return polar_metrics(inertia, w0n, mag, alpha, t_end=t_end)

    # 1. classification grid, all magnitudes at once; fast intervals with refined ends.
    g_dE, g_t, g_code = metrics(mags[:, None], grid[None, :])
    fast = g_code == FAST_RECOVERY
    boxes = _fast_boxes(grid, fast, lambda rows, pts: metrics(mags[rows], pts)[2] == FAST_RECOVERY,
                        boundary_tol_deg)
    feasible = np.array([bool(b) for b in boxes])
    if progress:
        for k in range(m):
            iv = ", ".join(f"[{lo:.2f}, {hi:.2f}]" for lo, hi, _, _ in boxes[k]) or "none"
            print(f"  |T| = {mags[k]:7.3f} N m: fast alpha in {iv} deg", flush=True)

    # 2. starts: grid local minima of each objective inside each fast interval. Lane data:
    # its |T|, its box and which objective it minimises (0: dE_max(inf), 1: t_sep).
    lane_mag, lane_lo, lane_hi, lane_obj, x0, owner = [], [], [], [], [], []
    best = {}  # (objective, magnitude) -> (value, alpha, dE, t_sep, code), grid first
    for o, grid_vals in enumerate((g_dE, g_t)):
        for k in range(m):
            vals = np.where(fast[k], grid_vals[k], np.inf)
            i = int(np.argmin(vals))
            best[o, k] = ((vals[i], grid[i], g_dE[k, i], g_t[k, i], g_code[k, i])
                          if np.isfinite(vals[i]) else (np.inf, np.nan, np.nan, np.nan, -1))
            for i, j in _local_minima_starts(vals, boxes[k], max_starts):
                lane_mag.append(mags[k])
                lane_lo.append([boxes[k][j][0]])
                lane_hi.append([boxes[k][j][1]])
                lane_obj.append(o)
                x0.append([grid[i]])
                owner.append(k)
    converged, steps = True, 0
    if x0:
        # Starts refined on local engine grids (+-1 grid spacing at 1/10 of it, then
        # +-1/10 at 1/100): within ~0.01 deg of their optimum, so Adam starts with a
        # small step (``learning_rate``) and converges in a few steps.
        xr, vr, dr, tr, cr = _refine_lanes(metrics, lane_mag, np.asarray(x0)[:, 0],
                                           np.asarray(lane_lo)[:, 0],
                                           np.asarray(lane_hi)[:, 0], lane_obj,
                                           grid[1] - grid[0])
        for lane, (o, k) in enumerate(zip(lane_obj, owner, strict=True)):
            if vr[lane] < best[o, k][0]:
                best[o, k] = (vr[lane], xr[lane], dr[lane], tr[lane], cr[lane])
        x0 = xr[:, None]
        f = jnp.result_type(float)
        lanes = {"magnitude": jnp.asarray(lane_mag, f), "lo": jnp.asarray(lane_lo, f),
                 "hi": jnp.asarray(lane_hi, f), "objective": jnp.asarray(lane_obj, f)}
        if progress:
            print(f"  {len(x0)} lanes ({lane_obj.count(0)} dE_max(inf), {lane_obj.count(1)} "
                  f"t_sep) over {int(feasible.sum())} magnitudes", flush=True)
        # 3. one batched projected-Adam run over all lanes of both objectives (Adam scales
        # each lane's step by its own gradient statistics, so the objectives' units do not
        # mix); the loss is the residual search's, so both share one compiled step.
        run = projected_adam(polar_loss, x0, clip_to_box, lanes, polar_data(craft, w0, t_end),
                             options=AdamOptions(learning_rate=learning_rate, decay=decay,
                                                 max_steps=max_steps, tol=tol_deg),
                             progress=progress, label="alpha", unit="deg")
        converged, steps = run.converged, run.steps
        xf = run.x[:, 0]
        f_dE, f_t, f_code = metrics(np.asarray(lane_mag), xf)
        # 4. per magnitude and objective, the best fast point among finals and grid.
        for lane, (o, k) in enumerate(zip(lane_obj, owner, strict=True)):
            v = (f_dE, f_t)[o][lane]
            if f_code[lane] == FAST_RECOVERY and np.isfinite(v) and v < best[o, k][0]:
                best[o, k] = (v, xf[lane], f_dE[lane], f_t[lane], f_code[lane])

    bd = {k: best[0, k] for k in range(m)}
    bt = {k: best[1, k] for k in range(m)}
    alpha_d = np.array([bd[k][1] for k in range(m)])
    dE_d = np.array([bd[k][2] for k in range(m)])
    t_d = np.array([bd[k][3] for k in range(m)])
    alpha_t = np.array([bt[k][1] for k in range(m)])
    dE_t = np.array([bt[k][2] for k in range(m)])
    t_t = np.array([bt[k][3] for k in range(m)])
    front_d = non_dominated(mags, dE_d)
    front_t = non_dominated(mags, t_t)
    front = [_design(mags[k], alpha_d[k], dE_d[k], t_d[k], bd[k][4])
             for k in np.flatnonzero(front_d)]
    front_ts = [_design(mags[k], alpha_t[k], dE_t[k], t_t[k], bt[k][4])
                for k in np.flatnonzero(front_t)]
    if progress:
        for k in range(m):
            print(f"  |T| = {mags[k]:7.3f}: dE-opt alpha = {alpha_d[k]:8.3f} deg, dE = "
                  f"{dE_d[k]:.4f} N m; t-opt alpha = {alpha_t[k]:8.3f} deg, t_sep = "
                  f"{t_t[k]:.3f} s", flush=True)
    return ParetoResult(
        magnitudes=mags, feasible=feasible,
        fast_intervals_deg=[[(lo, hi) for lo, hi, _, _ in b] for b in boxes],
        alpha_dE_deg=alpha_d, dE_max_final=dE_d, t_sep_at_dE=t_d,
        alpha_t_deg=alpha_t, t_sep=t_t, dE_at_t=dE_t,
        on_front_dE=front_d, on_front_t=front_t, front=front, front_t_sep=front_ts,
        converged=converged, steps=steps,
        grid_alpha_deg=grid, grid_dE=g_dE, grid_t_sep=g_t, grid_motion=g_code,
        settings={"inertia": inertia.tolist(), "omega0": w0n.tolist(), "n_alpha": n_alpha,
                  "alpha_range_deg": [lo_a, hi_a], "t_end": float(t_end),
                  "max_steps": max_steps, "learning_rate": learning_rate, "decay": decay,
                  "boundary_tol_deg": boundary_tol_deg},
    )
