"""One recovery trajectory: the Euler equations solved with diffrax, with dense output.

:func:`simulate` is pure (a function of arrays and pytrees), so ``jax.jit``, ``jax.vmap``
and ``jax.grad`` apply. It saves every accepted solver step and the dense interpolant;
:mod:`flatspin_jax.recovery.events` locates the recovery events on them.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from .. import programs
from ..physics.body import Spacecraft
from ..physics.dynamics import euler_term

__all__ = ["simulate", "Trajectory", "SolverOptions"]


class SolverOptions(eqx.Module):
    """Numerical options of :func:`simulate`.

    Dopri8 (8th order, 7th-order dense output) with a PID controller. Tolerances left at
    None follow the dtype of the state: rtol = 1e-10, atol = 1e-12 rad/s in float64 (event
    times then agree with scipy DOP853 at rtol 1e-12 to ~1e-8 s); rtol = 1e-6, atol = 1e-8
    rad/s in float32 (event times to ~1e-3 s, see tests). ``max_steps`` bounds the
    saved-step buffer; 200 s of the paper craft at |T| = 56 N m takes about 4500 steps.

    Reverse mode: ``adjoint=None`` (the default) means diffrax's
    RecursiveCheckpointAdjoint with one checkpoint per possible step (``max_steps``), so the
    backward pass never recomputes the forward one. Measured on the paper craft (16 N m,
    200 s, 875 steps, 2 cores): grad of dE_max(inf) 2.6x one forward metric evaluation,
    against 4.9x with diffrax's default log2(max_steps) checkpoints, at the same memory
    for a batch of 32 (the saved-step buffers dominate) and a shorter compile
    (``experiments/bench_design.py``).
    """

    solver: diffrax.AbstractSolver = eqx.field(static=True, default_factory=diffrax.Dopri8)
    rtol: float | None = eqx.field(static=True, default=None)
    atol: float | None = eqx.field(static=True, default=None)
    max_steps: int = eqx.field(static=True, default=8192)
    adjoint: diffrax.AbstractAdjoint | None = eqx.field(static=True, default=None)

    def resolved_adjoint(self) -> diffrax.AbstractAdjoint:
        """The adjoint passed to diffrax (``adjoint=None``: full checkpointing, above)."""
        if self.adjoint is None:
            return diffrax.RecursiveCheckpointAdjoint(checkpoints=int(self.max_steps))
        return self.adjoint

    def tolerances(self, dtype) -> tuple[float, float]:
        """(rtol, atol) for states of ``dtype``."""
        double = jnp.finfo(dtype).bits >= 64
        rtol = self.rtol if self.rtol is not None else (1e-10 if double else 1e-6)
        atol = self.atol if self.atol is not None else (1e-12 if double else 1e-8)
        return rtol, atol

    def __check_init__(self):
        if self.rtol is not None and not 0 < self.rtol < 1:
            raise ValueError(f"need 0 < rtol < 1, got rtol={self.rtol}")
        if self.atol is not None and not self.atol > 0:
            raise ValueError(f"need atol > 0, got atol={self.atol}")
        if int(self.max_steps) < 16:
            raise ValueError(f"max_steps must be >= 16, got {self.max_steps}")


class Trajectory(eqx.Module):
    """A solved trajectory.

    ``ts`` [s] / ``ys`` [rad/s] hold t = 0 and every accepted step (padded with +inf past
    ``n_steps``); :meth:`evaluate` is the dense interpolant. ``ok`` is False when the
    solver failed (e.g. ``max_steps`` reached): the metrics built on such a trajectory are
    flagged, not trusted.
    """

    ts: Array
    ys: Array
    n_steps: Array
    ok: Array
    t_end: Array
    inertia: Array
    torque: Array
    solution: diffrax.Solution

    def evaluate(self, t):
        """omega(t) [rad/s] from the dense interpolant, 0 <= t <= t_end."""
        return self.solution.evaluate(t)


#: The default options (a module-level instance: defaults are evaluated once anyway).
DEFAULT_OPTIONS = SolverOptions()


def dynamic_scalar(x):
    """A Python number as a strongly typed array, so that jit treats it as data: a new
    ``t_end`` then reuses the compiled function instead of recompiling."""
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return programs.device_array(x, jnp.result_type(float))
    if isinstance(x, jax.Array) and not isinstance(x, jax.core.Tracer) and x.weak_type:
        return jnp.array(x, dtype=x.dtype)  # explicit dtype drops the weak type
    return x


def simulate(
    craft: Spacecraft,
    omega0: ArrayLike,
    torque: ArrayLike,
    *,
    t_end: ArrayLike = 200.0,
    options: SolverOptions = DEFAULT_OPTIONS,
) -> Trajectory:
    """Integrate the Euler equations (000 eq. 1) from ``omega0`` [rad/s] under a constant
    body-fixed ``torque`` [N m] for 0 <= t <= ``t_end`` [s].

    Never raises on a solver failure (so a vmapped batch is not aborted by one lane);
    check ``Trajectory.ok``.
    """
    return _simulate(craft, omega0, torque, dynamic_scalar(t_end), options)


@eqx.filter_jit
def _simulate(craft, omega0, torque, t_end, options) -> Trajectory:
    omega0 = jnp.asarray(omega0)
    torque = jnp.asarray(torque)
    # Shapes are static: check them at trace time (a ValueError before any solve).
    if omega0.shape != (3,):
        raise ValueError(
            f"omega0 needs 3 components (w1, w2, w3) [rad/s], got shape {omega0.shape}"
        )
    if torque.shape == (2,):  # (T1, T2): an equatorial torque, T3 = 0
        torque = jnp.concatenate([torque, jnp.zeros((1,), torque.dtype)])
    if torque.shape != (3,):
        raise ValueError(
            f"torque needs 2 or 3 components (T1, T2[, T3]) [N m], got shape {torque.shape}"
        )
    dtype = jnp.result_type(omega0, craft.A, float)
    omega0 = omega0.astype(dtype)
    inertia = craft.inertia.astype(dtype)
    torque = torque.astype(dtype)
    t_end = jnp.asarray(t_end, dtype=dtype)
    rtol, atol = options.tolerances(dtype)
    sol = diffrax.diffeqsolve(
        euler_term(),
        options.solver,
        t0=jnp.zeros((), dtype),
        t1=t_end,
        dt0=None,
        y0=omega0,
        args=(inertia, torque),
        saveat=diffrax.SaveAt(t0=True, steps=True, dense=True),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
        max_steps=options.max_steps,
        adjoint=options.resolved_adjoint(),
        throw=False,
    )
    ok = sol.result == diffrax.RESULTS.successful
    return Trajectory(
        ts=sol.ts,
        ys=sol.ys,
        n_steps=sol.stats["num_accepted_steps"],
        ok=ok,
        t_end=t_end,
        inertia=inertia,
        torque=torque,
        solution=sol,
    )
