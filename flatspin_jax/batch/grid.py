"""The design searches' grids on the Taylor engine: class, t_sep and dE_max(inf) of a batch.

:func:`grid_evaluation` is the one function behind every *non-gradient* evaluation of the
design searches (the start grids of the thruster and Pareto searches, the bisection of the
fast-interval ends, the robust search's judgements, the final class and dE checks): the
craft, the initial state and the torque broadcast to one batch shape, as in
:func:`flatspin_jax.recovery.evaluate.evaluate`, and the batch is ONE call of
:func:`flatspin_jax.batch.taylor.residual_batch` with a fixed horizon (``t_cap = t_end``,
``crossing_by = t_end``). With that horizon the engine reads the same window
[0.7 t_end, t_end] of the same trajectory as the diffrax evaluator's estimator
(:func:`~flatspin_jax.recovery.events.metrics_from_trajectory`), with the same events and
motion rule (:func:`~flatspin_jax.recovery.classify.motion_code_of`), so it returns the
evaluator's numbers to the integrators' accuracy (tests/test_grid.py).

Why: speed. Measured on a shared 2-core machine, paper craft, 5 rpm, 200 s: 97 torques
(the thruster search's 11 x 11 cone grid) 0.07 s against 0.76 s for the diffrax
evaluator, 460 torques (the Pareto front's grid) 0.23 s; the engine's compilation is
shared by every batch of a size bucket. The engine is not differentiable: the gradient
searches (projected Adam on the diffrax losses of :mod:`flatspin_jax.design`) and the
evaluations that need the smooth ``fast_margin`` (:func:`~flatspin_jax.recovery.margins.
recovery_margins`) stay on :func:`~flatspin_jax.recovery.evaluate.evaluate`.

Units: inertias kg m^2, rates rad/s, torques N m, times s, energies N m.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np

from ..physics.body import Spacecraft
from ..recovery.classify import FAST_RECOVERY
from ..recovery.evaluate import as_inertia
from .taylor import TaylorResidual, residual_batch

__all__ = ["GridEvaluation", "grid_evaluation"]


class GridEvaluation(TaylorResidual):
    """Result of :func:`grid_evaluation`: numpy arrays with the batch shape.

    The engine's :class:`~flatspin_jax.batch.taylor.TaylorResidual` at the fixed horizon
    ``t_end`` (so ``t_end_used`` = ``t_end``): ``dE_max_final`` dE_max(inf) [N m] (the
    window estimate at ``t_end``) and its error bound ``dE_max_final_bound`` [N m]
    (:mod:`flatspin_jax.recovery.converge`); ``t_sep`` [s] the separatrix crossing;
    ``t_first_min_w1``, ``t_second_min_w1`` [s] the first two w1 minima *before the
    crossing* (NaN after it: the engine counts them up to the crossing, all that the motion
    rule reads); ``t_w3_zero``, ``t_w2_zero``, ``t_s`` [s] the events after it (001 Table
    1); NaN wherever the event did not occur within ``t_end`` (every one of them without a
    crossing); ``ok`` (False where the engine's step budget ran out) and ``n_steps`` (the
    Taylor steps per case). Added here: ``torque`` (..., 3) [N m] the torques evaluated,
    ``code`` (= ``motion``) the motion code of :mod:`flatspin_jax.recovery.classify` (-1
    ``unfinished`` where ``ok`` is False) and ``fast`` (``code == FAST_RECOVERY``), the
    names the diffrax evaluator's :class:`~flatspin_jax.recovery.evaluate.Evaluation` uses.
    """

    torque: np.ndarray

    @property
    def code(self) -> np.ndarray:
        return self.motion

    @property
    def fast(self) -> np.ndarray:
        return self.motion == FAST_RECOVERY

    def take(self, i):
        """Case(s) ``i`` (an index or index array into the leading axis)."""
        return jax.tree.map(lambda v: v[i], self)


def _rows(name, value, width):
    """``value`` as a float array whose last axis has ``width`` components."""
    v = np.asarray(value, dtype=np.float64)
    if v.ndim == 0 or v.shape[-1] != width:
        raise ValueError(f"{name} needs {width} components in its last axis, got shape "
                         f"{v.shape}")
    return v


def grid_evaluation(craft, omega0, torque, *, t_end: float = 200.0,
                    classes_only: bool = False, pad_to: int | None = None,
                    lanes: int | None = None) -> GridEvaluation:
    """Class, events and dE_max(inf) of the recoveries from ``omega0`` (..., 3) [rad/s]
    under the constant body torques ``torque`` (..., 3) [N m] (or (..., 2): equatorial,
    T3 = 0) over [0, ``t_end``] s, for ``craft`` a :class:`Spacecraft` (scalar leaves, or
    leaves with a batch shape) or inertias (..., 3) [kg m^2] (module docstring).

    The three broadcast to one batch shape, flattened into one
    :func:`~flatspin_jax.batch.taylor.residual_batch` call at the fixed horizon
    ``t_cap = crossing_by = t_end`` (the diffrax evaluator's horizon), the craft as (N,)
    leaves and the states as (N, 3) rows (per case, even where shared: one compilation
    for every grid). Returns a :class:`GridEvaluation` of that shape.
    ``classes_only=True``: the lanes stop at their crossings
    (:func:`~flatspin_jax.batch.taylor.residual_batch`): the same ``code``, ``fast`` and
    ``t_sep`` as the full evaluation, the residual and later events NaN, in the same
    compiled program (a search that needs the residual of few of its candidates classifies
    them all first). ``pad_to``: run as a batch of that many cases would (its compiled
    program; residual_batch), computing only the real ones; ``lanes``: the engine's lanes
    (default residual_batch's; with ``pad_to``, :func:`~flatspin_jax.batch.taylor.
    tail_program` gives those of another batch's program, to share its compilation).
    Raises ValueError on components that are not 3 (2 for a torque), shapes that do not
    broadcast, an empty batch, non-finite values, an invalid craft (not A < B < C <=
    A + B) or a horizon that is not a positive number of seconds.
    """
    t_end = float(t_end)
    if not (math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end must be a positive number of seconds, got t_end={t_end}")
    inertia = _rows("inertia", as_inertia(craft), 3)
    w0 = _rows("omega0", omega0, 3)
    T = np.asarray(torque, dtype=np.float64)
    if T.ndim and T.shape[-1] == 2:
        T = np.concatenate([T, np.zeros(T.shape[:-1] + (1,))], axis=-1)
    T = _rows("torque", T, 3)
    try:
        shape = np.broadcast_shapes(inertia.shape[:-1], w0.shape[:-1], T.shape[:-1])
    except ValueError:
        raise ValueError(f"batch shapes do not broadcast: inertia {inertia.shape}, omega0 "
                         f"{w0.shape}, torque {T.shape}") from None
    n = math.prod(shape)
    if n == 0:
        raise ValueError(f"an empty batch (shape {shape})")
    torques = np.broadcast_to(T, shape + (3,)).reshape(n, 3)
    # Always per-case craft and states, even where one is shared: the engine compiles its
    # shared-craft path separately (10-13 s on 2 cores), and it is no faster (measured,
    # 750 torques on the paper craft: 0.7 s shared, 0.5 s per case), so every grid of a
    # design job runs on one compilation (per bucket of batch sizes).
    cols = np.broadcast_to(inertia, shape + (3,)).reshape(n, 3)
    batch_craft = Spacecraft(*(np.ascontiguousarray(cols[:, j]) for j in range(3)))
    w0_arg = np.ascontiguousarray(np.broadcast_to(w0, shape + (3,)).reshape(n, 3))
    r = residual_batch(batch_craft, w0_arg, torques, t_end=t_end, t_cap=t_end,
                       crossing_by=t_end, classes_only=classes_only, pad_to=pad_to,
                       lanes=lanes)

    def back(v):
        return np.asarray(v).reshape(shape + np.shape(v)[1:])

    r = jax.tree.map(back, r)
    return GridEvaluation(**{f.name: getattr(r, f.name) for f in dataclasses.fields(r)},
                          torque=back(torques))
