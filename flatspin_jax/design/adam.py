"""Projected Adam over a batch of starts: the one optimizer loop every design search uses.

Each start (a lane) is a point x in R^p; ``loss(x, lane, data)`` is the objective of one
lane (``lane`` a pytree of that lane's data, e.g. its box or its torque magnitude;
``data`` a pytree shared by all lanes, e.g. the craft and the horizon) and
``project(x, lane, data)`` maps a point back onto that lane's feasible set (a box, a
disk). One step is jitted whole: vmapped value-and-gradient, the optax update, the
projection. The step size decays exponentially, which damps Adam's oscillation about
the optimum (measured on the residual search: 135 steps at a constant 0.5 deg, about 50
with the decay).

Compiled once: the step is a module-level jitted function whose static arguments are
``loss``, ``project`` and the :class:`AdamOptions`; pass module-level functions (not
closures) with their arrays in ``lane`` / ``data``, and a second search of the same kind
reuses the compiled step instead of tracing it again. The step runs through
:func:`flatspin_jax.programs.call` (``equinox.filter_jit`` unless a command keeps its
programs on disk, which module-level functions allow).

A loss may return ``(value, aux)``: ``aux`` (a pytree of per-lane arrays, e.g. the metrics
behind the value) is an output of the same compiled step, and :func:`evaluate_loss` runs
that step at given points to read it, so a search reports its answer's metrics without a
program of its own for them.

Convergence: every lane moves less than ``tol`` (max norm, in x's units) in one step, or
``max_steps``. Lanes whose loss is not finite (e.g. no recovery) keep their point: their
gradient is zeroed so they cannot poison the batch.

``AdamOptions(jump=...)`` is the guarded variant for a piecewise smooth loss with jumps
(the burn cut-off time): it keeps the best point seen per lane and backtracks over jumps,
a step whose loss exceeds the best by more than the relative ``jump`` (a smooth step
changes it far less) going back to the best point with the moments reset and half the
step size; it also counts a lane as converged when its step size fell below ``tol``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .. import programs
from ..recovery.simulate import SolverOptions

__all__ = ["AdamOptions", "AdamRun", "projected_adam", "prefetch_step", "evaluate_loss",
           "FORWARD", "forward_grad", "clip_to_box", "step_traces"]


@dataclass(frozen=True)
class AdamOptions:
    """Options of :func:`projected_adam`. ``learning_rate`` [x units] the first step,
    multiplied by ``decay`` per step down to ``end_value``; ``max_steps``; ``tol`` the
    per-step movement (max norm) below which every lane counts as converged; ``jump`` None
    (plain) or the relative loss increase that the guarded variant treats as a jump
    (module docstring). The numbers enter the compiled step as data: searches with other
    step sizes reuse it; only plain against guarded is a second compilation."""

    learning_rate: float = 1.0
    decay: float = 0.96
    end_value: float = 1e-3
    max_steps: int = 150
    tol: float = 1e-3
    jump: float | None = None

    def __post_init__(self):
        if not (int(self.max_steps) >= 1 and self.tol > 0 and self.learning_rate > 0):
            raise ValueError(f"need max_steps >= 1, tol > 0 and learning_rate > 0, got "
                             f"{self.max_steps!r}, {self.tol!r}, {self.learning_rate!r}")
        if not 0 < self.decay <= 1:
            raise ValueError(f"need 0 < decay <= 1, got {self.decay!r}")
        if self.jump is not None and not self.jump > 0:
            raise ValueError(f"jump must be positive or None, got {self.jump!r}")

    def hyper(self) -> jax.Array:
        """(learning_rate, decay, end_value, jump) as one array (traced by the step)."""
        return programs.device_array([self.learning_rate, self.decay, self.end_value,
                                      0.0 if self.jump is None else self.jump],
                                     jnp.result_type(float))

    def step_size(self, n: int) -> float:
        """The scheduled step size after ``n`` steps [x units]."""
        return max(self.learning_rate * self.decay ** n, self.end_value)


def _optimizer(hyper) -> optax.GradientTransformation:
    """optax.adam with the exponentially decaying step of optax.exponential_decay(lr,
    transition_steps=1, decay_rate, end_value), its numbers ``hyper`` traced."""
    lr, decay, end = hyper[0], hyper[1], hyper[2]
    return optax.chain(optax.scale_by_adam(), optax.scale_by_schedule(
        lambda count: -jnp.maximum(lr * decay ** count.astype(lr.dtype), end)))


class AdamRun(NamedTuple):
    """Result of :func:`projected_adam`: final points (n, p) (the guarded variant: the
    best evaluated point per lane), their loss (n,) at the last evaluated step (guarded:
    the best), whether the tolerance was met, the number of steps, and the loss history
    (steps, n)."""

    x: np.ndarray
    value: np.ndarray
    converged: bool
    steps: int
    history: np.ndarray


_TRACES: dict[str, int] = {}


def step_traces(loss) -> int:
    """How many times the Adam step was traced for ``loss`` (a check that a second
    search of the same kind reuses the compiled step)."""
    return _TRACES.get(getattr(loss, "__qualname__", repr(loss)), 0)


def clip_to_box(x, lane, data):
    """Projection onto the lane's box: ``lane["lo"] <= x <= lane["hi"]``."""
    del data
    return jnp.clip(x, lane["lo"], lane["hi"])


