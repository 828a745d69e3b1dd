"""Robust torque direction: least residual under inertia uncertainty and nutation phase.

The nominal design (:func:`~.residual.residual_search`) assumes the inertias A, B, C and
a pure flat spin exactly. Here the inertias are uncertain (each within +-``spread`` of
nominal) and the spin starts with a small nutation nu of unknown phase; a design is
judged over samples of both (:func:`uncertainty_samples`):

* ``mode="expected"``: the mean of dE_max(inf) [N m] over the samples;
* ``mode="worst"``: the largest dE_max(inf) over the samples;

subject to a fast recovery (classify.py) in EVERY sample (and, by default, for the
nominal craft too). :func:`robust_objective` is the objective as a traceable function,
for any parameter vector x and torque map T = ``torque_of(x)``.

The one robust search is :func:`robust_compass`: K searches side by side, each first
maximising the fraction of its required conditions with a fast recovery, then minimising
its objective, by a derivative-free compass search whose candidates of every round are
judged in one batch of the Taylor engine (:func:`flatspin_jax.batch.grid.grid_evaluation`:
the diffrax evaluator's classes and dE_max(inf) on the same horizon, ~10x faster; the
search needs no gradient). Two parameterisations use it: :func:`robust_thruster` (the
thruster tilt in the mounting cone, over Monte-Carlo samples of all four uncertainties
of design.monte_carlo, ranked as the Monte-Carlo ranks: the design job's robust tilt)
and :func:`robust_search` (the equatorial direction alpha [deg] of T = |T| (cos alpha,
sin alpha, 0), 001 Table 2 convention, alpha < 0 toward -y, beside the nominal optimum,
:class:`RobustResult`). Each starts from the best point of a grid (the basin of the
optimum: dE_max(inf) oscillates in alpha, 001 sec. 5).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..batch.grid import grid_evaluation
from ..physics.body import Spacecraft, h_squared
from ..physics.states import nutated_states
from ..physics.torque import project_to_cone
from ..physics.units import rpm_to_rad_s
from ..recovery.classify import FAST_RECOVERY, MOTION_NAMES, motion_code
from ..recovery.evaluate import as_inertia
from ..recovery.events import recovery_metrics
from .residual import check_alpha_grid, check_magnitude, check_state, polar_torques, runs

__all__ = ["UncertaintySamples", "uncertainty_samples", "RobustValue", "robust_objective",
           "RobustDesign", "RobustResult", "RobustPoint", "judge", "robust_compass",
           "robust_search", "robust_thruster"]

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
    batch = Spacecraft(*(np.ascontiguousarray(inertia[:, j]) for j in range(3)))
    omega0 = nutated_states(batch, H0, np.full(n, math.radians(nutation_deg)), phase)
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
    rule) is the caller's constraint (a projection, a penalty).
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


class RobustPoint(NamedTuple):
    """One point of :func:`robust_compass`: ``x`` (p,), the fraction of the required
    conditions that recover fast (``fraction``), the objective [N m] (mean or max of
    dE_max(inf) over the weighted conditions; inf where a weighted condition does not
    recover), ``dE`` (conditions,), ``fast`` (conditions,) and the motion ``code``
    (conditions,) there."""

    x: np.ndarray
    fraction: float
    objective: float
    dE: np.ndarray
    fast: np.ndarray
    code: np.ndarray


def judge(conditions, torques, weights, required, worst, *, among_fast=False,
          classes_only=False, pad_to=None, program=None):
    """Score the torques [N m], (N, 3) shared by every condition or (c, N, 3) per
    condition, under ``conditions`` = (inertia (c, 3) [kg m^2], omega0 (c, 3) [rad/s],
    t_end [s]) for K searches at once: ``weights`` (K, c), ``required`` (K, c) bool,
    ``worst`` (K,) bool. The objective is over the weighted conditions (inf where one of
    them does not recover), or with ``among_fast`` over those of them that recover fast
    (inf where none does). Returns (fraction (K, N), objective (K, N), the
    :class:`~flatspin_jax.batch.grid.GridEvaluation` (c, N)); one call of the Taylor
    engine (all conditions x torques in one batch). ``classes_only``: the fractions alone
    (the lanes stop at their crossings, grid_evaluation), the objective inf. ``pad_to``:
    the engine runs as for that many torques (its compiled program for that batch size;
    only the real ones are computed). ``program``: None or (cases, lanes) of another
    engine batch (:func:`~flatspin_jax.batch.taylor.tail_program`): a batch of at most
    that many cases runs on that batch's compiled program instead."""
    inertia, omega0, t_end = conditions
    T = np.asarray(torques, float)
    cases = None if pad_to is None else len(inertia) * int(pad_to)
    lanes = None
    if program is not None and (cases or len(inertia) * T.shape[-2]) <= program[0]:
        cases, lanes = program
    ev = grid_evaluation(inertia[:, None, :], omega0[:, None, :], T if T.ndim == 3 else T[None],
                         t_end=t_end, classes_only=classes_only, pad_to=cases, lanes=lanes)
    dE, fast = ev.dE_max_final, ev.fast
    w = np.asarray(weights, float)[:, :, None]
    req = np.asarray(required, bool)[:, :, None]
    frac = np.sum(req & fast[None], axis=1) / np.maximum(np.sum(req, axis=1), 1)
    if among_fast:
        w = w * fast[None]
    finite = np.where(w > 0, np.isfinite(dE)[None], True).all(axis=1) & (np.sum(w, axis=1) > 0)
    dEw = np.where(np.isfinite(dE), dE, 0.0)[None]
    mean = np.sum(w * dEw, axis=1) / np.maximum(np.sum(w, axis=1), 1e-300)
    mx = np.max(np.where(w > 0, dEw, -np.inf), axis=1)
    obj = np.where(np.asarray(worst, bool)[:, None], mx, mean)
    if classes_only:
        obj = np.full_like(obj, np.inf)
    return frac, np.where(finite, obj, np.inf), ev


