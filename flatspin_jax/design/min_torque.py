"""Min-torque search: the smallest |T| (and its direction) that still recovers fast."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ..physics.body import Spacecraft
from ..recovery.classify import MOTION_NAMES
from ..recovery.evaluate import evaluate
from .residual import check_alpha_grid, polar_torques

__all__ = ["MinTorqueResult", "min_torque_search"]


class MinTorqueResult(NamedTuple):
    """Outcome of :func:`min_torque_search` (torque in N m, angles in deg, times in s).

    ``magnitude`` is the feasible end of the final bracket (a fast recovery at
    ``alpha_deg``); ``bracket`` = (infeasible, feasible) magnitudes; ``fast_margin`` the
    smooth margin [rad/s^2] there (:func:`recovery_margins`, >= 0 up to ``tol``).
    """

    magnitude: float
    alpha_deg: float
    torque: tuple[float, float, float]
    t_sep: float
    motion: str
    fast_margin: float
    dE_max_final: float
    bracket: tuple[float, float]
    converged: bool
    iterations: int


def min_torque_search(
    craft: Spacecraft,
    omega0,
    *,
    alpha_range_deg: tuple[float, float] = (-90.0, 0.0),
    n_alpha: int = 46,
    magnitude_bracket: tuple[float, float] | None = None,
    tol: float = 1e-3,
    alpha_tol_deg: float = 1e-3,
    max_iter: int = 60,
    t_end: float = 200.0,
    progress: bool = False,
) -> MinTorqueResult:
    """Smallest equatorial torque |T| [N m] (and its direction alpha [deg], T = |T| (cos
    alpha, sin alpha, 0)) that still gives a fast recovery (classify.py rule).

    Formulation. With the smooth margin m(|T|, alpha) = ``fast_margin`` of
    :func:`recovery_margins` (> 0 exactly where the recovery is fast, continuous across
    the fast/slow boundary), the fast set at |T| is {alpha : m > 0}, an interval that
    shrinks to a point at the minimum: h(|T|) = max_alpha m(|T|, alpha) changes sign at
    the minimal |T|, and the direction there is the maximiser. So:

    * inner: h(|T|) by a vmapped grid of ``n_alpha`` directions over ``alpha_range_deg``
      (the default covers the 4th quadrant, T1 > 0 > T2, where 001 sec. 3.4 places fast
      recoveries below T1*), then a batched zoom (7 points, bracket / 3 per round) on the
      best grid point's neighbours until the alpha bracket is < ``alpha_tol_deg``;
    * outer: a sign-changing bracket [|T|_lo, |T|_hi] (default [0.25, 1.05] T1*, with
      T1* from 000 eqs. 25-27: h(1.05 T1*) > 0 on the T1 axis), narrowed by the Illinois
      variant of regula falsi on h (bisection while h is NaN, i.e. no recovery at any
      grid direction) until |T|_hi - |T|_lo < ``tol`` [N m].

    Converged means the bracket met ``tol``. The returned ``magnitude`` is |T|_hi, the
    feasible end, and ``alpha_deg`` its maximiser (a fast recovery). The grid only has to
    land in the basin of the maximiser (m is unimodal in alpha near the minimum, measured
    on the paper craft); the grid resolution does not limit the accuracy.
    ``progress=True`` prints one line per iteration.
    """
    from ..analytic.minor_axis import critical_torque

    w0 = jnp.asarray(omega0)
    lo_a, hi_a = check_alpha_grid(alpha_range_deg, n_alpha)
    if not tol > 0:
        raise ValueError(f"tol must be positive [N m], got {tol!r}")
    if magnitude_bracket is None:
        t_star = float(critical_torque(craft, w0)[0])
        magnitude_bracket = (0.25 * t_star, 1.05 * t_star)
    m_lo, m_hi = (float(v) for v in magnitude_bracket)
    if not 0 < m_lo < m_hi:
        raise ValueError(f"magnitude_bracket must satisfy 0 < lo < hi, got {magnitude_bracket!r}")
    grid = np.linspace(lo_a, hi_a, n_alpha)
    step = (hi_a - lo_a) / (n_alpha - 1)

    def margins(mag, alphas):
        """fast_margin [rad/s^2] at |T| = mag and each alpha [deg] (NaN -> -inf)."""
        ev = evaluate(craft, w0, polar_torques(mag, np.asarray(alphas, float)), t_end=t_end,
                      margins=True)
        return np.where(np.isfinite(ev.fast_margin), ev.fast_margin, -np.inf)

    def h(mag):
        """max over alpha of the margin at |T| = mag: (value, maximiser [deg])."""
        gm = margins(mag, grid)
        i = int(np.argmax(gm))
        if not np.isfinite(gm[i]):
            return -math.inf, float(grid[i])
        # Zoom on the best grid point's neighbours: 7 points per round (one batch of the
        # evaluator), the bracket shrunk 3-fold around the best until it is below
        # alpha_tol_deg (as exact as a golden-section search on the unimodal margin, in
        # 8 batched rounds instead of about 17 serial evaluations).
        best = (float(gm[i]), float(grid[i]))
        a, b = max(float(grid[i]) - step, lo_a), min(float(grid[i]) + step, hi_a)
        while b - a > alpha_tol_deg:
            pts = np.linspace(a, b, 7)
            v = margins(mag, pts)
            j = int(np.argmax(v))
            if v[j] >= best[0]:
                best = (float(v[j]), float(pts[j]))
            half = (b - a) / 6.0
            a, b = max(best[1] - half, lo_a), min(best[1] + half, hi_a)
        return best

    h_hi, a_hi = h(m_hi)
    if not h_hi > 0:
        raise ValueError(f"no fast-recovery direction at the upper bracket |T| = {m_hi} N m")
    h_lo, _ = h(m_lo)
    if h_lo > 0:
        raise ValueError(f"the lower bracket |T| = {m_lo} N m already recovers fast")

    side, n, converged = 0, 0, False
    for n in range(1, max_iter + 1):
        if m_hi - m_lo < tol:
            converged = True
            break
        if math.isfinite(h_lo):
            # Illinois: halve the weight of an end that is kept twice in a row.
            w_lo = h_lo * (0.5 if side == -1 else 1.0)
            w_hi = h_hi * (0.5 if side == +1 else 1.0)
            m_new = m_lo + (m_hi - m_lo) * (-w_lo) / (w_hi - w_lo)
            m_new = min(max(m_new, m_lo + 1e-3 * (m_hi - m_lo)), m_hi - 1e-3 * (m_hi - m_lo))
        else:
            m_new = 0.5 * (m_lo + m_hi)
        h_new, a_new = h(m_new)
        if h_new > 0:
            m_hi, h_hi, a_hi, side = m_new, h_new, a_new, -1
        else:
            m_lo, h_lo, side = m_new, h_new, +1
        if progress:
            print(f"  iter {n:3d}: |T| in [{m_lo:.6f}, {m_hi:.6f}] N m, alpha = {a_hi:.4f} "
                  f"deg, max margin = {h_new:+.3e} rad/s^2", flush=True)
    else:
        converged = m_hi - m_lo < tol

    met = evaluate(craft, w0, polar_torques(m_hi, a_hi), t_end=t_end, margins=True)
    return MinTorqueResult(
        magnitude=float(m_hi),
        alpha_deg=float(a_hi),
        torque=tuple(float(t) for t in met.torque),
        t_sep=float(met.t_sep),
        motion=MOTION_NAMES[int(met.code)],
        fast_margin=float(met.fast_margin),
        dE_max_final=float(met.dE_max_final),
        bracket=(float(m_lo), float(m_hi)),
        converged=converged,
        iterations=n,
    )
