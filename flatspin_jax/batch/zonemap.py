"""The zones of motion in the equatorial-torque plane (001 sec. 3, Fig. 2 and Fig. 6).

A craft A < B < C [kg m^2] starts spinning about its major axis z (a pure flat spin
omega0 = (0, 0, Omega0) [rad/s] in the paper) and a constant body-fixed torque
T = (T1, T2, T3) [N m] acts from t = 0. Every torque of a grid (or of a list) is
classified by the batch engine into the motion classes of :mod:`flatspin_jax.recovery.classify`
over 0 <= t <= t_end [s], and the no-recovery class is split as the paper does:

* ``no_recovery_periodic`` - no crossing, *single-axis* torque: T2 = 0 (then T1 < T*) or
  T1 = 0 (any T2), T3 = 0. 001 sec. 3.2 / 3.5a: dE_max (T1 alone) or dE_sep (T2 alone) is
  a first integral and the motion is periodic about z; periodic solutions occur only on
  these axes (the red segment of Fig. 2);
* ``no_recovery_divergent`` - no crossing, off the axes, m2 w3(0) > 0 (the first quadrant
  of Fig. 2 for a spin about +z): the spin-up about z of 001 sec. 3.3 / 3.5c, Fig. 3, in
  which all three rates grow without bound;
* no crossing by ``t_end`` off the axes with m2 w3(0) < 0 (the fourth quadrant) is *not*
  a class: 001 sec. 3.4 / 3.5d proves that a transition always takes place there, only
  later (near the axes it takes > 300 s, 001 Fig. 4b). Those cells alone are run again,
  from t = 0, by the same engine to the cap ``t_cap`` [s] (default :data:`T_CAP` =
  12800 s) and take the class of their crossing by the one rule of
  :func:`flatspin_jax.recovery.classify.motion_code_of`: on the paper craft's maps all
  of them are slow recoveries (a crossing after 200 s follows at least nine nutation
  cycles of ~21 s, hence a second w1 minimum); ``t_sep`` is then past ``t_end``. A cell
  still without a crossing at ``t_cap`` is ``unresolved`` (code 4): counted apart, like
  ``unfinished``, and never a class;
* ``fast_recovery`` / ``slow_recovery`` as in :mod:`flatspin_jax.recovery.classify` (crossing
  before / after the second w1 minimum; 001 sec. 3.4, Table 2);
* ``unfinished`` (code -1) - not a zone: the batch engine stopped the cell before
  ``t_end`` without a crossing (its step budget, :mod:`flatspin_jax.batch.taylor`), so it
  has no class; counted apart and never merged into a zone.

**Horizons.** Every class is decided by ``t_end`` except in the fourth quadrant, where a
cell without a crossing by then runs on to ``t_cap``: a crossing after ``t_end`` there is
a recovery (001 sec. 3.4), while elsewhere a cell without a crossing is periodic (the
axes) or divergent (the first quadrant, 001 sec. 3.3) and running on changes nothing.
:attr:`ZoneResult.extended` marks the cells that ran on to ``t_cap``. With ``out_dir``
their sweep is kept in ``out_dir/extended/`` (resumable like the main folder) and
``out_dir/zones.csv`` lists every cell's zone (columns ``T1,T2,T3,zone,t_sep,horizon``,
``horizon`` = ``t_end`` or ``t_cap`` [s]). ``t_cap=None`` (or ``t_cap <= t_end``) runs
nothing beyond ``t_end``: those cells are then ``unresolved`` at ``t_end``.

**T1 < 0.** The paper's plane is T1 >= 0 (001 sec. 3.1). A torque with T1 < 0 is the
mirror, under the rotation by pi about z, of (-T1, -T2, T3) from (-w1, -w2, w3) (the
Euler equations are invariant, :mod:`flatspin_jax.batch.taylor`), so its zone is that of
its mirror: the engine runs the mirror, and the split below reads the mirrored T2 (for a
flat spin (-10, -10) N m is divergent like (10, 10) N m).

**Size guard.** A grid or list whose arrays would need more than :data:`MAX_CELL_BYTES`
(:data:`BYTES_PER_CELL` per cell: torques, mu, the per-cell results and the CSV rows as
Python objects while ``results.csv`` is written) is refused with a ValueError stating the
estimate, before anything is allocated; split such a study into several folders.

**The residual map** (:func:`residual_map`, :func:`residual_points`): the zones, then
for the fast recoveries the converged dE_max(inf) [N m] with its error bound
(:func:`flatspin_jax.batch.taylor.residual_batch`, the horizon rule of
:mod:`flatspin_jax.recovery.converge`), and on circles |T| = const (001 Fig. 6, Fig. 10,
Table 2) the least dE_max(inf) with a fast recovery (:class:`CircleOptimum`). On the
paper craft: -alpha = 50.80 deg, 1.1251 N m at 16 N m (001 Table 2's least row is 50.5
deg, 1.135 N m), 63.15 deg, 6.7e-4 N m at 20 N m, 74.55 deg, 1.845 N m at 30 N m; none
at 10 N m (below T*, no direction recovers fast).

The normalized plane of 001 sec. 3.1 (and eq. 47) is mu_j = m_j / Omega0^2 [-] with
m_j = T_j / I_j [rad/s^2] and Omega0 = |H0| / C [rad/s] (= w3(0) for a pure flat spin).
The T* point on the T1 axis is the critical minor-axis torque (000 eqs. 25-27, 001
eq. 24): 16.22 N m for the paper craft at 5 rpm.

Units: inertias kg m^2, torques N m, rates rad/s, times s; mu dimensionless.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..physics.body import Spacecraft
from ..physics.units import positive_quantity
from ..recovery.classify import FAST_RECOVERY, MOTION_NAMES, NO_RECOVERY, SLOW_RECOVERY, UNFINISHED

__all__ = [
    "NO_RECOVERY_DIVERGENT", "FAST_RECOVERY", "SLOW_RECOVERY", "NO_RECOVERY_PERIODIC",
    "UNRESOLVED", "UNFINISHED", "ZONE_NAMES", "ZONE_ORDER", "T_CAP", "MAX_CELL_BYTES",
    "BYTES_PER_CELL", "TorqueGrid", "ZoneResult", "ZoneMap",
    "spin_rate", "torque_to_mu", "mu_to_torque", "torque_grid", "t_star", "split_zones",
    "classify_points", "zone_map", "DEFAULT_CIRCLES", "CIRCLE_STEP_DEG", "RESIDUAL_CAP",
    "CircleOptimum", "ResidualResult", "ResidualMap", "circle_arc", "circle_optimum",
    "residual_points", "residual_map", "write_residual_csv",
]

#: Zone codes. 1 and 2 are the motion codes of :mod:`flatspin_jax.recovery.classify`; 0 (the motion
#: code of no_recovery) is kept for its divergent part. ``unresolved`` and ``unfinished`` are
#: not zones (no class is known): counted apart.
NO_RECOVERY_DIVERGENT = NO_RECOVERY
NO_RECOVERY_PERIODIC = 3
UNRESOLVED = 4
ZONE_NAMES = {
    NO_RECOVERY_DIVERGENT: "no_recovery_divergent",
    FAST_RECOVERY: MOTION_NAMES[FAST_RECOVERY],
    SLOW_RECOVERY: MOTION_NAMES[SLOW_RECOVERY],
    NO_RECOVERY_PERIODIC: "no_recovery_periodic",
    UNRESOLVED: "unresolved",
    UNFINISHED: MOTION_NAMES[UNFINISHED],
}
#: Order used in counts, legends and summaries (the two non-zones last).
ZONE_ORDER = (FAST_RECOVERY, SLOW_RECOVERY, NO_RECOVERY_DIVERGENT, NO_RECOVERY_PERIODIC,
              UNRESOLVED, UNFINISHED)

#: Default cap [s] to which the cells without a crossing by ``t_end`` in the fourth
#: quadrant run on (module docstring): 64 x the default 200 s. The paper craft at 5 rpm
#: (001 Fig. 4b: > 300 s near the axes) needs it: the latest crossing is at 12042 s on the
#: 128^2 map and at 6084 s on the 129^2 map (none unresolved, against 10 and 3 at 3200 s);
#: the 256^2 map comes closer to the T1 axis (T2 = -0.157 N m) and keeps 6 of its 1031
#: such cells unresolved at 12800 s. The extra cost is the longest of these lanes, ~5000
#: Taylor steps.
T_CAP = 12800.0

#: Lock-step lanes of the run on to ``t_cap``. Its cells cross anywhere between t_end and
#: t_cap, so the batch takes as many lock-step iterations as its longest cell whatever
#: the width, and a narrow loop costs less per iteration (measured, 2 cores, the 1031
#: cells of the 256^2 map to 12800 s, longest 4943 steps: 0.069 s on 64 lanes, 0.080 s
#: on 128, 0.113 s on the engine's 256).
EXTENSION_LANES = 64

#: Refuse grids and lists above this many bytes of per-cell arrays (module docstring).
MAX_CELL_BYTES = 4 * 2**30
#: Bytes per cell while a map is held and written: torques, mirrored torques and mu
#: (3 x 3 float64 = 72), the engine's per-cell results and zones (~50), and results.csv's
#: rows built as Python lists (3 float objects + a name + 3 more fields, ~280).
BYTES_PER_CELL = 400


def check_size(n_cells: int, what: str) -> None:
    """Raise ValueError if ``n_cells`` cells would need more than :data:`MAX_CELL_BYTES`."""
    need = int(n_cells) * BYTES_PER_CELL
    if need > MAX_CELL_BYTES:
        raise ValueError(
            f"{what}: {int(n_cells):,} cells would need about {need / 2**30:.1f} GiB of "
            f"per-cell arrays ({BYTES_PER_CELL} B per cell), more than the "
            f"{MAX_CELL_BYTES / 2**30:.0f} GiB allowed (zonemap.MAX_CELL_BYTES); use a "
            "coarser grid or split the range")


# -- the normalized plane ----------------------------------------------------------------

def _torque_rows(torques) -> np.ndarray:
    """The torques [N m] as finite (N, 3) float64 rows (T3 = 0 where only (T1, T2) are
    given), N >= 1 and within :func:`check_size`; ValueError otherwise."""
    T = np.atleast_2d(np.asarray(torques, dtype=np.float64))
    if T.ndim != 2 or T.shape[1] not in (2, 3) or T.shape[0] == 0:
        raise ValueError(f"torques must have shape (N, 2) or (N, 3), N >= 1; got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError("torques must be finite")
    check_size(T.shape[0], f"{T.shape[0]} torques")
    if T.shape[1] == 2:
        T = np.concatenate([T, np.zeros((T.shape[0], 1))], axis=1)
    return T


def spin_rate(craft: Spacecraft, omega0) -> float:
    """Omega0 = |H0| / C [rad/s] of an initial state [rad/s] (w3(0) for a pure flat spin)."""
    w = np.asarray(omega0, dtype=np.float64)
    inertia = np.array([float(craft.A), float(craft.B), float(craft.C)])
    return float(np.linalg.norm(inertia * w) / inertia[2])


def torque_to_mu(craft: Spacecraft, omega0, torques) -> np.ndarray:
    """mu_j = T_j / (I_j Omega0^2) [-] (001 sec. 3.1, eq. 47) of torques [N m], shape (..., k)
    with k = 2 (T1, T2) or 3."""
    T = np.asarray(torques, dtype=np.float64)
    inertia = np.array([float(craft.A), float(craft.B), float(craft.C)])[: T.shape[-1]]
    return T / (inertia * spin_rate(craft, omega0) ** 2)


def mu_to_torque(craft: Spacecraft, omega0, mu) -> np.ndarray:
    """Torques T_j = I_j Omega0^2 mu_j [N m] of normalized torques mu (..., 2 or 3); the
    inverse of :func:`torque_to_mu`."""
    mu = np.asarray(mu, dtype=np.float64)
    inertia = np.array([float(craft.A), float(craft.B), float(craft.C)])[: mu.shape[-1]]
    return mu * inertia * spin_rate(craft, omega0) ** 2


class TorqueGrid(NamedTuple):
    """``t1`` (n1,), ``t2`` (n2,) [N m] and ``torques`` (n1 n2, 3) [N m], cell (i, j) at row
    i n2 + j, T3 = 0."""

    t1: np.ndarray
    t2: np.ndarray
    torques: np.ndarray


def torque_grid(t1_range, t2_range, n1: int, n2: int) -> TorqueGrid:
    """An n1 x n2 grid of equatorial torques [N m], both ends of each range included."""
    n1, n2 = int(n1), int(n2)
    if n1 < 2 or n2 < 2:
        raise ValueError(f"grid needs >= 2 points per axis, got {n1} x {n2}")
    check_size(n1 * n2, f"grid {n1} x {n2}")
    for name, (lo, hi) in (("t1_range", t1_range), ("t2_range", t2_range)):
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"{name} needs finite LO < HI, got ({lo}, {hi})")
    t1 = np.linspace(float(t1_range[0]), float(t1_range[1]), n1)
    t2 = np.linspace(float(t2_range[0]), float(t2_range[1]), n2)
    g1, g2 = np.meshgrid(t1, t2, indexing="ij")
    torques = np.stack([g1.ravel(), g2.ravel(), np.zeros(g1.size)], axis=1)
    return TorqueGrid(t1, t2, torques)


def t_star(craft: Spacecraft, omega0) -> float:
    """Critical torque T* [N m] on the T1 axis (001 eq. 24, 000 eqs. 25-27): the closed form
    :func:`~flatspin_jax.analytic.equatorial.T1_star_flat` for a pure flat spin, else
    :func:`~flatspin_jax.analytic.minor_axis.critical_torque`."""
    from ..analytic import equatorial, minor_axis

    w = np.asarray(omega0, dtype=np.float64)
    if w[0] == 0 and w[1] == 0:
        return float(equatorial.T1_star_flat(craft, abs(float(w[2]))))
    return float(minor_axis.critical_torque(craft, w)[0])


def split_zones(motion, torques, omega0) -> np.ndarray:
    """Zone codes (module docstring) from motion codes (N,) and torques (N, 3) [N m].

    Rows with T1 < 0 are split as their mirror (-T1, -T2, T3) (module docstring); an
    ``unfinished`` motion stays ``unfinished``; no crossing in the fourth quadrant is
    ``unresolved`` (at the horizon of ``motion``: :func:`classify_points` runs those cells
    on to ``t_cap`` first)."""
    motion = np.asarray(motion)
    T = np.asarray(torques, dtype=np.float64)
    w3 = float(np.asarray(omega0, dtype=np.float64)[2])
    none = motion == NO_RECOVERY
    single = (T[:, 2] == 0) & ((T[:, 0] == 0) | (T[:, 1] == 0))
    # The mirror keeps w3 and flips T2 with T1.
    t2 = np.where(T[:, 0] < 0, -T[:, 1], T[:, 1])
    spin_up = t2 * w3 > 0
    zone = motion.astype(np.int32).copy()
    zone[none & single] = NO_RECOVERY_PERIODIC
    zone[none & ~single & spin_up] = NO_RECOVERY_DIVERGENT
    zone[none & ~single & ~spin_up] = UNRESOLVED
    return zone


def _counts(zone) -> dict:
    zone = np.asarray(zone).ravel()
    return {ZONE_NAMES[z]: int(np.sum(zone == z)) for z in ZONE_ORDER}


# -- the engine --------------------------------------------------------------------------


def _engine(craft, omega0, torques, *, t_end, out_dir=None, resume=True, progress=False,
            dtype=None, tol=None, settings=None, max_steps=None, lanes=None) -> dict:
    """The one adapter to the batch engine :func:`flatspin_jax.batch.sweep.run_sweep`.

    The torques go as they are (the engine pads each batch to its size bucket itself, so
    short lists share one compilation), and with ``out_dir`` the folder's chunk files,
    ``results.csv`` and ``settings.json`` hold exactly these cells and a rerun resumes.
    Returns numpy arrays motion, t_sep, n_steps, ok and the seconds compile_s, elapsed_s
    of the call."""
    from .sweep import run_sweep

    torques = np.asarray(torques, dtype=np.float64)
    kw = {} if max_steps is None else {"max_steps": max_steps}
    # The map reports neither w1 minimum: they are not located (the crossings alone
    # are refined; the 256^2 map: 45 310 records instead of 104 407).
    r = run_sweep(craft, omega0, torques, t_end=t_end, out_dir=out_dir, resume=resume,
                  progress=progress, dtype=dtype, tol=tol, settings=settings, lanes=lanes,
                  minima_times=False, **kw)
    return dict(motion=np.asarray(r.motion), t_sep=np.asarray(r.t_sep),
                n_steps=np.asarray(r.n_steps), ok=np.asarray(r.ok),
                compile_s=float(r.compile_s), elapsed_s=float(r.elapsed_s))


# -- results -----------------------------------------------------------------------------


@dataclass
class ZoneResult:
    """Zones of a list of torques: ``torques`` (N, 3) [N m], ``zone`` (N,) zone codes,
    ``motion`` (N,) motion codes, ``t_sep`` (N,) [s] (NaN without a crossing),
    ``n_steps``, ``ok`` (False: ``unfinished``, zone and motion -1); ``mu`` (N, 3)
    normalized torques [-]; ``T_star`` [N m],
    ``Omega0`` [rad/s]; ``t_end`` [s] the horizon of the classes; ``t_cap`` [s] the
    horizon of the cells that ran on (None: none did) and ``extended`` (N,) those cells
    (module docstring; their ``motion``, ``t_sep``, ``n_steps`` and ``ok`` are those of
    the run to ``t_cap``); ``compile_s``, ``elapsed_s`` [s] of the engine calls together."""

    torques: np.ndarray
    zone: np.ndarray
    motion: np.ndarray
    t_sep: np.ndarray
    n_steps: np.ndarray
    ok: np.ndarray
    mu: np.ndarray
    T_star: float
    Omega0: float
    t_end: float
    compile_s: float
    elapsed_s: float
    settings: dict = field(default_factory=dict)
    t_cap: float | None = None
    extended: np.ndarray | None = None

    def counts(self) -> dict:
        """Cells per zone name (``unresolved`` and ``unfinished`` among them, counted apart
        from the zones)."""
        return _counts(self.zone)

    def horizon(self) -> np.ndarray:
        """(N,) [s]: the horizon each cell ran to (``t_end``, or ``t_cap`` if extended)."""
        ext = np.zeros(self.zone.shape, bool) if self.extended is None else self.extended
        return np.where(ext, np.nan if self.t_cap is None else self.t_cap, self.t_end)

    def names(self) -> list[str]:
        return [ZONE_NAMES[int(z)] for z in self.zone]


@dataclass
class ZoneMap(ZoneResult):
    """A :class:`ZoneResult` on a grid: ``t1`` (n1,), ``t2`` (n2,) [N m]; :meth:`grid`
    reshapes a per-cell array to (n1, n2) (T1 along the first axis)."""

    t1: np.ndarray = None
    t2: np.ndarray = None

    def grid(self, values=None) -> np.ndarray:
        values = self.zone if values is None else values
        return np.asarray(values).reshape(self.t1.size, self.t2.size)


def _settings(craft, omega0, t_end, extra) -> dict:
    return {"inertia": [float(craft.A), float(craft.B), float(craft.C)],
            "omega0": [float(x) for x in np.asarray(omega0)], "t_end": float(t_end), **extra}


def _check_cap(t_cap, t_end):
    if t_cap is None:
        return None
    cap = positive_quantity(t_cap, "t_cap (or None)", "s")
    return cap if cap > t_end else None


def _write_zones_csv(path, r: ZoneResult):
    """``zones.csv``: every cell's zone by name, t_sep [s] (nan: no crossing) and the
    horizon it ran to [s]."""
    tmp = path + f".tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write("T1,T2,T3,zone,t_sep,horizon\n")
        for T, name, ts, h in zip(r.torques.tolist(), r.names(), r.t_sep.tolist(),
                                  r.horizon().tolist(), strict=True):
            f.write(f"{T[0]!r},{T[1]!r},{T[2]!r},{name},{ts!r},{h!r}\n")
    os.replace(tmp, path)


def classify_points(craft: Spacecraft, omega0, torques, *, t_end: float = 200.0,
                    t_cap: float | None = T_CAP, out_dir=None, resume: bool = True,
                    progress: bool = False, dtype=None, tol=None,
                    settings: dict | None = None,
                    max_steps: int | None = None) -> ZoneResult:
    """Zones of a list of torques [N m] (shape (N, 2) or (N, 3); T3 = 0 if absent) from
    ``omega0`` [rad/s] over 0 <= t <= ``t_end`` [s], in input order (001 sec. 3); rows
    with T1 < 0 as their mirror (module docstring). The cells without a crossing by
    ``t_end`` in the fourth quadrant run on to ``t_cap`` [s] (module docstring: they
    recover later, 001 sec. 3.4; None: not run on). ``max_steps``: the Taylor-step budget
    per cell (None: the engine's default); a cell that spends it is ``unfinished``."""
    T = _torque_rows(torques)
    if not (math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end must be positive [s], got {t_end}")
    cap = _check_cap(t_cap, t_end)
    r = _engine(craft, omega0, T, t_end=t_end, out_dir=out_dir, resume=resume,
                progress=progress, dtype=dtype, tol=tol, settings=settings,
                max_steps=max_steps)
    zone = split_zones(r["motion"], T, omega0)
    extended = (zone == UNRESOLVED) if cap is not None else np.zeros(zone.shape, bool)
    compile_s, elapsed_s = r["compile_s"], r["elapsed_s"]
    if extended.any():
        # The same engine from t = 0: its first t_end seconds are the run above, so only
        # the crossing (if any) after t_end is new; the rule then counts every w1 minimum
        # before it.
        idx = np.nonzero(extended)[0]
        sub = None if out_dir is None else os.path.join(os.fspath(out_dir), "extended")
        e = _engine(craft, omega0, T[idx], t_end=cap, out_dir=sub, resume=resume,
                    progress=progress, dtype=dtype, tol=tol,
                    settings={"extends": settings or {}, "map_t_end": float(t_end)},
                    max_steps=max_steps, lanes=EXTENSION_LANES)
        for k in ("motion", "t_sep", "n_steps", "ok"):
            r[k] = r[k].copy()
            r[k][idx] = e[k]
        zone = split_zones(r["motion"], T, omega0)
        compile_s += e["compile_s"]
        elapsed_s += e["elapsed_s"]
    st = _settings(craft, omega0, t_end, settings or {})
    st["t_cap"] = cap
    res = ZoneResult(torques=T, zone=zone, motion=r["motion"],
                     t_sep=r["t_sep"], n_steps=r["n_steps"], ok=r["ok"],
                     mu=torque_to_mu(craft, omega0, T), T_star=t_star(craft, omega0),
                     Omega0=spin_rate(craft, omega0), t_end=float(t_end),
                     compile_s=compile_s, elapsed_s=elapsed_s, settings=st, t_cap=cap,
                     extended=extended)
    if out_dir is not None:
        import jax

        if jax.process_index() == 0:  # with several processes, process 0 writes it
            _write_zones_csv(os.path.join(os.fspath(out_dir), "zones.csv"), res)
    return res


def zone_map(craft: Spacecraft, omega0, *, t1_range=(1.0, 40.0), t2_range=(-40.0, 40.0),
             grid=(128, 128), t_end: float = 200.0, t_cap: float | None = T_CAP,
             out_dir=None, resume: bool = True, progress: bool = False, dtype=None,
             tol=None, max_steps: int | None = None) -> ZoneMap:
    """The zone map of 001 Fig. 2 on a (T1, T2) grid [N m] (``grid`` = n or (n1, n2)),
    T1 > 0 as in the paper (001 sec. 3.1), T3 = 0, horizon ``t_end`` [s]; the fourth
    quadrant's cells without a crossing by ``t_end`` run on to ``t_cap`` [s]
    (:func:`classify_points`)."""
    n1, n2 = (grid, grid) if np.ndim(grid) == 0 else grid
    if not float(t1_range[0]) > 0:
        raise ValueError(f"t1_range must be positive (001 sec. 3.1: T1 > 0), got {t1_range}")
    g = torque_grid(t1_range, t2_range, n1, n2)
    extra = {"grid": [int(n1), int(n2)], "t1_range": [float(x) for x in t1_range],
             "t2_range": [float(x) for x in t2_range]}
    r = classify_points(craft, omega0, g.torques, t_end=t_end, t_cap=t_cap, out_dir=out_dir,
                        resume=resume, progress=progress, dtype=dtype, tol=tol, settings=extra,
                        max_steps=max_steps)
    return ZoneMap(**{k: getattr(r, k) for k in ZoneResult.__dataclass_fields__},
                   t1=g.t1, t2=g.t2)


# -- the residual map --------------------------------------------------------------------

#: |T| [N m] of the circles of 001 Fig. 6 / Figs. 10 drawn on the maps (20 and 30 N m of
#: Fig. 6, 16 N m of Table 2 and Fig. 10b, 10 N m below T*); those that cross the grid are
#: sampled for the per-circle optimum.
DEFAULT_CIRCLES = (10.0, 16.0, 20.0, 30.0)
#: Step [deg] of the directions sampled on each circle. Near the optima of the paper craft
#: dE_max(inf) is a parabola in alpha of curvature ~0.1 N m / deg^2 (measured on this
#: lattice: at 16 N m 1.12510 N m at -alpha = 50.80 deg, 1.12984 at 50.50; at 20 N m
#: 9.24e-4, 6.66e-4, 6.84e-4 N m at 63.20, 63.15, 63.10), so the best lattice point is at
#: most half a step, 0.025 deg, from the minimum and within 0.1 / 2 x 0.025^2 = 3e-5 N m
#: of its value: below the absolute tolerance of the residual itself (atol = 1e-4 N m).
#: A local refinement (parabola, golden section) would not improve the value beyond what
#: the estimate resolves, and on the engine it costs a compilation of its own (one per
#: batch size).
CIRCLE_STEP_DEG = 0.05
#: Default cap [s] of the residual's growing horizon (residual_batch's t_cap: t_end x 2^4).
RESIDUAL_CAP = 3200.0


def circle_arc(magnitude: float, t1_range, t2_range, step_deg: float = CIRCLE_STEP_DEG):
    """Directions alpha [deg] of T = |T| (cos alpha, sin alpha, 0) (001 Table 2 convention,
    alpha < 0 toward -y) on the lattice alpha = k ``step_deg`` (k integer, so that e.g.
    -50.80 deg is a sample) whose torque lies in the rectangle ``t1_range`` x
    ``t2_range`` [N m] with T1 > 0 (-90 < alpha < 90 deg). Empty if the circle of radius
    ``magnitude`` [N m] misses the rectangle."""
    r = float(magnitude)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"circle magnitude must be a positive number [N m], got {magnitude!r}")
    step = float(step_deg)
    if not (math.isfinite(step) and 0 < step <= 10):
        raise ValueError(f"circle step must be in (0, 10] deg, got {step_deg!r}")
    k_max = int(math.floor(90.0 / step - 1e-9))
    a = np.round(np.arange(-k_max, k_max + 1) * step, 10)
    t1, t2 = r * np.cos(np.radians(a)), r * np.sin(np.radians(a))
    # A sample on the rectangle's edge (rounding of cos/sin) is kept.
    eps = 1e-12 * max(1.0, r)
    inside = ((t1 >= float(t1_range[0]) - eps) & (t1 <= float(t1_range[1]) + eps)
              & (t2 >= float(t2_range[0]) - eps) & (t2 <= float(t2_range[1]) + eps) & (t1 > 0))
    return a[inside]


@dataclass
class CircleOptimum:
    """The least dE_max(inf) with a fast recovery on the circle |T| = ``magnitude`` [N m]
    (among the ``n_samples`` directions of :func:`circle_arc`, ``alpha_range_deg`` the arc
    sampled, ``step_deg`` apart; ``n_fast`` of them recover fast). Converged samples (both
    error bounds met) are preferred; ``converged`` says which kind won. ``alpha_deg`` [deg],
    ``torque`` (3,) [N m], ``dE_max_final`` and its bound ``dE_max_final_bound`` [N m],
    ``t_sep`` [s], ``t_end_used`` [s] the horizon of the estimate. All NaN (and
    ``converged`` False) if no sample recovers fast. ``alpha_deg``, ``dE_max_final`` and
    ``motion`` (codes) of every sample are kept as ``samples``."""

    magnitude: float
    alpha_deg: float
    torque: tuple
    dE_max_final: float
    dE_max_final_bound: float
    t_sep: float
    t_end_used: float
    converged: bool
    n_samples: int
    n_fast: int
    alpha_range_deg: tuple
    step_deg: float
    samples: dict = field(default_factory=dict, repr=False)

    def as_dict(self) -> dict:
        """JSON-ready (NaN -> None): magnitude, alpha_deg, torque, dE_max_final,
        dE_max_final_bound, t_sep, t_end_used, converged, n_samples, n_fast,
        alpha_range_deg, step_deg."""
        def num(x):
            x = float(x)
            return x if math.isfinite(x) else None

        return {"magnitude": num(self.magnitude), "alpha_deg": num(self.alpha_deg),
                "torque": [num(x) for x in self.torque],
                "dE_max_final": num(self.dE_max_final),
                "dE_max_final_bound": num(self.dE_max_final_bound), "t_sep": num(self.t_sep),
                "t_end_used": num(self.t_end_used), "converged": bool(self.converged),
                "n_samples": int(self.n_samples), "n_fast": int(self.n_fast),
                "alpha_range_deg": [num(x) for x in self.alpha_range_deg],
                "step_deg": float(self.step_deg)}


@dataclass
class ResidualResult(ZoneResult):
    """A :class:`ZoneResult` with the converged residual of every fast recovery (the tail
    of :func:`flatspin_jax.batch.taylor.residual_batch`): ``dE_max_final`` = dE_max(inf)
    [N m] and its error bound ``dE_max_final_bound`` [N m], ``t_s`` [s], ``t_end_used``
    [s] the horizon of the estimate, ``converged`` (both bounds met by the cap
    ``residual_cap`` [s]). NaN (``converged`` False) in every other cell: no recovery,
    and slow recoveries too - their residual is lower but the recovery comes late (001
    Table 2 row 70), it is no design value, and their late crossings need the longest
    tails. ``engine_s`` [s] the residual pass, its compilation included; ``elapsed_s``
    the whole call and ``compile_s`` every compilation in it."""

    dE_max_final: np.ndarray = None
    dE_max_final_bound: np.ndarray = None
    t_s: np.ndarray = None
    t_end_used: np.ndarray = None
    converged: np.ndarray = None
    residual_cap: float = RESIDUAL_CAP
    engine_s: float = math.nan

    @property
    def fast(self) -> np.ndarray:
        """(N,) cells that recover fast."""
        return self.zone == FAST_RECOVERY

    def summary(self) -> dict:
        """dE_max(inf) over the fast cells [N m]: ``n_fast``, ``n_converged`` (of them),
        ``min``, ``median``, ``max``, ``max_bound`` (None if no fast cell), and where the
        least lies (``argmin_torque`` [N m])."""
        f = self.fast & np.isfinite(self.dE_max_final)
        out = {"n_fast": int(np.sum(self.fast)), "n_converged": int(np.sum(f & self.converged))}
        if not f.any():
            return {**out, "min": None, "median": None, "max": None, "max_bound": None,
                    "argmin_torque": None}
        d = self.dE_max_final[f]
        i = int(np.flatnonzero(f)[np.argmin(d)])
        return {**out, "min": float(d.min()), "median": float(np.median(d)),
                "max": float(d.max()),
                "max_bound": float(np.nanmax(self.dE_max_final_bound[f])),
                "argmin_torque": [float(x) for x in self.torques[i]]}


@dataclass
class ResidualMap(ResidualResult):
    """A :class:`ResidualResult` on a grid (``t1`` (n1,), ``t2`` (n2,) [N m], :meth:`grid`
    as :class:`ZoneMap`) with the per-circle optima ``optima`` (a list of
    :class:`CircleOptimum`, one per circle of ``circles`` [N m] that crosses the grid)."""

    t1: np.ndarray = None
    t2: np.ndarray = None
    circles: tuple = ()
    optima: list = field(default_factory=list)

    def grid(self, values=None) -> np.ndarray:
        values = self.zone if values is None else values
        return np.asarray(values).reshape(self.t1.size, self.t2.size)


def write_residual_csv(path, r: ResidualResult):
    """``residual.csv``: per cell T1, T2, T3 [N m], the zone by name, t_sep [s],
    dE_max(inf) and its bound [N m], t_s [s], the residual's horizon t_end_used [s] and
    converged (1 or 0); ``nan`` where an event did not occur."""
    tmp = os.fspath(path) + f".tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write("T1,T2,T3,zone,t_sep,dE_max_final,dE_max_final_bound,t_s,t_end_used,"
                "converged\n")
        for i, (T, name) in enumerate(zip(r.torques.tolist(), r.names(), strict=True)):
            vals = (r.t_sep[i], r.dE_max_final[i], r.dE_max_final_bound[i], r.t_s[i],
                    r.t_end_used[i])
            f.write(f"{T[0]!r},{T[1]!r},{T[2]!r},{name},"
                    + ",".join(repr(float(v)) for v in vals)
                    + f",{int(bool(r.converged[i]))}\n")
    os.replace(tmp, path)