#: A compass round with at most this many new points is judged as a batch of this many
#: would be (``pad_to``: only the real ones run): x 256 Monte-Carlo samples that stays in
#: the engine's smallest size bucket (batch/taylor.py), which the job's other grids have
#: compiled already; a larger round as a multiple of the compass's moves (one more bucket,
#: shared by every full round; with ``program``, that other batch's).
_COMPASS_SMALL_BATCH = 3


def _point_key(x) -> tuple:
    """A judged point's coordinates as a dict key."""
    return tuple(np.asarray(x, float).round(12).tolist())


def _compass_directions(p: int) -> np.ndarray:
    """The compass's moves in R^p: the 2p axis directions, and for p = 2 the 4 diagonals."""
    eye = np.eye(p)
    return np.concatenate([eye, -eye] + ([np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]],
                                                    float)] if p == 2 else []))


def robust_compass(conditions, torque_of: Callable, project: Callable, starts, weights,
                   required, worst, *, step: float = 2.0, min_step: float = 0.02,
                   fraction_cap=None, among_fast: bool = False,
                   program=None) -> list[RobustPoint]:
    """The robust search (used by the design job and :func:`robust_search`): K searches
    side by side, each maximising first the fraction of its required conditions with a
    fast recovery, then minimising its objective (weighted mean, or max where ``worst``,
    of dE_max(inf) [N m] over the conditions; over those that recover fast with
    ``among_fast``), by a compass search from ``starts`` (K, p):
    the 2p axis neighbours (and, for p = 2, the 4 diagonals) at ``step`` [x units],
    feasible improvements only, the step halved when none improves, down to ``min_step``.
    Candidates are compared by :func:`~.monte_carlo.robustness_keys`: a fraction of at
    least ``fraction_cap`` (K,) (default 1) counts as that cap, so every candidate that
    reaches it is ranked by its objective alone.
    The candidates of all searches that no round has judged before are classified in one
    engine batch per round (:func:`judge` ``classes_only``), and those whose capped fraction
    can match their search's best, the only possible improvements, get their objective in
    a second batch (the choices are those of judging every candidate in full: measured on
    the design job's robust search, half the engine time); a point judged before keeps its
    judgement.
    ``torque_of(xs (N, p))`` gives the torques [N m], (N, 3) or (c, N, 3) per condition
    (as :func:`judge` takes them), and ``project(xs) -> xs`` (the feasible set: a box, a
    cone) acts on numpy rows. ``program``: the rounds' larger batches run on another
    batch's compiled engine program (:func:`judge`).

    Why derivative-free: fast in every sample has no smooth margin cheap enough here,
    and the objective has kinks where a sample changes class or the worst sample changes
    (the worst-case optimum often sits on one, where gradient steps stop short).
    """
    from .monte_carlo import robustness_keys

    x = np.array(project(np.atleast_2d(np.asarray(starts, float))), dtype=float)
    k, p = x.shape
    cap = np.ones(k) if fraction_cap is None else np.broadcast_to(
        np.asarray(fraction_cap, float), (k,))
    dirs = _compass_directions(p)
    frac, obj, ev = judge(conditions, torque_of(x), weights, required, worst,
                          among_fast=among_fast)

    def point(j, xj, fr, ob, ev, col):  # search j's point, as judged (no second solve)
        return RobustPoint(x=xj.copy(), fraction=float(fr), objective=float(ob),
                           dE=ev.dE_max_final[:, col], fast=ev.fast[:, col],
                           code=ev.code[:, col])

    pts = [point(j, x[j], frac[j, j], obj[j, j], ev, j) for j in range(k)]
    best = [robustness_keys(frac[j, j], obj[j, j], cap[j]) for j in range(k)]
    # Every point a search has judged, by its coordinates: after a move along an axis, five
    # of the eight compass neighbours were judged in the round before (three after a
    # diagonal move), and the engine's answer for a case does not depend on the other
    # cases of its batch, so a judged point is not solved again.
    seen = [{_point_key(x[j]): pts[j]} for j in range(k)]
    h = np.full(k, float(step))

    def judge_batch(xs, rows, classes_only):  # one engine batch (_COMPASS_SMALL_BATCH)
        n, d = len(xs), len(dirs)
        small = n <= _COMPASS_SMALL_BATCH
        size = _COMPASS_SMALL_BATCH if small else -(-n // d) * d
        return judge(conditions, torque_of(np.asarray(xs)), weights[rows], required[rows],
                     worst[rows], among_fast=among_fast, classes_only=classes_only,
                     pad_to=size, program=None if small else program)

    while np.any(h >= min_step):
        active = np.flatnonzero(h >= min_step)
        cand = {j: project(x[j] + h[j] * dirs) for j in active}
        todo, owner, queued = [], [], set()
        for r, j in enumerate(active):
            for c in cand[j]:
                if _point_key(c) not in seen[j] and (r, _point_key(c)) not in queued:
                    queued.add((r, _point_key(c)))
                    todo.append(c)
                    owner.append(r)
        if todo:
            # First the classes of every new point (its lanes stop at their crossings, ~10x
            # cheaper), then the objective of those whose capped fraction can match their
            # search's best: only they can be an improvement (a point's fraction does not
            # change and a search's best only gets better, so a point left without its
            # objective never needs it later). The same choices as judging every point.
            frac, obj, ev = judge_batch(todo, active, True)
            cols = np.arange(len(todo))
            rows = np.asarray(owner)
            key_f = -np.minimum(frac[rows, cols], cap[active[rows]])
            need = np.flatnonzero(key_f <= np.array([best[active[r]][0] for r in rows]) + 1e-9)
            full = {}
            if need.size:
                frac2, obj2, ev2 = judge_batch([todo[i] for i in need], active, False)
                full = {int(i): col2 for col2, i in enumerate(need)}
            for col, (c, r) in enumerate(zip(todo, owner, strict=True)):
                j = active[r]
                if col in full:
                    q = full[col]
                    seen[j][_point_key(c)] = point(j, c, frac2[r, q], obj2[r, q], ev2, q)
                else:
                    seen[j][_point_key(c)] = point(j, c, frac[r, col], obj[r, col], ev, col)
        for j in active:
            judged = [seen[j][_point_key(c)] for c in cand[j]]
            key_f, key_o = robustness_keys(np.array([q.fraction for q in judged]),
                                           np.array([q.objective for q in judged]), cap[j])
            # better: a larger (capped) fraction, or the same and a smaller objective
            good = (key_f < best[j][0] - 1e-9) | ((key_f <= best[j][0] + 1e-9)
                                                 & (key_o < best[j][1]))
            if good.any():
                i = int(next(i for i in np.lexsort((key_o, key_f)) if good[i]))
                x[j], best[j] = cand[j][i], (key_f[i], key_o[i])
                pts[j] = judged[i]
            else:
                h[j] /= 2.0
    return pts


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
    step_deg: float = 2.0,
    tol_deg: float = 0.01,
    require_nominal_fast: bool = True,
    t_end: float = 200.0,
    progress: bool = False,
) -> RobustResult:
    """The equatorial direction alpha [deg] at |T| = ``magnitude`` [N m] minimising the
    expected or worst-case dE_max(inf) [N m] over uncertainty samples, subject to a fast
    recovery in every sample, and the nominal optimum for comparison (module docstring).

    ``samples`` default to :func:`uncertainty_samples` (``n_samples``, ``spread``,
    ``nutation_deg``, ``seed``) with the |H| of ``omega0`` [rad/s]. ``starts_alpha_deg``
    (signed alpha, deg, two values: nominal and robust) replaces the best grid points as
    starts. ``require_nominal_fast``: the robust design must also recover fast for the
    nominal craft and state (default; without it the robust optimum at 16 N m, 4 samples
    of 5 % / 1 deg, sat at -64.6 deg, fast in all samples but slow at nominal: the sampled
    feasible set reaches beyond the nominal one). Both optima come from
    :func:`robust_compass` (``step_deg`` down to ``tol_deg``) started at the best
    feasible point of an ``n_alpha`` grid over ``alpha_range_deg``.
    """
    check_magnitude(magnitude)
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")
    lo_a, hi_a = check_alpha_grid(alpha_range_deg, n_alpha)
    w0 = check_state(omega0)
    if samples is None:
        samples = uncertainty_samples(craft, n_samples, spread=spread, nutation_deg=nutation_deg,
                                      seed=seed, H0=float(jnp.sqrt(h_squared(craft, w0))))
    n = len(samples.phase)
    # Conditions: row 0 the nominal craft and state, rows 1..n the samples.
    cond = (np.concatenate([as_inertia(craft)[None], samples.inertia]),
            np.concatenate([np.asarray(w0)[None], samples.omega0]), t_end)
    # Search 0: the nominal optimum (nominal row weighted and required); search 1: the
    # robust one (samples weighted; samples, and by default the nominal row, required).
    weights = np.stack([np.eye(n + 1)[0], np.concatenate([[0.0], np.full(n, 1.0 / n)])])
    required = np.stack([np.eye(n + 1)[0] > 0,
                         np.concatenate([[require_nominal_fast], np.ones(n, bool)])])
    worst = np.array([False, mode == "worst"])

    def torque_of(xs):
        return polar_torques(magnitude, np.asarray(xs)[:, 0])

    def project(xs):
        return np.clip(xs, lo_a, hi_a)

    grid = np.linspace(lo_a, hi_a, n_alpha)
    frac, obj, g = judge(cond, torque_of(grid[:, None]), weights, required, worst)
    g_dE = g.dE_max_final
    fast_nom = g.fast[0]
    fast_rob = frac[1] >= 1.0 - 1e-9
    if progress:
        print(f"  {n} samples, |T| = {magnitude} N m: {int(fast_nom.sum())} nominal-fast and "
              f"{int(fast_rob.sum())} robust-feasible of {n_alpha} grid directions", flush=True)
    if not fast_nom.any():
        raise ValueError(f"no fast-recovery direction at |T| = {magnitude} N m (nominal)")
    if not fast_rob.any():
        raise ValueError(f"no direction at |T| = {magnitude} N m recovers fast in all {n} "
                         "samples; reduce the spread or raise |T|")
    if starts_alpha_deg is None:
        starts = [grid[int(np.argmin(np.where(ok, obj[r], np.inf)))]
                  for r, ok in enumerate((fast_nom, fast_rob))]
    else:
        starts = [float(v) for v in np.broadcast_to(np.asarray(starts_alpha_deg, float), (2,))]
    nom_p, rob_p = robust_compass(cond, torque_of, project, np.asarray(starts)[:, None],
                                  weights, required, worst, step=step_deg, min_step=tol_deg)

    def design(pt):
        a = float(pt.x[0])
        return RobustDesign(
            alpha_deg=a, torque=tuple(float(t) for t in torque_of(pt.x[None])[0]),
            dE_nominal=float(pt.dE[0]), dE_expected=float(np.mean(pt.dE[1:])),
            dE_worst=float(np.max(pt.dE[1:])), fast_fraction=float(np.mean(pt.fast[1:])),
            motion_nominal=MOTION_NAMES[int(pt.code[0])])

    nom, rob = design(nom_p), design(rob_p)
    cross = {"nominal_design_expected": nom.dE_expected - rob.dE_expected,
             "nominal_design_worst": nom.dE_worst - rob.dE_worst,
             "robust_design_nominal": rob.dE_nominal - nom.dE_nominal}
    curves = {
        "alpha_deg": grid,
        "nominal": np.where(fast_nom, g_dE[0], np.nan),
        "expected": np.mean(g_dE[1:], axis=0),
        "worst": np.max(g_dE[1:], axis=0),
        "samples_dE": g_dE[1:],
        "nominal_fast": fast_nom,
        "robust_fast": fast_rob,
    }
    if progress:
        for name, d in (("nominal", nom), ("robust", rob)):
            print(f"  {name:8s}: alpha = {d.alpha_deg:8.3f} deg, dE nominal / expected / worst"
                  f" = {d.dE_nominal:.4f} / {d.dE_expected:.4f} / {d.dE_worst:.4f} N m, fast "
                  f"in {100 * d.fast_fraction:.0f} % of samples", flush=True)
    return RobustResult(
        mode=mode, magnitude=float(magnitude), nominal=nom, robust=rob, cross_loss=cross,
        nominal_intervals_deg=[(float(grid[i]), float(grid[j])) for i, j in runs(fast_nom)],
        robust_intervals_deg=[(float(grid[i]), float(grid[j])) for i, j in runs(fast_rob)],
        curves=curves, samples=samples.describe(), converged=True, steps=0)


