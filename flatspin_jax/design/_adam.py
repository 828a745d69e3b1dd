"""Projected Adam over a batch of starts: the one optimizer loop every design search uses.

Each start (a lane) is a point x in R^p; ``loss(x, lane)`` is the objective of one lane
(``lane`` a pytree of that lane's data, e.g. its box or its torque magnitude) and
``project(x, lane)`` maps a point back onto that lane's feasible set (a box, a disk). One
step, jitted whole (STYLE 3): vmapped value-and-gradient, the optax update, the
projection. The step size decays exponentially, which damps Adam's oscillation about the
optimum (measured on the residual search: 135 steps at a constant 0.5 deg, about 50 with
the decay).

Convergence: every lane moves less than ``tol`` (max norm, in x's units) in one step, or
``max_steps``. Lanes whose loss is not finite (e.g. no recovery) keep their point: their
gradient is zeroed so they cannot poison the batch (STYLE 5).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..recovery.simulate import SolverOptions

__all__ = ["AdamRun", "projected_adam", "FORWARD", "forward_grad"]


class AdamRun(NamedTuple):
    """Result of :func:`projected_adam`: final points (n, p), their loss (n,) at the last
    evaluated step, whether the tolerance was met, the number of steps, and the loss
    history (steps, n)."""

    x: np.ndarray
    value: np.ndarray
    converged: bool
    steps: int
    history: np.ndarray


def projected_adam(
    loss: Callable,
    x0,
    project: Callable,
    lanes=None,
    *,
    learning_rate: float = 1.0,
    decay: float = 0.96,
    end_value: float = 1e-3,
    max_steps: int = 150,
    tol: float = 1e-3,
    progress: bool = False,
    label: str = "x",
    unit: str = "",
    every: int = 10,
) -> AdamRun:
    """Minimise ``loss`` from each row of ``x0`` (n, p) by projected Adam (module docstring).

    ``lanes`` is a pytree whose leaves have a leading axis n (or None): lane i's data.
    ``progress=True`` prints one line every ``every`` steps (and the first).
    """
    x = jnp.asarray(x0, dtype=jnp.result_type(float))
    if x.ndim != 2:
        raise ValueError(f"starts must have shape (n, p), got {x.shape}")
    if not (max_steps >= 1 and tol > 0 and learning_rate > 0):
        raise ValueError("need max_steps >= 1, tol > 0 and learning_rate > 0")
    opt = optax.adam(optax.exponential_decay(learning_rate, transition_steps=1,
                                             decay_rate=decay, end_value=end_value))
    state = jax.vmap(opt.init)(x)
    x = jax.vmap(project)(x, lanes)

    @eqx.filter_jit
    def step(x, state):
        val, g = jax.vmap(jax.value_and_grad(loss))(x, lanes)
        bad = ~(jnp.isfinite(val)[:, None] & jnp.all(jnp.isfinite(g), axis=1, keepdims=True))
        g = jnp.where(bad, 0.0, g)
        upd, state = jax.vmap(opt.update)(g, state)
        x_new = jax.vmap(project)(optax.apply_updates(x, upd), lanes)
        return x_new, state, val

    converged, n, history = False, 0, []
    val = None
    for n in range(1, max_steps + 1):
        x_new, state, val = step(x, state)
        moved = float(jnp.max(jnp.abs(x_new - x)))
        x = x_new
        history.append(np.asarray(val))
        if progress and (n % every == 0 or n == 1):
            print(f"  step {n:4d}: {label} = {np.round(np.asarray(x), 4).tolist()} {unit}, "
                  f"loss = {np.round(np.asarray(val), 5).tolist()}", flush=True)
        if moved < tol:
            converged = True
            break
    return AdamRun(x=np.asarray(x), value=np.asarray(val), converged=converged, steps=n,
                   history=np.asarray(history))


#: Solver options for the searches' gradients: forward mode through the solve (see
#: :func:`forward_grad`).
FORWARD = SolverOptions(adjoint=diffrax.ForwardMode())


def forward_grad(fun):
    """``fun(x, data) -> scalar`` with its reverse-mode gradient in x (p,) computed by
    forward mode (p tangents through one solve, ``FORWARD`` solver options).

    Why: projected Adam takes ``jax.grad``; the direction searches have p = 1 or 2
    parameters, where forward mode is far cheaper than the checkpointed reverse mode
    (measured at 8 lanes, 16 N m, loaded 2-core machine: 0.21 s against 0.89 s per
    gradient batch; compilation 12 s against 33 s). ``data`` (a pytree of float arrays,
    e.g. one lane's |T| and box) gets a zero cotangent. ``fun`` must solve with
    ``options=FORWARD`` (the checkpointed adjoint does not support forward mode).
    """

    @jax.custom_vjp
    def f(x, data):
        return fun(x, data)

    def fwd(x, data):
        basis = jnp.eye(x.shape[0], dtype=x.dtype)
        vals, ders = jax.vmap(lambda v: jax.jvp(lambda y: fun(y, data), (x,), (v,)))(basis)
        return vals[0], (ders, data)

    def bwd(res, ct):
        ders, data = res
        return ct * ders, jax.tree_util.tree_map(jnp.zeros_like, data)

    f.defvjp(fwd, bwd)
    return f
