"""Robust torque direction: least residual under inertia uncertainty and nutation phase.

The nominal design (:func:`~.residual.residual_search`) assumes the inertias A, B, C and
a pure flat spin exactly. Here the inertias are uncertain (each within +-``spread`` of
nominal) and the spin starts with a small nutation nu of unknown phase; a design is
judged over samples of both (:func:`uncertainty_samples`):

* ``mode="expected"``: the mean of dE_max(inf) [N m] over the samples;
* ``mode="worst"``: the largest dE_max(inf) over the samples;

subject to a fast recovery (classify.py) in EVERY sample (and, by default, for the
nominal craft too). :func:`robust_objective` is the
core, for any parameter vector x and torque map T = ``torque_of(x)`` (e.g. a thruster
tilt); :func:`robust_search` applies it to the equatorial direction alpha [deg] of
T = |T| (cos alpha, sin alpha, 0) (001 Table 2 convention, alpha < 0 toward -y) and
compares the robust optimum with the nominal one (:class:`RobustResult`).

"Fast" is classify.py's rule confirmed by a positive smooth margin
(:func:`~.pareto.polar_metrics`), which keeps the feasible sets reproducible.

Method of :func:`robust_search` (as :mod:`.pareto`): a grid of ``n_alpha`` directions is
classified for the nominal craft and every sample in one batch; the nominal fast set and
the robust feasible set (fast in all samples) are unions of grid intervals, their ends
refined by bisection to ``boundary_tol_deg``; starts are the grid local minima of each
objective in its set. Nominal and robust lanes then share ONE batched projected-Adam run
(``_adam.py``; one compilation), every lane evaluating the nominal craft and all samples
(vmapped inside the loss) and weighting them: the nominal lanes take the nominal value,
the robust lanes the mean or max over the samples; projection clips onto each lane's
interval. Gradients are forward mode (:func:`~.pareto.forward_grad`). Convergence: every
lane moves less than ``tol_deg`` in one step, or ``max_steps``. The max of
``mode="worst"`` has kinks where the worst sample changes, and the worst-case optimum
often sits on one, where Adam's decaying steps stop short; so the best point of each search
is polished by a derivative-free zoom (a bracket of 7 points shrunk 3-fold per round to
``boundary_tol_deg``, feasible improvements only).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..physics.body import Spacecraft, h_squared
from ..physics.states import nutated_state
from ..physics.torque import polar_torque
from ..physics.units import rpm_to_rad_s
from ..recovery.classify import FAST_RECOVERY, MOTION_NAMES, motion_code
from ..recovery.events import recovery_metrics
from ._adam import projected_adam
from .pareto import FORWARD, _fast_boxes, _local_minima_starts, forward_grad, polar_metrics

__all__ = ["UncertaintySamples", "uncertainty_samples", "RobustValue", "robust_objective",
           "RobustDesign", "RobustResult", "robust_search"]

_MODES = ("expected", "worst")


class UncertaintySamples(NamedTuple):
    """Samples of the uncertain conditions (:func:`uncertainty_samples`).

    ``inertia`` (n, 3) [kg m^2] (A, B, C per sample), ``omega0`` (n, 3) [rad/s] the
    initial rates, ``phase`` (n,) [rad] their nutation phases; the settings: nominal
    inertia [kg m^2], ``spread`` [-] (relative half-width), ``nutation_deg`` [deg],
    ``H0`` [N m s], ``seed``.
    """

    inertia: np.ndarray
    omega0: np.ndarray
    phase: np.ndarray
    nominal_inertia: tuple
    spread: float
    nutation_deg: float
    H0: float
    seed: int

    def describe(self) -> dict:
        """Plain summary (for reports): the settings and the sampled ranges."""
        return {"n": int(len(self.phase)), "spread": self.spread,
                "nutation_deg": self.nutation_deg, "H0": self.H0, "seed": self.seed,
                "nominal_inertia": list(self.nominal_inertia),
                "inertia_min": self.inertia.min(axis=0).tolist(),
                "inertia_max": self.inertia.max(axis=0).tolist(),
                "phase_deg": np.rad2deg(self.phase).tolist()}


def uncertainty_samples(craft: Spacecraft, n: int, *, spread: float = 0.05,
                        nutation_deg: float = 1.0, seed: int = 0, H0=None
                        ) -> UncertaintySamples:
    """``n`` samples of the inertias and the initial nutation phase.

    Inertias: each of A, B, C [kg m^2] independently uniform in nominal x [1 - spread,
    1 + spread]; draws that violate A < B < C or C <= A + B (not a rigid body with a
    distinct minor, intermediate, major axis) are rejected and redrawn. Initial state:
    :func:`~flatspin_jax.physics.states.nutated_state` of the sampled craft with |H| = ``H0``
    [N m s], maximum nutation angle ``nutation_deg`` [deg] about +z, and a phase uniform in
    [0, 2 pi). ``H0`` defaults to the nominal craft's 5 rpm flat spin, C x 5 rpm (the
    papers' initial state); :func:`robust_search` passes the |H| of its ``omega0``.
    Reproducible through ``seed`` (numpy's default generator).
    """
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1):
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if not (isinstance(spread, (int, float)) and 0.0 <= spread < 1.0):
        raise ValueError(f"spread must be in [0, 1) (relative), got {spread!r}")
    if not (isinstance(nutation_deg, (int, float)) and 0.0 <= nutation_deg < 90.0):
        raise ValueError(f"nutation_deg must be in [0, 90) deg, got {nutation_deg!r}")
    nominal = np.asarray(craft.inertia, float)
    if H0 is None:
        H0 = float(nominal[2] * rpm_to_rad_s(5.0))
    H0 = float(H0)
    if not (math.isfinite(H0) and H0 > 0):
        raise ValueError(f"H0 must be a positive angular momentum [N m s], got {H0!r}")
    rng = np.random.default_rng(seed)
    kept, tries = [], 0
    while sum(len(k) for k in kept) < n:
        tries += 1
        if tries > 1000:
            raise ValueError("too many rejected inertia draws: the spread admits almost no "
                             "valid A < B < C <= A + B")
        I = nominal * (1.0 + rng.uniform(-spread, spread, size=(n, 3)))
        ok = (I[:, 0] < I[:, 1]) & (I[:, 1] < I[:, 2]) & (I[:, 2] <= I[:, 0] + I[:, 1])
        kept.append(I[ok])
    inertia = np.concatenate(kept)[:n]
    phase = rng.uniform(0.0, 2.0 * math.pi, size=n)
    batch = Spacecraft(*(jnp.asarray(inertia[:, j]) for j in range(3)))
    nu = math.radians(nutation_deg)
    omega0 = jax.vmap(lambda c, p: nutated_state(c, H0, nu, p))(batch, jnp.asarray(phase))
    return UncertaintySamples(inertia=inertia, omega0=np.asarray(omega0), phase=phase,
                              nominal_inertia=tuple(float(v) for v in nominal),
                              spread=float(spread), nutation_deg=float(nutation_deg), H0=H0,
                              seed=int(seed))


# -- the objective ---------------------------------------------------------------------------


class RobustValue(NamedTuple):
    """:func:`robust_objective`: ``objective`` [N m] (mean or max of ``dE`` over the
    samples), ``dE`` (n,) dE_max(inf) [N m] per sample, ``code`` (n,) motion codes,
    ``fast_all`` whether every sample recovers fast. Arrays (traceable)."""

    objective: jax.Array
    dE: jax.Array
    code: jax.Array
    fast_all: jax.Array


def robust_objective(samples: UncertaintySamples, torque_of: Callable, x, *,
                     mode: str = "expected", weights=None, t_end=200.0,
                     options=None) -> RobustValue:
    """dE_max(inf) [N m] of the torque ``torque_of(x)`` [N m] over ``samples``, combined
    by ``mode`` ("expected": weighted mean, "worst": max over samples with weight > 0).

    ``x`` is any parameter array (an angle, a thruster tilt ...); ``torque_of`` maps it to
    the body torque (3,). ``weights`` (n,) default to 1/n. Traceable and vmappable; for a
    gradient search wrap it with :func:`~.pareto.forward_grad` and pass
    ``options=FORWARD`` (forward mode through the solve). The objective is NaN if a
    sample does not recover (no dE_max(inf)); feasibility (``fast_all``, classify.py's
    rule alone, without the margin check of :func:`~.pareto.polar_metrics`) is the
    caller's constraint (a projection, a penalty).
    """
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")
    inertia = jnp.asarray(samples.inertia)
    w0 = jnp.asarray(samples.omega0)
    n = inertia.shape[0]
    w = jnp.full((n,), 1.0 / n) if weights is None else jnp.asarray(weights)
    T = torque_of(x)
    kw = {} if options is None else {"options": options}

    def one(i, w0_i):
        r = recovery_metrics(Spacecraft(i[0], i[1], i[2]), w0_i, T, t_end=t_end, **kw)
        return r.dE_max_final, motion_code(r)

    dE, code = jax.vmap(one)(inertia, w0)
    return RobustValue(objective=_combine(dE, w, mode == "worst"), dE=dE, code=code,
                       fast_all=jnp.all(jnp.where(w > 0, code == FAST_RECOVERY, True)))


def _combine(dE, w, worst):
    """Weighted mean, or max over the weighted samples (``worst`` may be traced)."""
    mean = jnp.sum(w * dE) / jnp.sum(w)
    mx = jnp.max(jnp.where(w > 0, dE, -jnp.inf))
    return jnp.where(worst, mx, mean)


# -- the search ------------------------------------------------------------------------------


class RobustDesign(NamedTuple):
    """One direction judged under both conditions: ``alpha_deg`` [deg], ``torque`` [N m],
    dE_max(inf) [N m] at the nominal craft (``dE_nominal``), mean and max over the samples
    (``dE_expected``, ``dE_worst``), ``fast_fraction`` of samples with a fast recovery,
    ``motion_nominal`` (class at the nominal craft)."""

    alpha_deg: float
    torque: tuple
    dE_nominal: float
    dE_expected: float
    dE_worst: float
    fast_fraction: float
    motion_nominal: str


class RobustResult(NamedTuple):
    """Outcome of :func:`robust_search` (angles in deg, dE in N m).

    ``nominal`` / ``robust``: the two optima (:class:`RobustDesign`). ``cross_loss`` [N m]:

    * ``nominal_design_expected`` = dE_expected(nominal) - dE_expected(robust) and
      ``nominal_design_worst`` (same with dE_worst): what the nominal design loses under
      uncertainty (>= 0 for the robust mode's own measure: the robust optimum is best over
      the directions fast in every sample, if the nominal one is among them);
    * ``robust_design_nominal`` = dE_nominal(robust) - dE_nominal(nominal) >= 0: what the
      robust design gives up when the conditions are nominal.

    ``curves``: on the grid ``alpha_deg``, ``nominal`` / ``expected`` / ``worst`` dE and
    the per-sample ``samples_dE`` (n, grid), ``nominal_fast`` / ``robust_fast`` masks.
    ``nominal_intervals_deg`` / ``robust_intervals_deg``: the feasible alpha intervals.
    ``samples``: :meth:`UncertaintySamples.describe`. ``converged``, ``steps``: the Adam
    run.
    """

    mode: str
    magnitude: float
    nominal: RobustDesign
    robust: RobustDesign
    cross_loss: dict
    nominal_intervals_deg: list
    robust_intervals_deg: list
    curves: dict
    samples: dict
    converged: bool
    steps: int


def robust_search(
    craft: Spacecraft,
    omega0,
    magnitude: float,
    *,
    samples: UncertaintySamples | None = None,
    mode: str = "expected",
    n_samples: int = 8,
    spread: float = 0.05,
    nutation_deg: float = 1.0,
    seed: int = 0,
    starts_alpha_deg=None,
    alpha_range_deg: tuple[float, float] = (-90.0, 0.0),
    n_alpha: int = 46,
    max_starts: int = 2,
    learning_rate: float = 0.5,
    decay: float = 0.85,
    max_steps: int = 60,
    tol_deg: float = 5e-3,
    boundary_tol_deg: float = 0.01,
    require_nominal_fast: bool = True,
    t_end: float = 200.0,
    progress: bool = False,
) -> RobustResult:
    """The equatorial direction alpha [deg] at |T| = ``magnitude`` [N m] minimising the
    expected or worst-case dE_max(inf) [N m] over uncertainty samples, subject to a fast
    recovery in every sample, and the nominal optimum for comparison (module docstring).

    ``samples`` default to :func:`uncertainty_samples` (``n_samples``, ``spread``,
    ``nutation_deg``, ``seed``) with the |H| of ``omega0`` [rad/s]. ``starts_alpha_deg``
    (signed alpha, deg) replaces the grid local minima as starts (each projected onto the
    nearest feasible interval), for both searches. ``require_nominal_fast``: the robust
    design must also recover fast for the nominal craft and state (default; without it the
    robust optimum at 16 N m, 4 samples of 5 % / 1 deg, sat at -64.6 deg, fast in all
    samples but slow at nominal: the sampled feasible set reaches beyond the nominal one).
    """
    if not (isinstance(magnitude, (int, float)) and math.isfinite(magnitude) and magnitude > 0):
        raise ValueError(f"torque magnitude must be a positive number [N m], got {magnitude!r}")
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")
    lo_a, hi_a = (float(v) for v in alpha_range_deg)
    if not (math.isfinite(lo_a) and math.isfinite(hi_a) and lo_a < hi_a):
        raise ValueError(f"alpha_range_deg must be an increasing pair, got {alpha_range_deg!r}")
    if not (isinstance(n_alpha, int) and n_alpha >= 3):
        raise ValueError(f"n_alpha must be an integer >= 3, got {n_alpha!r}")
    w0 = jnp.asarray(omega0, dtype=jnp.result_type(float))
    if w0.shape != (3,):
        raise ValueError(f"omega0 needs 3 components [rad/s], got shape {w0.shape}")
    if samples is None:
        samples = uncertainty_samples(craft, n_samples, spread=spread, nutation_deg=nutation_deg,
                                      seed=seed, H0=float(jnp.sqrt(h_squared(craft, w0))))
    n = len(samples.phase)
    # Conditions: row 0 the nominal craft and state, rows 1..n the samples.
    cond_I = np.concatenate([np.asarray(craft.inertia, float)[None], samples.inertia])
    cond_w = np.concatenate([np.asarray(w0)[None], samples.omega0])
    grid = np.linspace(lo_a, hi_a, n_alpha)

    def metrics(alpha):
        """(dE, code) of every condition at each alpha: arrays (n + 1, len(alpha))."""
        a = np.asarray(alpha, float)
        dE, _, code = polar_metrics(cond_I[:, None, :], cond_w[:, None, :], magnitude,
                                    a[None, :], t_end=t_end)
        return dE, code

    def feasible(code):
        """(nominal fast, robust-feasible) per column."""
        fast = code == FAST_RECOVERY
        rob = np.all(fast if require_nominal_fast else fast[1:], axis=0)
        return fast[0], rob

    g_dE, g_code = metrics(grid)
    fast_nom, fast_rob = feasible(g_code)
    if progress:
        print(f"  {n} samples, |T| = {magnitude} N m: {int(fast_nom.sum())} nominal-fast and "
              f"{int(fast_rob.sum())} robust-feasible of {n_alpha} grid directions", flush=True)

    def is_fast(rows, pts):
        f_n, f_r = feasible(metrics(pts)[1])
        return np.where(np.asarray(rows) == 0, f_n, f_r)

    boxes = _fast_boxes(grid, np.stack([fast_nom, fast_rob]), is_fast, boundary_tol_deg)
    if not boxes[0]:
        raise ValueError(f"no fast-recovery direction at |T| = {magnitude} N m (nominal)")
    if not boxes[1]:
        raise ValueError(f"no direction at |T| = {magnitude} N m recovers fast in all {n} "
                         "samples; reduce the spread or raise |T|")
    curves = {
        "alpha_deg": grid,
        "nominal": np.where(fast_nom, g_dE[0], np.nan),
        "expected": np.mean(g_dE[1:], axis=0),
        "worst": np.max(g_dE[1:], axis=0),
        "samples_dE": g_dE[1:],
        "nominal_fast": fast_nom,
        "robust_fast": fast_rob,
    }
    # Per lane: weights over the conditions and the max flag. The nominal lanes weight the
    # nominal row only; the robust lanes the samples.
    w_nom = np.eye(n + 1)[0]
    w_rob = np.concatenate([[0.0], np.full(n, 1.0 / n)])
    worst = mode == "worst"
    objective_curves = (curves["nominal"], np.where(fast_rob, curves[mode], np.nan))
    lanes_x, lanes_lo, lanes_hi, lanes_w, lanes_worst, kind = [], [], [], [], [], []
    for r, (vals, bx) in enumerate(zip(objective_curves, boxes, strict=True)):
        if starts_alpha_deg is None:
            picks = [(grid[i], j) for i, j in _local_minima_starts(
                np.where(np.isfinite(vals), vals, np.inf), bx, max_starts)]
        else:
            picks = [(float(s), min(range(len(bx)), key=lambda j, s=s: max(
                bx[j][0] - s, s - bx[j][1], 0.0))) for s in starts_alpha_deg]
        for a, j in picks:
            lo, hi = bx[j][:2]
            lanes_x.append([min(max(a, lo), hi)])
            lanes_lo.append([lo])
            lanes_hi.append([hi])
            lanes_w.append(w_nom if r == 0 else w_rob)
            lanes_worst.append(float(worst and r == 1))
            kind.append(r)
    f = jnp.result_type(float)
    lanes = (jnp.asarray(lanes_lo, f), jnp.asarray(lanes_hi, f), jnp.asarray(lanes_w, f),
             jnp.asarray(lanes_worst, f))
    conditions = samples._replace(inertia=cond_I, omega0=cond_w)

    @forward_grad
    def loss(x, lane):
        v = robust_objective(conditions, lambda a: polar_torque(magnitude, jnp.deg2rad(a[0])),
                             x, weights=lane[2], t_end=t_end, options=FORWARD)
        # robust_objective's mode is static; the lane's flag picks mean or max.
        return _combine(v.dE, lane[2], lane[3] > 0)

    if progress:
        print(f"  {kind.count(0)} nominal + {kind.count(1)} robust ({mode}) lanes", flush=True)
    run = projected_adam(loss, lanes_x, lambda x, lane: jnp.clip(x, lane[0], lane[1]), lanes,
                         learning_rate=learning_rate, decay=decay, max_steps=max_steps,
                         tol=tol_deg, progress=progress, label="alpha", unit="deg")

    def scored(alpha):
        """(nominal objective, robust objective) at each alpha, inf where infeasible."""
        dE, code = metrics(alpha)
        f_n, f_r = feasible(code)
        rob = np.max(dE[1:], axis=0) if worst else np.mean(dE[1:], axis=0)
        return np.where(f_n, dE[0], np.inf), np.where(f_r, rob, np.inf)

    # Best feasible point per search among the finals and the grid.
    xf = run.x[:, 0]
    f_obj = scored(xf)
    best = []
    for r in (0, 1):
        cand = [(f_obj[r][i], xf[i]) for i in np.flatnonzero(np.asarray(kind) == r)]
        g = np.where(np.isfinite(objective_curves[r]), objective_curves[r], np.inf)
        cand.append((g[int(np.argmin(g))], grid[int(np.argmin(g))]))
        best.append(list(min(cand)))
    # Polish: a derivative-free zoom (7 points, bracket / 3 per round, both searches in one
    # batch) down to boundary_tol_deg. Why: the worst case is a max with kinks where
    # the worst sample changes; there the optimum often sits, and Adam's decaying steps
    # end a few tenths of a degree short (measured: 0.27 deg, 4 % above the kink value).
    # Only feasible improvements are accepted.
    h = 2.0 * learning_rate
    while h > boundary_tol_deg:
        pts = [np.clip(b[1] + np.linspace(-h, h, 7), lo_a, hi_a) for b in best]
        vals = scored(np.concatenate(pts))
        for r in (0, 1):
            v = vals[r][7 * r:7 * (r + 1)]
            i = int(np.argmin(v))
            if v[i] < best[r][0]:
                best[r] = [v[i], pts[r][i]]
        h /= 3.0
    best = [b[1] for b in best]

    b_dE, b_code = metrics(np.asarray(best))

    def design(c):
        T = polar_torque(magnitude, math.radians(best[c]))
        return RobustDesign(
            alpha_deg=float(best[c]), torque=tuple(float(t) for t in T),
            dE_nominal=float(b_dE[0, c]), dE_expected=float(np.mean(b_dE[1:, c])),
            dE_worst=float(np.max(b_dE[1:, c])),
            fast_fraction=float(np.mean(b_code[1:, c] == FAST_RECOVERY)),
            motion_nominal=MOTION_NAMES[int(b_code[0, c])])

    nom, rob = design(0), design(1)
    cross = {"nominal_design_expected": nom.dE_expected - rob.dE_expected,
             "nominal_design_worst": nom.dE_worst - rob.dE_worst,
             "robust_design_nominal": rob.dE_nominal - nom.dE_nominal}
    if progress:
        for name, d in (("nominal", nom), ("robust", rob)):
            print(f"  {name:8s}: alpha = {d.alpha_deg:8.3f} deg, dE nominal / expected / worst"
                  f" = {d.dE_nominal:.4f} / {d.dE_expected:.4f} / {d.dE_worst:.4f} N m, fast "
                  f"in {100 * d.fast_fraction:.0f} % of samples", flush=True)
    return RobustResult(
        mode=mode, magnitude=float(magnitude), nominal=nom, robust=rob, cross_loss=cross,
        nominal_intervals_deg=[(lo, hi) for lo, hi, _, _ in boxes[0]],
        robust_intervals_deg=[(lo, hi) for lo, hi, _, _ in boxes[1]],
        curves=curves, samples=samples.describe(), converged=run.converged, steps=run.steps)