@jax.jit
def _cone_projection(tilts, half_angle):
    """:func:`~flatspin_jax.physics.torque.project_to_cone` of tilts (N, 2) onto the disk
    of radius ``half_angle`` (same unit, here deg): one compiled program per batch size
    instead of its formula op by op."""
    return jax.vmap(project_to_cone, in_axes=(0, None))(tilts, half_angle)


def robust_thruster(craft: Spacecraft, omega0, thruster, samples, recommended_tilt_deg, *,
                    t_end=200.0, n_grid: int = 7, step_deg: float = 2.0,
                    tol_deg: float = 0.5, p_tol: float | None = None,
                    share_cases: int | None = None) -> dict:
    """The robust thruster tilt [deg] (the design job's), judged over the Monte-Carlo
    ``samples`` (:class:`~.monte_carlo.MonteCarloSamples`: inertias, nutation amplitude and
    phase, thrust error, misalignment; every tilt under the same samples, so that tilts
    are compared on common random numbers): the largest fraction of the samples with a
    fast recovery that a tilt in the mounting cone reaches, where a fraction within
    ``p_tol`` (default :data:`~.monte_carlo.P_FAST_TOLERANCE`) of the best counts as the
    best, and among those tilts the least mean dE_max(inf) [N m] over the samples that
    recover fast, on the horizon ``t_end`` [s] (the ranking of
    :func:`~.monte_carlo.robustness_keys`, the design job's Monte-Carlo ranking); plus the
    recommended tilt judged under the same samples.

    :func:`robust_compass` (``step_deg`` halved down to ``tol_deg``: P(fast) from a few
    hundred samples does not resolve finer tilts) started at the best point of an
    ``n_grid`` x ``n_grid`` grid over the cone and the recommended tilt (which wins
    ties). Returns {"recommended": RobustPoint, "robust": RobustPoint or None (no tilt
    recovers fast in any sample), "best_fraction", "fraction_cap" (the best fraction of
    the grid - ``p_tol``), "nominal": :class:`~flatspin_jax.batch.grid.GridEvaluation` of
    the robust tilt at the nominal craft and state}; the points' ``dE`` / ``fast`` /
    ``code`` are per sample and their ``objective`` the mean dE_max(inf) over the fast
    samples (inf where none is fast). ``share_cases``: the number of cases of a later
    multi-horizon engine batch (the design job's Monte-Carlo of 10^4 samples): the
    search's larger batches run on that batch's compiled program
    (:func:`~flatspin_jax.batch.taylor.tail_program`, the same lanes as their own), so the
    two share one compilation (cold, one engine compile less on the job's main line).
    """
    from ..batch.taylor import tail_program
    from .monte_carlo import P_FAST_TOLERANCE, robustness_keys, sample_torques
    from .thruster import Placement, cone_deg, cone_grid, placement_directions, placement_torques

    if not all(hasattr(samples, f) for f in ("inertia", "omega0", "thrust_scale", "tilt")):
        raise ValueError("samples must be Monte-Carlo samples (design.monte_carlo."
                         f"monte_carlo_samples), got {type(samples).__name__}")
    p_tol = P_FAST_TOLERANCE if p_tol is None else float(p_tol)
    if not (math.isfinite(p_tol) and 0.0 <= p_tol < 1.0):
        raise ValueError(f"p_tol must be in [0, 1), got {p_tol!r}")
    n = len(samples.thrust_scale)
    # The conditions are the samples alone (the nominal craft is judged once, at the end).
    cond = (samples.inertia, samples.omega0, t_end)
    weights = np.full((1, n), 1.0 / n)
    required = weights > 0
    worst = np.array([False])
    place = Placement(thruster, None)
    cone = cone_deg(thruster)
    position, force = np.asarray(thruster.position), float(thruster.force)

    def torque_of(xs):  # (n samples, N tilts, 3)
        return sample_torques(position, force, placement_directions(place, xs), samples)

    def project(xs):
        return np.asarray(_cone_projection(xs, cone))

    rec = np.asarray(recommended_tilt_deg, float)
    grid = np.concatenate([rec[None], cone_grid(cone, n_grid)])
    # The grid in batches run as a compass round's tilts (``pad_to``): every engine batch
    # of the search then falls in one size bucket, one compilation (a grid of 31 tilts in
    # one batch compiled a bucket of its own: 3-5 s on 2 cores).
    per = len(_compass_directions(2))

    program = None if share_cases is None else tail_program(share_cases)

    def judged(tilts, classes_only):  # in engine batches as for ``per`` tilts
        parts = [judge(cond, torque_of(tilts[i:i + per]), weights, required, worst,
                       among_fast=True, classes_only=classes_only, pad_to=per,
                       program=program)
                 for i in range(0, len(tilts), per)]
        fr, ob = (np.concatenate([q[j] for q in parts], axis=1)[0] for j in (0, 1))
        return fr, ob, parts[0][2]

    # The classes of the whole grid first (the lanes stop at their crossings), then the
    # objective of the tilts that reach the cap (only they can be the start; the
    # recommended tilt's too, for its report): the start of judging every tilt in full.
    frac, _, _ = judged(grid, True)
    best_frac = float(np.max(frac))
    cap = best_frac - p_tol
    obj = np.full(len(grid), np.inf)
    need = np.flatnonzero((frac >= cap - 1e-9) | (np.arange(len(grid)) == 0))
    frac_n, obj[need], g = judged(grid[need], False)
    rec_pt = RobustPoint(x=rec, fraction=float(frac_n[0]), objective=float(obj[0]),
                         dE=g.dE_max_final[:, 0], fast=g.fast[:, 0], code=g.code[:, 0])
    if best_frac <= 0:
        return {"recommended": rec_pt, "robust": None, "best_fraction": best_frac,
                "fraction_cap": cap, "nominal": None}
    key_f, key_o = robustness_keys(frac, obj, cap)
    # lexsort is stable: grid[0], the recommended tilt, wins ties
    start = grid[int(np.lexsort((key_o, key_f))[0])]
    (pt,) = robust_compass(cond, torque_of, project, start[None], weights, required, worst,
                           step=step_deg, min_step=tol_deg, fraction_cap=cap,
                           among_fast=True, program=program)
    nominal = grid_evaluation(craft, omega0, placement_torques(place, pt.x[None]),
                              t_end=t_end).take(0)
    return {"recommended": rec_pt, "robust": pt, "best_fraction": max(best_frac, pt.fraction),
            "fraction_cap": cap, "nominal": nominal}
