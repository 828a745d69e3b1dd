"""Monte-Carlo robustness of one thruster direction: P(fast recovery) and the residual.

A thruster direction is designed for the nominal craft in a pure flat spin. In flight the
inertias are known to a few per cent, the spin nutates by an unknown amount at an unknown
phase, the thrust differs from its rating and the nozzle is misaligned. This module
samples all four (:func:`monte_carlo_samples`) and judges a direction over the samples
(:func:`monte_carlo`) with the Taylor batch engine's converged residuals
(:func:`flatspin_jax.batch.taylor.residual_batch`), so that 10^4 samples take seconds:

* ``p_fast`` - the fraction of samples with a fast recovery (classify.py), with its
  Wilson score interval (:func:`wilson_interval`; 95 % by default);
* ``dE_mean``, ``dE_p95`` [N m] - the mean and the 95th percentile of dE_max(inf) over
  the samples that recover (fast or slow); NaN when none does.

**The samples** (each independent, reproducible through ``seed``):

* inertias: each of A, B, C uniform in nominal x [1 - spread, 1 + spread], draws that
  break A < B < C <= A + B rejected and redrawn (design.robust.uncertainty_samples, the
  package's one inertia sampler);
* initial state: the torque-free state of the sampled craft with the nominal |H| and a
  maximum nutation angle uniform in [0, nutation_deg] at a phase uniform in [0, 2 pi)
  (physics.states.nutated_state);
* thrust magnitude: F (1 + e), e normal with standard deviation ``thrust_sigma``;
* misalignment: the direction tilted by an angle whose two components (about two axes
  normal to it) are normal with standard deviation ``misalignment_deg`` each (a
  Rayleigh-distributed tilt at a uniform azimuth).

Units: kg m^2, rad/s, N, N m, s, deg where the name says so.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..physics.body import Spacecraft
from ..physics.units import rpm_to_rad_s

__all__ = ["MonteCarloSpec", "MonteCarloSamples", "MonteCarloResult", "monte_carlo_samples",
           "sample_torques", "wilson_interval", "P_FAST_TOLERANCE", "robustness_keys",
           "monte_carlo", "MC_RTOL"]

#: Relative tolerance [-] of each sample's dE_max(inf) in :func:`monte_carlo` (the horizon
#: rule of residual_batch; its absolute floor stays 1e-4 N m). 1 % per sample is below the
#: sampling error of what the Monte-Carlo reports: over 10^4 samples the 95 % interval of
#: the mean residual is +-1.96 sigma / 100, 1.5-2 % of the mean for the design job's
#: spreads (sigma/mean ~ 0.8-1), and a percentile moves by more between seeds. Measured on
#: the paper craft's two design-job directions (10^4 samples, 2 cores): no sample's
#: dE_max(inf) moved by more than 8e-4 N m against 1e-3 (the bound is conservative), the
#: mean and the 95th percentile equal to 4 decimals, the direction near the fast/slow
#: border 3.0 -> 1.7 s (fewer samples carried to the 400 s horizon).
MC_RTOL = 1e-2


class MonteCarloSpec(NamedTuple):
    """What is uncertain, and how much (module docstring). ``n`` samples; ``spread``
    relative half-width of each inertia; ``nutation_deg`` [deg] largest initial nutation
    (amplitude uniform in [0, nutation_deg]); ``thrust_sigma`` relative 1-sigma thrust
    error; ``misalignment_deg`` [deg] 1-sigma tilt per axis; ``seed``; ``confidence`` of
    the Wilson interval on P(fast)."""

    n: int = 10_000
    spread: float = 0.05
    nutation_deg: float = 1.0
    thrust_sigma: float = 0.02
    misalignment_deg: float = 0.5
    seed: int = 0
    confidence: float = 0.95

    def check(self) -> "MonteCarloSpec":
        """Raise ValueError naming the field that is out of range; return self."""
        if not (isinstance(self.n, (int, np.integer)) and not isinstance(self.n, bool)
                and self.n >= 1):
            raise ValueError(f"n must be a positive integer, got {self.n!r}")
        for name, lo, hi in (("spread", 0.0, 0.5), ("nutation_deg", 0.0, 90.0),
                             ("thrust_sigma", 0.0, 0.3), ("misalignment_deg", 0.0, 10.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool)
                    and math.isfinite(v) and lo <= v < hi):
                raise ValueError(f"{name} must be in [{lo:g}, {hi:g}), got {v!r}")
        if not (isinstance(self.confidence, float) and 0.5 <= self.confidence < 1.0):
            raise ValueError(f"confidence must be in [0.5, 1), got {self.confidence!r}")
        return self


class MonteCarloSamples(NamedTuple):
    """``inertia`` (n, 3) [kg m^2], ``omega0`` (n, 3) [rad/s], ``nutation_deg`` (n,) [deg]
    and ``phase`` (n,) [rad] of the initial state, ``thrust_scale`` (n,) [-] (F / F_nom),
    ``tilt`` (n, 2) [rad] misalignment components; ``spec`` the settings, ``H0`` [N m s]."""

    inertia: np.ndarray
    omega0: np.ndarray
    nutation_deg: np.ndarray
    phase: np.ndarray
    thrust_scale: np.ndarray
    tilt: np.ndarray
    spec: MonteCarloSpec
    H0: float


def monte_carlo_samples(craft: Spacecraft, spec: MonteCarloSpec | None = None, *,
                        H0: float | None = None) -> MonteCarloSamples:
    """Draw ``spec.n`` samples (module docstring; default :class:`MonteCarloSpec`()). ``H0``
    [N m s] defaults to the nominal craft's 5 rpm flat spin, C x 5 rpm (the papers' initial
    state)."""
    from ..physics.states import nutated_states
    from .robust import uncertainty_samples

    spec = (MonteCarloSpec() if spec is None else spec).check()
    if H0 is None:
        H0 = float(craft.C) * rpm_to_rad_s(5.0)
    base = uncertainty_samples(craft, spec.n, spread=spec.spread, nutation_deg=0.0,
                               seed=spec.seed, H0=H0)
    # Independent stream for the new draws (the inertias stay those of the seed above).
    rng = np.random.default_rng([spec.seed, 1])
    nut = rng.uniform(0.0, spec.nutation_deg, size=spec.n)
    phase = rng.uniform(0.0, 2.0 * math.pi, size=spec.n)
    scale = 1.0 + spec.thrust_sigma * rng.standard_normal(spec.n)
    tilt = math.radians(spec.misalignment_deg) * rng.standard_normal((spec.n, 2))
    batch = Spacecraft(*(np.ascontiguousarray(base.inertia[:, j]) for j in range(3)))
    omega0 = nutated_states(batch, float(H0), np.radians(nut), phase)
    return MonteCarloSamples(inertia=base.inertia, omega0=np.asarray(omega0),
                             nutation_deg=nut, phase=phase, thrust_scale=scale, tilt=tilt,
                             spec=spec, H0=float(H0))


def _normal_pair(d):
    """Two unit vectors normal to the unit vectors d (..., 3) and to each other."""
    pick = np.where(np.abs(d[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]),
                    np.array([0.0, 1.0, 0.0]))
    u = np.cross(d, pick)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return u, np.cross(d, u)


def sample_torques(position, force, direction, samples: MonteCarloSamples) -> np.ndarray:
    """Torques T_i = r x F s_i d_i [N m] of a thruster at ``position`` [m] with thrust
    ``force`` [N] along the unit ``direction`` under the samples' thrust scales s_i and
    misalignments (d_i = d tilted by the sampled angles, small-angle exact rotation):
    (n, 3) for one direction (3,), (n, m, 3) for m directions (m, 3) (every direction
    under the same n samples: common random numbers, as the robust search compares them).
    """
    r = np.asarray(position, float)
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    n = len(samples.thrust_scale)
    lead = (n,) + (1,) * (d.ndim - 1)  # the samples' axis first, the directions' after
    d = np.broadcast_to(d, (n,) + d.shape)
    u, v = _normal_pair(d)
    a = samples.tilt[:, 0].reshape(lead + (1,))
    b = samples.tilt[:, 1].reshape(lead + (1,))
    ang = np.hypot(a, b)
    # Rotation of d by the angle |(a, b)| towards the unit vector (a u + b v) / |(a, b)|.
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.where(ang > 0, (a * u + b * v) / np.where(ang > 0, ang, 1.0), 0.0)
    di = np.cos(ang) * d + np.sin(ang) * e
    return np.cross(r, force * samples.thrust_scale.reshape(lead + (1,)) * di)


def wilson_interval(k, n, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion k / n at ``confidence``
    (Wilson 1927; Brown, Cai & DasGupta 2001 recommend it over the normal interval, which
    collapses to a point at k = 0 or k = n)."""
    from statistics import NormalDist

    if n <= 0:
        return (math.nan, math.nan)
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


