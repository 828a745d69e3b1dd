"""One recovery trajectory: the Euler equations solved with diffrax, with dense output.

:func:`simulate` is pure (a function of arrays and pytrees), so ``jax.jit``, ``jax.vmap``
and ``jax.grad`` apply. It saves every accepted solver step and the dense interpolant;
:mod:`flatspin_jax.events` locates the recovery events on them.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from .body import Spacecraft
from .dynamics import euler_term

__all__ = ["simulate", "Trajectory", "SolverOptions"]


class SolverOptions(eqx.Module):
    """Numerical options of :func:`simulate`.

    Defaults (float64): Dopri8 (8th order, 7th-order dense output) with a PID controller at
    rtol = 1e-10, atol = 1e-12 rad/s. ``max_steps`` bounds the saved-step buffer; 200 s of
    the paper craft at |T| = 40 N m takes about 4000 steps. For float32 batch studies use
    ``rtol=1e-6, atol=1e-7``.
    """

    solver: diffrax.AbstractSolver = eqx.field(static=True, default_factory=diffrax.Dopri8)
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-12)
    max_steps: int = eqx.field(static=True, default=8192)
    adjoint: diffrax.AbstractAdjoint = eqx.field(
        static=True, default_factory=diffrax.RecursiveCheckpointAdjoint
    )

    def __check_init__(self):
        if not (0 < self.rtol < 1) or not (self.atol > 0):
            raise ValueError(f"need 0 < rtol < 1 and atol > 0, got rtol={self.rtol}, atol={self.atol}")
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


@eqx.filter_jit
def simulate(
    craft: Spacecraft,
    omega0: ArrayLike,
    torque: ArrayLike,
    *,
    t_end: ArrayLike = 200.0,
    options: SolverOptions = SolverOptions(),
) -> Trajectory:
    """Integrate the Euler equations (000 eq. 1) from ``omega0`` [rad/s] under a constant
    body-fixed ``torque`` [N m] for 0 <= t <= ``t_end`` [s].

    Never raises on a solver failure (so a vmapped batch is not aborted by one lane);
    check ``Trajectory.ok``.
    """
    omega0 = jnp.asarray(omega0)
    dtype = jnp.result_type(omega0, craft.A, float)
    omega0 = omega0.astype(dtype)
    inertia = craft.inertia.astype(dtype)
    torque = jnp.asarray(torque).astype(dtype)
    t_end = jnp.asarray(t_end, dtype=dtype)
    sol = diffrax.diffeqsolve(
        euler_term(),
        options.solver,
        t0=jnp.zeros((), dtype),
        t1=t_end,
        dt0=None,
        y0=omega0,
        args=(inertia, torque),
        saveat=diffrax.SaveAt(t0=True, steps=True, dense=True),
        stepsize_controller=diffrax.PIDController(rtol=options.rtol, atol=options.atol),
        max_steps=options.max_steps,
        adjoint=options.adjoint,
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
