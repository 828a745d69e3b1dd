"""The one batch evaluator: metrics, margins and motion class of N recoveries.

:func:`evaluate` solves N recoveries (per-case inertia, initial state and torque) and
returns their :class:`~.events.RecoveryMetrics`, the smooth margins of
:func:`~.margins.recovery_margins` and the motion code of :mod:`.classify`, as numpy
arrays. Every design search and study calls it instead of wrapping its own vmap.

Why one evaluator: each jitted, vmapped wrapper around the solve costs a full trace and
compilation (10-30 s on 2 cores); with one kernel the whole design job compiles it once
per batch size. Batch sizes are bucketed (:data:`BUCKETS`: N is padded up to the next
bucket, longer batches run in chunks of the largest), the horizon ``t_end`` is data
(:func:`~.simulate.dynamic_scalar`) and the craft enters as an inertia array, so a new
craft, state, torque or horizon reuses the compiled kernel (one with margins, one
without: ``margins=``). Padding repeats the first
case (a valid recovery) and is dropped before returning.

The cost of a padded lane: vmap over the adaptive solve runs in lock-step, so a chunk
costs about as much as its slowest lane (padding repeats a real case, never a harder one).

``samples=n`` also returns the rates on n uniform times over [0, t_end] and at the events
of :data:`EVENT_FIELDS`, from the same solve as the metrics (a kernel of its own, for the
callers that draw the trajectories: the reproduction of 001's figures).

:func:`map_padded` is the padding and chunking on its own, for kernels that are not a
recovery (the burn cut-off of :mod:`flatspin_jax.design.burn`).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..physics.body import Spacecraft
from .classify import is_fast, motion_code
from .events import RecoveryMetrics, metrics_from_trajectory, recovery_metrics
from .margins import recovery_margins
from .simulate import SolverOptions, dynamic_scalar, simulate

__all__ = ["BUCKETS", "EVALUATION_OPTIONS", "EVENT_FIELDS", "Evaluation", "evaluate",
           "map_padded", "as_inertia", "margin_outputs", "evaluation_with_margins"]

#: Padded batch sizes: every batch runs in chunks of 32 lanes. One size, because each size
#: is a compilation of its own (5-9 s on 2 cores, about the same for 4, 32 or 64 lanes)
#: while lanes are cheap (measured at 10 N m, 200 s, metrics kernel: 4 lanes 0.06 s, 32
#: lanes 0.17 s, 64 lanes 0.28 s).
BUCKETS = (32,)


class Evaluation(NamedTuple):
    """Result of :func:`evaluate`, numpy arrays with the batch shape.

    ``metrics`` - :class:`~.events.RecoveryMetrics` (times [s], rates [rad/s], energies
    [N m]; NaN where the event did not occur); ``fast_margin`` [rad/s^2],
    ``w1_first_min`` [rad/s], ``t_fast_margin`` [s] - :class:`~.margins.RecoveryMargins`
    (None unless evaluated with ``margins=True``);
    ``code`` - motion code (:func:`~.classify.motion_code`); ``fast`` - a fast recovery
    (:func:`~.classify.is_fast`, the one rule); ``torque`` (..., 3) [N m] the torques evaluated;
    ``w`` (..., samples, 3) [rad/s] the rates at ``numpy.linspace(0, t_end, samples)`` and
    ``w_events`` (..., 4, 3) [rad/s] the rates at the events of :data:`EVENT_FIELDS` (NaN
    where the event did not occur), both None unless evaluated with ``samples``.
    """

    metrics: RecoveryMetrics
    fast_margin: np.ndarray
    w1_first_min: np.ndarray
    t_fast_margin: np.ndarray
    code: np.ndarray
    fast: np.ndarray
    torque: np.ndarray
    w: np.ndarray | None = None
    w_events: np.ndarray | None = None

    @property
    def dE_max_final(self) -> np.ndarray:
        """dE_max(inf) [N m] (NaN without a recovery)."""
        return self.metrics.dE_max_final

    @property
    def t_sep(self) -> np.ndarray:
        """Separatrix crossing [s] (NaN without a recovery)."""
        return self.metrics.t_sep

    def take(self, i):
        """Case(s) ``i`` (an index or index array into the leading axis)."""
        return jax.tree.map(lambda v: v[i], self)  # None fields stay None


def as_inertia(craft) -> np.ndarray:
    """(A, B, C) [kg m^2] of a :class:`Spacecraft` or an (..., 3) array, as numpy."""
    if isinstance(craft, Spacecraft):
        return np.stack([np.asarray(craft.A, float), np.asarray(craft.B, float),
                         np.asarray(craft.C, float)], axis=-1)
    return np.asarray(craft, dtype=float)


#: The evaluator's default solver options: the defaults with diffrax's forward-mode
#: adjoint. The evaluator never differentiates, and the forward-mode solve is a plain
#: while loop, the same steps as the default checkpointed one but quicker to compile
#: (measured on a shared 2-core machine, metrics kernel, 32 lanes: 7.2 s against 9.1 s).
EVALUATION_OPTIONS = SolverOptions(adjoint=diffrax.ForwardMode())


#: The events whose rates ``evaluate(..., samples=n)`` returns, in the order of
#: ``Evaluation.w_events`` (fields of :class:`~.events.RecoveryMetrics`; 001 Table 1).
EVENT_FIELDS = ("t_first_min_w1", "t_sep", "t_w3_zero", "t_w2_zero")


def _bucket(n: int) -> int:
    for b in BUCKETS:
        if n <= b:
            return b
    return BUCKETS[-1]


def map_padded(kernel: Callable, batched, *shared):
    """``kernel(batch, *shared)`` over the leading axis of the pytree ``batched`` (numpy
    leaves, length N), padded to a bucket of :data:`BUCKETS` and chunked, so that one
    compilation of ``kernel`` per bucket serves every N. ``kernel`` (a module-level
    function, so that its compiled program persists across calls) is compiled by
    :func:`flatspin_jax.programs.call` (``equinox.filter_jit``, or a program kept on disk
    by a command) and returns a pytree of arrays with leading axis the batch (tuples,
    lists, dicts: no equinox modules, whose tree a kept program cannot restore). Returns
    numpy leaves of length N."""
    leaves, tree = jax.tree.flatten(batched)
    n = int(leaves[0].shape[0])
    if n == 0:
        raise ValueError("an empty batch")
    size = _bucket(n)
    pad = -n % size
    # Padding repeats the first case: a valid input, dropped below.
    leaves = [np.concatenate([v, np.repeat(v[:1], pad, axis=0)]) for v in leaves]
    outs = []
    for s in range(0, n + pad, size):
        chunk = jax.tree.unflatten(tree, [programs.device_array(v[s:s + size])
                                          for v in leaves])
        outs.append(programs.call(getattr(kernel, "__name__", "kernel"), kernel, chunk,
                                  *shared))
    return jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs])[:n], *outs)


def _sampled(craft, omega0, torque, t_end, options, samples):
    """Metrics, rates on the sample grid and rates at the events, all of one solve.
    ``recovery_metrics`` is this ``simulate`` + ``metrics_from_trajectory``, so the metrics
    are those of the kernel without samples."""
    traj = simulate(craft, omega0, torque, t_end=t_end, options=options)
    m = metrics_from_trajectory(craft, traj)
    w = jax.vmap(traj.evaluate)(jnp.linspace(0.0, 1.0, samples) * t_end)
    t_ev = jnp.stack([getattr(m, f) for f in EVENT_FIELDS])
    found = jnp.isfinite(t_ev)
    # the interpolant at a NaN time is not defined: evaluate at t = 0 and mask the result
    w_ev = jax.vmap(traj.evaluate)(jnp.where(found, t_ev, 0.0))
    return m, (w, jnp.where(found[:, None], w_ev, jnp.nan))


def margin_outputs(mg) -> dict:
    """The per-case outputs of an evaluation with margins, from the
    :class:`~.margins.RecoveryMargins` ``mg`` of one case (jax): {"metrics": the fields of
    its metrics, "fast_margin", "w1_first_min", "t_fast_margin", "code", "fast"}, plain
    containers (a program may return them); :func:`evaluation_with_margins` makes the
    :class:`Evaluation` of a batch of them."""
    m = mg.metrics
    return {"metrics": {f.name: getattr(m, f.name) for f in dataclasses.fields(m)},
            "fast_margin": mg.fast_margin, "w1_first_min": mg.w1_first_min,
            "t_fast_margin": mg.t_fast_margin, "code": motion_code(m), "fast": is_fast(m)}


def evaluation_with_margins(outputs: dict, torque) -> Evaluation:
    """The :class:`Evaluation` of a batch of :func:`margin_outputs` (numpy leaves with the
    batch's shape) at the torques ``torque`` (..., 3) [N m]."""
    return Evaluation(metrics=RecoveryMetrics(**outputs["metrics"]),
                      fast_margin=outputs["fast_margin"],
                      w1_first_min=outputs["w1_first_min"],
                      t_fast_margin=outputs["t_fast_margin"], code=outputs["code"],
                      fast=outputs["fast"], torque=np.asarray(torque))


def _kernel(batch, t_end, options, margins, samples):
    def one(inertia, omega0, torque):
        craft = Spacecraft(inertia[0], inertia[1], inertia[2])
        extra = sampled = None
        if margins:
            out = margin_outputs(recovery_margins(craft, omega0, torque, t_end=t_end,
                                                  options=options))
            extra = (out["fast_margin"], out["w1_first_min"], out["t_fast_margin"])
            return out["metrics"], extra, sampled, out["code"], out["fast"]
        if samples:
            m, sampled = _sampled(craft, omega0, torque, t_end, options, samples)
        else:
            m = recovery_metrics(craft, omega0, torque, t_end=t_end, options=options)
        fields = {f.name: getattr(m, f.name) for f in dataclasses.fields(m)}
        return fields, extra, sampled, motion_code(m), is_fast(m)

    return jax.vmap(one)(*batch)


def evaluate(craft, omega0, torque, *, t_end=200.0, options: SolverOptions | None = None,
             margins: bool = False, samples: int = 0) -> Evaluation:
    """Metrics, motion class and (``margins=True``) smooth margins of the recoveries from
    ``omega0`` (..., 3) [rad/s] under the constant body torques ``torque`` (..., 3) [N m]
    (or (..., 2): equatorial, T3 = 0) over [0, ``t_end``] s, for ``craft`` a
    :class:`Spacecraft` or inertias (..., 3) [kg m^2]. The three broadcast to a common
    batch shape (module docstring). Returns an :class:`Evaluation` of that shape.

    ``margins`` selects one of two compiled kernels: the margins' dense search of w1'
    (:func:`~.margins.recovery_margins`) costs far more to compile than the metrics
    (measured on 2 cores: about 9 s against 2-3 s per bucket), so the callers that only
    need the class and the metrics leave it off. ``samples`` > 0 (not with ``margins``)
    also returns the rates along the trajectory (``Evaluation.w``, ``w_events``); each
    number of samples is a kernel of its own.
    """
    samples = int(samples)
    if samples < 0 or (samples and margins):
        raise ValueError(f"samples must be >= 0 and without margins, got samples={samples}, "
                         f"margins={margins}")
    f = jnp.result_type(float)
    inertia = as_inertia(craft).astype(f)
    w0 = np.asarray(omega0, dtype=f)
    T = np.asarray(torque, dtype=f)
    if T.shape[-1:] == (2,):
        T = np.concatenate([T, np.zeros(T.shape[:-1] + (1,), f)], axis=-1)
    for name, v in (("inertia", inertia), ("omega0", w0), ("torque", T)):
        if v.shape[-1:] != (3,):
            raise ValueError(f"{name} needs 3 components in its last axis, got shape {v.shape}")
    shape = np.broadcast_shapes(inertia.shape[:-1], w0.shape[:-1], T.shape[:-1])
    n = int(np.prod(shape))
    cols = tuple(np.broadcast_to(v, shape + (3,)).reshape(n, 3) for v in (inertia, w0, T))
    opts = EVALUATION_OPTIONS if options is None else options
    metrics, extra, sampled, code, fast = map_padded(_kernel, cols, dynamic_scalar(t_end),
                                                     opts, bool(margins), samples)

    def back(v):
        return v.reshape(shape + v.shape[1:])

    margin, w1m, tm = (None, None, None) if extra is None else (back(v) for v in extra)
    w, w_ev = (None, None) if sampled is None else (back(v) for v in sampled)
    metrics = RecoveryMetrics(**{k: back(v) for k, v in metrics.items()})
    return Evaluation(metrics=metrics, fast_margin=margin,
                      w1_first_min=w1m, t_fast_margin=tm, code=back(code), fast=back(fast),
                      torque=back(cols[2]), w=w, w_events=w_ev)
