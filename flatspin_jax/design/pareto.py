"""Pareto front of the equatorial recovery torque: magnitude |T| against residual and time.

For each torque magnitude |T| [N m] two single-objective searches over the direction
alpha [deg] of T = |T| (cos alpha, sin alpha, 0) (001 Table 2 convention, alpha < 0
toward -y), both subject to a *fast* recovery (classify.py):

* the least residual nutation dE_max(inf) [N m] (as :func:`~.residual.residual_search`);
* the earliest separatrix crossing t_sep [s].

A larger |T| costs more thrust; a smaller dE_max(inf) or t_sep is better, so the
trade-offs are the non-dominated points of (|T|, dE_max(inf)) and of (|T|, t_sep), both
to be minimised (:func:`non_dominated`).

Method: :func:`~.residual.polar_optima` with both objectives at every magnitude, the one
search over alpha (fast intervals with bisected ends, grid local minima refined on engine
grids, one batched projected-Adam run on :func:`~.residual.polar_loss`, the best fast point
among finals, starts and grid; its module docstring gives the numbers). A magnitude without
a fast grid direction is flagged (``feasible`` False) and left out of the fronts.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..physics.body import Spacecraft
from ..physics.torque import polar_torque
from ..recovery.classify import MOTION_NAMES
from ..recovery.evaluate import as_inertia
from .residual import check_alpha_grid, check_state, polar_metrics, polar_optima

__all__ = ["ParetoResult", "pareto_front", "non_dominated", "polar_metrics"]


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

    inertia = as_inertia(craft)
    w0n = np.asarray(w0)
    m = len(mags)
    r = polar_optima(inertia, w0n, mags, objectives=(0, 1), n_alpha=n_alpha,
                     alpha_range_deg=(lo_a, hi_a), max_starts=max_starts,
                     learning_rate=learning_rate, decay=decay, max_steps=max_steps,
                     tol_deg=tol_deg, boundary_tol_deg=boundary_tol_deg, t_end=t_end,
                     progress=progress)
    boxes, best = r.boxes, r.best
    feasible = np.array([bool(b) for b in boxes])
    if progress:
        for k in range(m):
            iv = ", ".join(f"[{lo:.2f}, {hi:.2f}]" for lo, hi, _, _ in boxes[k]) or "none"
            print(f"  |T| = {mags[k]:7.3f} N m: fast alpha in {iv} deg", flush=True)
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
        converged=r.converged, steps=r.steps,
        grid_alpha_deg=r.grid_alpha_deg, grid_dE=r.grid_dE, grid_t_sep=r.grid_t_sep,
        grid_motion=r.grid_code,
        settings={"inertia": inertia.tolist(), "omega0": w0n.tolist(), "n_alpha": n_alpha,
                  "alpha_range_deg": [lo_a, hi_a], "t_end": float(t_end),
                  "max_steps": max_steps, "learning_rate": learning_rate, "decay": decay,
                  "boundary_tol_deg": boundary_tol_deg},
    )