def _value_and_aux(loss):
    """``loss`` as a function returning (value, aux): aux None where it returns a value."""
    def f(x, lane, data):
        out = loss(x, lane, data)
        return out if isinstance(out, tuple) else (out, None)

    return f


def _step(loss, project, guarded, hyper, x, state, lanes, data, scale, best_x, best_v):
    """One projected Adam step of every lane (compiled through flatspin_jax.programs):
    (x_new, state, scale, best_x, best_v, value, aux), value and aux those at x."""
    key = getattr(loss, "__qualname__", repr(loss))
    _TRACES[key] = _TRACES.get(key, 0) + 1  # runs at trace time only
    opt = _optimizer(hyper)
    (val, aux), g = jax.vmap(jax.value_and_grad(_value_and_aux(loss), has_aux=True),
                             in_axes=(0, 0, None))(x, lanes, data)
    bad = ~(jnp.isfinite(val) & jnp.all(jnp.isfinite(g), axis=1))
    upd, new_state = jax.vmap(opt.update)(jnp.where(bad[:, None], 0.0, g), state)
    if not guarded:
        x_new = jax.vmap(project, in_axes=(0, 0, None))(optax.apply_updates(x, upd), lanes,
                                                        data)
        return x_new, new_state, scale, best_x, best_v, val, aux
    val = jnp.where(bad, jnp.inf, val)
    better = val < best_v
    best_x = jnp.where(better[:, None], x, best_x)
    best_v = jnp.where(better, val, best_v)
    jumped = bad | (val > best_v * (1 + hyper[3]))
    x_new = jax.vmap(project, in_axes=(0, 0, None))(x + scale[:, None] * upd, lanes, data)
    # A jump: back to the best point with fresh Adam moments (state[0]; its count
    # restarts the bias correction), the decay schedule (state[1]) runs on, half step.
    fresh = jax.vmap(opt.init)(x)[0]
    adam = jax.tree.map(
        lambda f, s: jnp.where(jumped.reshape((-1,) + (1,) * (s.ndim - 1)), f, s),
        fresh, new_state[0])
    new_state = (adam, *new_state[1:])
    x_new = jnp.where(jumped[:, None], best_x, x_new)
    scale = jnp.where(jumped, 0.5 * scale, scale)
    return x_new, new_state, scale, best_x, best_v, val, aux


def _first_step_inputs(project, x0, lanes, data, opts, projected=True):
    """(hyper, x, state, lanes, scale, best_x, best_v) of the first step from starts x0
    (projected onto the feasible set unless ``projected`` is False)."""
    x = np.asarray(x0, dtype=jnp.result_type(float))
    if x.ndim != 2:
        raise ValueError(f"starts must have shape (n, p), got {x.shape}")
    if lanes is None:  # vmap needs an axis: one dummy entry per lane
        lanes = np.zeros((x.shape[0],), dtype=x.dtype)
    return _start(project, projected, opts.hyper(), x, lanes, data)


@eqx.filter_jit  # one program (as eager operations: one program each, 20-40 ms apiece)
def _start(project, projected, hyper, x, lanes, data):
    state = jax.vmap(_optimizer(hyper).init)(x)
    if projected:
        x = jax.vmap(project, in_axes=(0, 0, None))(x, lanes, data)
    n_lanes = x.shape[0]
    return (hyper, x, state, lanes, jnp.ones(n_lanes, x.dtype), x,
            jnp.full(n_lanes, jnp.inf, x.dtype))


def prefetch_step(loss: Callable, x0, project: Callable, lanes=None, data=None, *,
                  options: AdamOptions | None = None):
    """Compile the step of a later :func:`projected_adam` run in a background thread
    (:func:`flatspin_jax.programs.prefetch`: where a command keeps its programs; otherwise
    nothing happens). ``x0``, ``lanes``, ``data``: any valid inputs of the later run's
    shapes and dtypes (their values are not used again), ``options`` plain or guarded as
    the later run's. Returns the thread or None."""
    if not programs.keeping():
        return None  # nothing would start: spare building the step's inputs
    opts = AdamOptions() if options is None else options
    hyper, x, state, lanes, scale, best_x, best_v = _first_step_inputs(project, x0, lanes, data,
                                                                       opts)
    return programs.prefetch("adam_step", _step, loss, project, opts.jump is not None, hyper, x,
                             state, lanes, data, scale, best_x, best_v)