def _residual_pass(craft, omega0, T, *, t_end, residual_cap, rtol, atol, dtype, tol,
                   max_steps):
    """One residual_batch pass over the rows of ``T`` (N, 3) [N m] with the classes of
    ``t_end`` (crossing_by = t_end; the engine pads the batch to its size bucket, so
    nearby sizes share a compilation). Returns (dict of numpy arrays of the N rows,
    seconds)."""
    import time

    from .taylor import residual_batch

    kw = {} if max_steps is None else {"max_steps": int(max_steps)}
    t0 = time.perf_counter()
    r = residual_batch(craft, omega0, T, t_end=t_end, t_cap=residual_cap, rtol=rtol,
                       atol=atol, crossing_by=t_end, dtype=dtype, tol=tol, **kw)
    out = {f: np.asarray(getattr(r, f)) for f in _RESIDUAL_FIELDS}
    return out, time.perf_counter() - t0


_RESIDUAL_FIELDS = ("motion", "t_sep", "dE_max_final", "dE_max_final_bound", "t_s",
                    "t_end_used", "converged")


def _check_residual_options(t_end, residual_cap, rtol, atol):
    if not (math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end must be positive [s], got {t_end}")
    cap = float(residual_cap)
    ratio = cap / t_end if math.isfinite(cap) and cap > 0 else math.nan
    k = round(math.log2(ratio)) if ratio >= 1 else -1
    if k < 0 or t_end * 2.0**k != cap:
        raise ValueError(f"residual_cap must be t_end = {t_end:g} s times a power of two (the "
                         f"horizons t_end, 2 t_end, ...), got {residual_cap!r}")
    if not (isinstance(rtol, (int, float)) and 0 < rtol < 1):
        raise ValueError(f"rtol must be in (0, 1), got {rtol!r}")
    if not (isinstance(atol, (int, float)) and math.isfinite(atol) and atol > 0):
        raise ValueError(f"atol must be positive [N m], got {atol!r}")
    return cap


def _residual_cells(craft, omega0, T, extra, *, t_end, t_cap, residual_cap, rtol, atol,
                    dtype, tol, max_steps, settings, out_dir=None, progress=False,
                    residual_settings=None):
    """Zones of the cells ``T`` (N, 3) [N m] (:func:`classify_points`: the zone map, its
    run-on and its folder ``out_dir``), the classes of the ``extra`` rows (M, 3) (circle
    samples, at ``t_end``), then one residual pass over the fast recoveries of both.
    Returns (ResidualResult, dict of the extra rows' arrays or None)."""
    import time

    from .sweep import compile_seconds

    c0, t0 = compile_seconds(), time.perf_counter()
    z = classify_points(craft, omega0, T, t_end=t_end, t_cap=t_cap, out_dir=out_dir,
                        progress=progress, dtype=dtype, tol=tol, settings=settings,
                        max_steps=max_steps)
    n = T.shape[0]
    fast = z.zone == FAST_RECOVERY
    rows = [T[fast]]
    if extra is not None and len(extra):
        e = _engine(craft, omega0, extra, t_end=t_end, dtype=dtype, tol=tol,
                    max_steps=max_steps)
        e_fast = e["motion"] == FAST_RECOVERY
        rows.append(extra[e_fast])
    rows = np.concatenate(rows)
    nan = np.full(n + (0 if extra is None else len(extra)), np.nan)
    got = {f: nan.copy() for f in _RESIDUAL_FIELDS}
    got["converged"] = np.zeros(nan.shape, bool)
    got["motion"] = np.concatenate([z.motion, [] if extra is None else e["motion"]])
    got["t_sep"] = np.concatenate([z.t_sep, [] if extra is None else e["t_sep"]])
    engine_s = 0.0
    if rows.shape[0]:
        res, engine_s = _residual_pass(craft, omega0, rows, t_end=t_end,
                                       residual_cap=residual_cap, rtol=rtol, atol=atol,
                                       dtype=dtype, tol=tol, max_steps=max_steps)
        idx = np.flatnonzero(np.concatenate([fast, [] if extra is None else e_fast]))
        # Where the two passes disagree on the class (the tail's lanes clip their steps at
        # the window samples, so a near-degenerate event may fall the other way) the
        # residual is withheld: the value belongs to the class the map shows.
        agree = res["motion"] == FAST_RECOVERY
        for f in ("dE_max_final", "dE_max_final_bound", "t_s", "t_end_used", "converged"):
            got[f][idx[agree]] = res[f][agree]
    # The zone sweep's settings are the zone map's (so that its folder is that of
    # zone_map); the residual's own are added to the result's only.
    st = dict(z.settings)
    st.update(residual_cap=float(residual_cap), rtol=float(rtol), atol=float(atol),
              **(residual_settings or {}))
    out = ResidualResult(
        **{k: getattr(z, k) for k in ZoneResult.__dataclass_fields__ if k not in
           ("compile_s", "elapsed_s", "settings")},
        compile_s=compile_seconds() - c0, elapsed_s=time.perf_counter() - t0, settings=st,
        dE_max_final=got["dE_max_final"][:n], dE_max_final_bound=got["dE_max_final_bound"][:n],
        t_s=got["t_s"][:n], t_end_used=got["t_end_used"][:n],
        converged=got["converged"][:n].astype(bool), residual_cap=float(residual_cap),
        engine_s=engine_s)
    rest = None if extra is None else {f: v[n:] for f, v in got.items()}
    return out, rest


def circle_optimum(magnitude: float, alpha_deg, samples: dict, step_deg: float) -> CircleOptimum:
    """The :class:`CircleOptimum` of the samples ``alpha_deg`` (M,) [deg] at |T| =
    ``magnitude`` [N m], ``samples`` their engine results (arrays ``motion``, ``t_sep``,
    ``dE_max_final``, ``dE_max_final_bound``, ``t_end_used``, ``converged``)."""
    a = np.asarray(alpha_deg, dtype=np.float64)
    motion = np.asarray(samples["motion"])
    dE = np.asarray(samples["dE_max_final"], dtype=np.float64)
    conv = np.asarray(samples["converged"], bool)
    fast = (motion == FAST_RECOVERY) & np.isfinite(dE)
    pool = fast & conv if (fast & conv).any() else fast
    span = (float(a.min()), float(a.max())) if a.size else (math.nan, math.nan)
    kept = {"alpha_deg": a, "dE_max_final": dE, "motion": motion}
    if not pool.any():
        nan = math.nan
        return CircleOptimum(float(magnitude), nan, (nan, nan, nan), nan, nan, nan, nan, False,
                             int(a.size), int(fast.sum()), span, float(step_deg), kept)
    i = int(np.flatnonzero(pool)[np.argmin(dE[pool])])
    r, th = float(magnitude), math.radians(float(a[i]))
    return CircleOptimum(
        magnitude=r, alpha_deg=float(a[i]), torque=(r * math.cos(th), r * math.sin(th), 0.0),
        dE_max_final=float(dE[i]),
        dE_max_final_bound=float(np.asarray(samples["dE_max_final_bound"])[i]),
        t_sep=float(np.asarray(samples["t_sep"])[i]),
        t_end_used=float(np.asarray(samples["t_end_used"])[i]), converged=bool(conv[i]),
        n_samples=int(a.size), n_fast=int(fast.sum()), alpha_range_deg=span,
        step_deg=float(step_deg), samples=kept)


def residual_points(craft: Spacecraft, omega0, torques, *, t_end: float = 200.0,
                    t_cap: float | None = T_CAP, residual_cap: float = RESIDUAL_CAP,
                    rtol: float = 1e-3, atol: float = 1e-4, out_dir=None,
                    progress: bool = False, dtype=None, tol=None,
                    max_steps: int | None = None,
                    settings: dict | None = None) -> ResidualResult:
    """Zones and, for the fast recoveries, the converged dE_max(inf) [N m] with its bound
    of a list of torques (N, 2) or (N, 3) [N m]: first :func:`classify_points` (horizon
    ``t_end`` [s], fourth-quadrant cells without a crossing run on to ``t_cap`` [s],
    ``out_dir`` its resumable sweep), then one pass of
    :func:`flatspin_jax.batch.taylor.residual_batch` over the fast cells alone
    (``crossing_by = t_end``; horizons t_end, 2 t_end, ... up to ``residual_cap`` [s]
    until the bounds meet max(``rtol`` |dE|, ``atol`` [N m]), the rule of
    :func:`flatspin_jax.recovery.converge.evaluate_converged`). Classifying first is
    cheaper than one residual pass over every cell: on a 48^2 map with its four circles
    (16140 cases, 2 cores) the classes took 0.4 s and the residual of the 6942 fast cases
    44 s, against 80 s for the residual pass over all of them (the divergent cells'
    rates grow all the way to t_end, and the tail samples their windows). Rows with T1 <
    0 run as their mirror (module docstring; E and H^2, hence dE_max, are those of the
    original). ``max_steps``: the Taylor-step budget per cell of both passes (None: each
    engine's default)."""
    T = _torque_rows(torques)
    t_end = float(t_end)
    residual_cap = _check_residual_options(t_end, residual_cap, rtol, atol)
    out, _ = _residual_cells(craft, omega0, T, None, t_end=t_end, t_cap=t_cap,
                             residual_cap=residual_cap, rtol=rtol, atol=atol, dtype=dtype,
                             tol=tol, max_steps=max_steps, settings=settings,
                             out_dir=out_dir, progress=progress)
    return out


def residual_map(craft: Spacecraft, omega0, *, t1_range=(1.0, 40.0), t2_range=(-40.0, 40.0),
                 grid=(128, 128), circles=DEFAULT_CIRCLES,
                 circle_step_deg: float = CIRCLE_STEP_DEG, t_end: float = 200.0,
                 t_cap: float | None = T_CAP, residual_cap: float = RESIDUAL_CAP,
                 rtol: float = 1e-3, atol: float = 1e-4, out_dir=None,
                 progress: bool = False, dtype=None, tol=None,
                 max_steps: int | None = None) -> ResidualMap:
    """The residual map: the zone map of :func:`zone_map` (001 Fig. 2, same grid, horizon
    ``t_end`` [s] and run-on cap ``t_cap`` [s]) with every cell's converged dE_max(inf)
    [N m], its error bound and t_sep [s] (:func:`residual_points`), and for each circle
    |T| = ``circles`` [N m] (001 Fig. 6, Fig. 10, Table 2) that crosses the grid the least
    dE_max(inf) with a fast recovery on it (:class:`CircleOptimum`), from the directions
    of :func:`circle_arc` every ``circle_step_deg`` [deg] inside the grid's rectangle
    (:data:`CIRCLE_STEP_DEG`: why no refinement follows). The fast cells and the fast
    circle samples share one residual pass (one compilation for its batch size);
    ``out_dir`` keeps the zone map's resumable sweep (:func:`zone_map`), not the
    residuals."""
    n1, n2 = (grid, grid) if np.ndim(grid) == 0 else grid
    if not float(t1_range[0]) > 0:
        raise ValueError(f"t1_range must be positive (001 sec. 3.1: T1 > 0), got {t1_range}")
    g = torque_grid(t1_range, t2_range, n1, n2)
    t_end = float(t_end)
    residual_cap = _check_residual_options(t_end, residual_cap, rtol, atol)
    mags = []
    for c in circles:
        mags.append(positive_quantity(c, "circles (magnitudes)", "N m"))
    arcs = [(c, circle_arc(c, t1_range, t2_range, circle_step_deg)) for c in mags]
    arcs = [(c, a) for c, a in arcs if a.size]
    extra = np.concatenate([np.stack([c * np.cos(np.radians(a)), c * np.sin(np.radians(a)),
                                      np.zeros(a.size)], axis=1) for c, a in arcs]
                           ) if arcs else None
    if extra is not None:
        check_size(g.torques.shape[0] + extra.shape[0], f"grid {n1} x {n2} and its circles")
    st = {"grid": [int(n1), int(n2)], "t1_range": [float(x) for x in t1_range],
          "t2_range": [float(x) for x in t2_range]}
    r, rest = _residual_cells(craft, omega0, g.torques, extra, t_end=t_end, t_cap=t_cap,
                              residual_cap=residual_cap, rtol=rtol, atol=atol, dtype=dtype,
                              tol=tol, max_steps=max_steps, settings=st, out_dir=out_dir,
                              progress=progress,
                              residual_settings={"circles": [c for c, _ in arcs],
                                                 "circle_step_deg": float(circle_step_deg)})
    optima, pos = [], 0
    for c, a in arcs:
        part = {k: v[pos:pos + a.size] for k, v in rest.items()}
        optima.append(circle_optimum(c, a, part, circle_step_deg))
        pos += a.size
    return ResidualMap(**{k: getattr(r, k) for k in ResidualResult.__dataclass_fields__},
                       t1=g.t1, t2=g.t2, circles=tuple(c for c, _ in arcs), optima=optima)