P_FAST_TOLERANCE = 0.01  # P(fast) within this of the best counts as the best [-]


def robustness_keys(p_fast, dE_mean, p_cap):
    """The sort keys of the robustness ranking (best first: ascending), arrays:
    ``(-min(P(fast), p_cap), mean dE_max(inf) [N m], NaN as +inf)``. With ``p_cap`` = the
    best P(fast) - :data:`P_FAST_TOLERANCE`, every candidate within the tolerance of the
    best ties on the first key (a few samples cannot tell them apart) and is ranked by its
    residual; the others by P(fast). The one rule of the design job's Monte-Carlo ranking
    and of its robust search (design.robust.robust_compass)."""
    dE = np.asarray(dE_mean, float)
    return (-np.minimum(np.asarray(p_fast, float), p_cap),
            np.where(np.isfinite(dE), dE, np.inf))


class MonteCarloResult(NamedTuple):
    """:func:`monte_carlo`: counts ``n``, ``n_fast``, ``n_recovered`` (fast or slow by the
    horizon); ``p_fast`` = n_fast / n with its Wilson interval ``p_fast_interval`` at
    ``confidence``; ``dE_mean``, ``dE_p95``, ``dE_worst`` [N m] of dE_max(inf) over the
    recovered samples (NaN if none); ``converged_fraction`` of the recovered samples whose
    residual met the tolerance of the horizon rule; per sample ``motion`` (codes of
    recovery.classify) and ``dE`` [N m] (NaN without a crossing); ``elapsed_s`` [s] of the
    evaluation."""

    n: int
    n_fast: int
    n_recovered: int
    p_fast: float
    p_fast_interval: tuple
    confidence: float
    dE_mean: float
    dE_p95: float
    dE_worst: float
    converged_fraction: float
    motion: np.ndarray
    dE: np.ndarray
    elapsed_s: float

    def to_json(self) -> dict:
        """The summary as plain floats and ints (per-sample arrays left out)."""
        def num(x):
            return None if not math.isfinite(x) else float(x)

        return {"n": self.n, "n_fast": self.n_fast, "n_recovered": self.n_recovered,
                "p_fast": self.p_fast, "p_fast_interval": list(self.p_fast_interval),
                "confidence": self.confidence, "dE_mean": num(self.dE_mean),
                "dE_p95": num(self.dE_p95), "dE_worst": num(self.dE_worst),
                "converged_fraction": num(self.converged_fraction),
                "elapsed_s": round(self.elapsed_s, 3)}