def projected_adam(
    loss: Callable,
    x0,
    project: Callable,
    lanes=None,
    data=None,
    *,
    options: AdamOptions | None = None,
    progress: bool = False,
    label: str = "x",
    unit: str = "",
    every: int = 10,
) -> AdamRun:
    """Minimise ``loss(x, lane, data)`` from each row of ``x0`` (n, p) by projected Adam
    (module docstring).

    ``lanes`` is a pytree whose leaves have a leading axis n (or None): lane i's data;
    ``data`` a pytree shared by all lanes (arrays in it are traced, so new values do not
    recompile). ``progress=True`` prints one line every ``every`` steps (and the first).
    """
    opts = AdamOptions() if options is None else options
    hyper, x, state, lanes, scale, best_x, best_v = _first_step_inputs(project, x0, lanes, data,
                                                                       opts)
    converged, n, history = False, 0, []
    val = None
    for n in range(1, int(opts.max_steps) + 1):
        x_new, state, scale, best_x, best_v, val, _ = programs.call(
            "adam_step", _step, loss, project, opts.jump is not None, hyper, x, state, lanes,
            data, scale, best_x, best_v)
        moved = np.max(np.abs(np.asarray(x_new) - np.asarray(x)), axis=1)  # on the host
        x = x_new
        history.append(np.asarray(val))
        if progress and (n % every == 0 or n == 1):
            print(f"  step {n:4d}: {label} = {np.round(np.asarray(x), 4).tolist()} {unit}, "
                  f"loss = {np.round(np.asarray(val), 5).tolist()}", flush=True)
        if opts.jump is None:
            done = bool(np.all(moved < opts.tol))
        else:
            done = bool(np.all((moved < opts.tol)
                               | (opts.step_size(n) * np.asarray(scale) < opts.tol)))
        if done:
            converged = True
            break
    if opts.jump is not None:
        # best_x holds evaluated points only (the last, unevaluated move is < tol anyway).
        return AdamRun(x=np.asarray(best_x), value=np.asarray(best_v), converged=converged,
                       steps=n, history=np.asarray(history))
    return AdamRun(x=np.asarray(x), value=np.asarray(val), converged=converged, steps=n,
                   history=np.asarray(history))


def evaluate_loss(loss: Callable, x, project: Callable, lanes=None, data=None, *,
                  options: AdamOptions | None = None):
    """(value (n,), aux) of ``loss`` at the points ``x`` (n, p), as they are (not
    projected), by the compiled step of a :func:`projected_adam` run with these shapes
    and ``options`` (plain or guarded), its update discarded: aux (numpy leaves) is what
    the loss returns beside its value (module docstring; None if nothing). One step costs
    a gradient, far less than loading or compiling a program of its own for the
    metrics."""
    opts = AdamOptions() if options is None else options
    inputs = _first_step_inputs(project, x, lanes, data, opts, projected=False)
    hyper, x, state, lanes, scale, best_x, best_v = inputs
    *_, val, aux = programs.call("adam_step", _step, loss, project, opts.jump is not None,
                                 hyper, x, state, lanes, data, scale, best_x, best_v)
    return np.asarray(val), jax.tree.map(np.asarray, aux)


#: Solver options for the searches' gradients: forward mode through the solve (see
#: :func:`forward_grad`).
FORWARD = SolverOptions(adjoint=diffrax.ForwardMode())


def _zero_cotangent(a):
    a = jnp.asarray(a)
    if jnp.issubdtype(a.dtype, jnp.inexact):
        return jnp.zeros_like(a)
    return np.zeros(a.shape, dtype=jax.dtypes.float0)


def forward_grad(fun):
    """``fun(x, *data) -> scalar`` (or ``(scalar, aux)``) with its reverse-mode gradient in
    x (p,) computed by forward mode (p tangents through one solve, ``FORWARD`` solver options).

    Why: projected Adam takes ``jax.grad``; the direction searches have p = 1 to 4
    parameters, where forward mode is far cheaper than the checkpointed reverse mode
    (measured at 8 lanes, 16 N m, loaded 2-core machine: 0.21 s against 0.89 s per
    gradient batch; compilation 12 s against 33 s). ``data`` (pytrees of arrays, e.g. one
    lane's |T| and box, the craft) get a zero cotangent. ``fun`` must solve with
    ``options=FORWARD`` (the checkpointed adjoint does not support forward mode). Apply
    it at module level: the wrapped function is then the same object in every search,
    and the Adam step compiled for it is reused.
    """

    @jax.custom_vjp
    def f(x, *data):
        return fun(x, *data)

    def fwd(x, *data):
        # fun may return (value, aux) (adam.py, module docstring): aux passes through
        basis = jnp.eye(x.shape[0], dtype=x.dtype)
        outs, ders = jax.vmap(lambda v: jax.jvp(lambda y: fun(y, *data), (x,), (v,)))(basis)
        out = jax.tree.map(lambda a: a[0], outs)  # the same primal in every row
        if isinstance(out, tuple):
            ders = ders[0]
        return out, (ders, data)

    def bwd(res, ct):
        ders, data = res
        if isinstance(ct, tuple):  # (value, aux): aux is not differentiated
            ct = ct[0]
        return (ct * ders, *jax.tree.map(_zero_cotangent, data))

    f.defvjp(fwd, bwd)
    f.__qualname__ = getattr(fun, "__qualname__", "forward_grad")
    return f