def monte_carlo(samples: MonteCarloSamples, position, force, direction, *,
                t_end: float = 200.0, t_cap: float | None = None,
                rtol: float = MC_RTOL) -> MonteCarloResult:
    """Judge the thruster at ``position`` [m] with thrust ``force`` [N] along the unit
    ``direction`` over ``samples`` (module docstring). Each sample is one lane of
    :func:`flatspin_jax.batch.taylor.residual_batch` (its craft, its state, its torque):
    the class from the crossing within ``t_end`` [s] (a sample without one is not
    recovered), dE_max(inf) by the converged horizon rule up to ``t_cap`` [s] (default
    16 t_end) to ``rtol`` relative (default :data:`MC_RTOL`) or 1e-4 N m."""
    import time

    from ..batch.taylor import residual_batch
    from ..recovery.classify import FAST_RECOVERY, SLOW_RECOVERY

    t_end = float(t_end)
    t_cap = 16.0 * t_end if t_cap is None else float(t_cap)
    torques = sample_torques(position, force, direction, samples)
    batch = Spacecraft(*(samples.inertia[:, j] for j in range(3)))
    t0 = time.perf_counter()
    res = residual_batch(batch, samples.omega0, torques, t_end=t_end, t_cap=t_cap,
                         crossing_by=t_end, rtol=rtol)
    elapsed = time.perf_counter() - t0
    motion = np.asarray(res.motion)
    fast = motion == FAST_RECOVERY
    rec = fast | (motion == SLOW_RECOVERY)
    dE = np.where(rec, np.asarray(res.dE_max_final, float), np.nan)
    n, k = len(motion), int(fast.sum())
    conf = samples.spec.confidence
    good = dE[rec]
    have = good.size > 0
    return MonteCarloResult(
        n=n, n_fast=k, n_recovered=int(rec.sum()), p_fast=k / n,
        p_fast_interval=wilson_interval(k, n, conf), confidence=conf,
        dE_mean=float(np.mean(good)) if have else math.nan,
        dE_p95=float(np.percentile(good, 95.0)) if have else math.nan,
        dE_worst=float(np.max(good)) if have else math.nan,
        converged_fraction=float(np.mean(np.asarray(res.converged)[rec])) if have else math.nan,
        motion=motion, dE=dE, elapsed_s=elapsed)
