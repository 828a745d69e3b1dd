"""Finite burn: the thruster fires until a cut-off t_off [s], the body coasts torque-free
after it. Least propellant m = F t_off / (Isp g0) such that the final nutation about the
minor axis x stays below ``nu_max``.

Cut-off condition. After the cut-off E and H^2 are constant and the largest angle between
H and the x axis over the coast is the closed form of
:func:`~flatspin_jax.physics.body.coast_nutation_angle` (exact for torque-free motion),

    sin^2 nu = 2 A B dE_max / ((B - A) H^2),     dE_max = H^2/2A - E  [N m].

sin^2 nu = 1 is the separatrix, and the relative distance of the state to the separatrix,
(E - H^2/2B) / (H^2/2A - H^2/2B), equals cos^2 nu: a bound nu <= nu_max is therefore also
the *recovery-with-margin* condition "at least cos^2 nu_max of the way from the separatrix
to a pure spin about x". While the torque acts, H grows and dE_max settles (001 sec. 5), so
sin^2 nu decreases with a nutation-period oscillation; the earliest admissible cut-off is
the first zero of

    q(omega) = sin^2 nu_coast(omega) - sin^2 nu_max    (+ to -),

located by :func:`~flatspin_jax.recovery.events.find_event` on the burn trajectory, so t_off carries
the implicit-function derivative -(dq/dtheta)/(dq/dt). q uses the unclipped ratio (> 1
about the major axis), which is smooth and crosses 1 exactly at the separatrix.

The least-propellant search (:func:`burn_search`) minimises t_off over the tilt in the
mounting cone (and optionally the offset on a face). t_off(tilt) is piecewise smooth with
jumps (an earlier oscillation of sin^2 nu dipping under sin^2 nu_max moves the first root
by about a nutation period), so gradients only see the current piece: a vmapped grid over
the cone first, then projected Adam from the best few grid points that keeps the best
point seen and backtracks over jumps (the guarded variant of
:func:`~.adam.projected_adam`, ``AdamOptions(jump=...)``; measured: plain Adam's
momentum carried the best start over a jump, from t_off = 44.7 s to 104 s), and the best
of all (never worse than the best grid point).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..physics.body import Spacecraft, coast_nutation_angle, delta_E_max, delta_E_sep, h_squared
from ..physics.torque import G0, Face, Thruster
from ..programs import device_array
from ..recovery.attitude import simulate_attitude
from ..recovery.evaluate import EVALUATION_OPTIONS, as_inertia, map_padded
from ..recovery.events import find_event
from ..recovery.simulate import DEFAULT_OPTIONS, dynamic_scalar, simulate
from .adam import FORWARD, AdamOptions, forward_grad, prefetch_step, projected_adam
from .thruster import (
    answer_fields,
    check_count,
    check_inputs,
    check_search,
    pick_starts,
    placement_torques,
    project_placement,
    search_grid,
    solve_distinct,
)

__all__ = ["BurnMetrics", "burn_metrics", "evaluate_burns", "burn_trajectory", "BurnResult",
           "burn_search", "burn_loss"]


class BurnMetrics(eqx.Module):
    """Cut-off of a finite burn (:func:`burn_metrics`); arrays, NaN where not found.

    * ``t_off`` [s] - first time the coast nutation drops to nu_max (NaN if not within
      t_end, ``found`` False);
    * ``nu_final`` [rad] - coast nutation after the cut-off (= nu_max when found);
    * ``sep_margin`` [-] - relative distance to the separatrix at cut-off, cos^2 nu_final;
    * ``t_sep`` [s] - separatrix crossing under the torque (NaN if none);
    * ``w1_at_off`` [rad/s] - spin rate about x at cut-off; ``omega_off`` [rad/s] the state;
    * ``ok`` - the solve succeeded, the craft is valid and the start is about z.
    """

    t_off: jax.Array
    found: jax.Array
    nu_final: jax.Array
    sep_margin: jax.Array
    t_sep: jax.Array
    w1_at_off: jax.Array
    omega_off: jax.Array
    ok: jax.Array


def sin2_coast_nutation(craft: Spacecraft, omega) -> jax.Array:
    """2 A B dE_max / ((B - A) H^2) [-]: sin^2 of the coast nutation below the separatrix
    (value 1 there), > 1 about the major axis; unclipped, hence smooth."""
    c = craft
    return 2 * c.A * c.B * delta_E_max(c, omega) / ((c.B - c.A) * h_squared(c, omega))


def _check_nu_max(nu_max):
    if isinstance(nu_max, jax.core.Tracer):
        return
    v = float(nu_max)
    if not (math.isfinite(v) and 0.0 < v < math.pi / 2):
        raise ValueError(f"nu_max must be in (0, pi/2) rad, got {nu_max!r}")


def burn_metrics(craft: Spacecraft, omega0, torque, *, nu_max, t_end=200.0,
                 options=None) -> BurnMetrics:
    """Cut-off time and state of a burn with the constant body ``torque`` [N m] from
    ``omega0`` [rad/s]: the first time the closed-form coast nutation drops to ``nu_max``
    [rad] (module docstring), within [0, ``t_end``] s.

    Pure and jitted: vmap it over torques, differentiate t_off (implicit-function
    derivative of the event) with ``jax.grad``; for ``jax.jacfwd`` pass
    ``options=SolverOptions(adjoint=diffrax.ForwardMode())``. nu_max <= nu_final means
    the recovery keeps a separatrix margin of at least cos^2 nu_max.
    """
    _check_nu_max(nu_max)
    opts = DEFAULT_OPTIONS if options is None else options
    return _burn_metrics(craft, omega0, torque, dynamic_scalar(nu_max), dynamic_scalar(t_end),
                         opts)


@eqx.filter_jit
def _burn_metrics(craft, omega0, torque, nu_max, t_end, options):
    traj = simulate(craft, omega0, torque, t_end=t_end, options=options)
    s2_max = jnp.sin(nu_max) ** 2

    def q(y):
        return sin2_coast_nutation(craft, y) - s2_max

    off = find_event(traj, q, "down")
    sep = find_event(traj, lambda y: delta_E_sep(craft, y), "down")
    found = off.found & traj.ok
    y_off = traj.evaluate(jnp.where(found, off.t, 0.0))
    nu = coast_nutation_angle(craft, y_off)
    nan = jnp.nan
    ok = traj.ok & craft.is_valid() & (delta_E_sep(craft, traj.ys[0]) > 0)
    return BurnMetrics(
        t_off=jnp.where(found, off.t, nan),
        found=found,
        nu_final=jnp.where(found, nu, nan),
        sep_margin=jnp.where(found, jnp.cos(nu) ** 2, nan),
        t_sep=jnp.where(sep.found, sep.t, nan),
        w1_at_off=jnp.where(found, y_off[0], nan),
        omega_off=jnp.where(found, y_off, nan),
        ok=ok,
    )


def burn_trajectory(craft: Spacecraft, omega0, torque, t_off, *, t_end, n: int = 2000,
                    options=None) -> dict:
    """A burn with ``torque`` [N m] on 0 <= t <= ``t_off`` [s] and torque-free coasting on
    t_off < t <= ``t_end`` [s], sampled at n times, for plotting: the burn-then-coast solve
    of :func:`flatspin_jax.recovery.attitude.simulate_attitude` (split at the cut-off).

    Returns times (n,) [s], omegas (n, 3) [rad/s], dE_max (n,) [N m], nutation_x_deg (n,)
    (angle between H and the x axis, either end), coast_nutation_deg (n,) (the final
    nutation of a cut-off at each time, :func:`~flatspin_jax.physics.body.coast_nutation_angle`),
    t_off, torque.
    """
    check_count("n", n, 2)
    t_off, t_end = float(t_off), float(t_end)
    if not (math.isfinite(t_off) and math.isfinite(t_end) and 0.0 < t_off <= t_end):
        raise ValueError(f"need 0 < t_off <= t_end (finite) [s], got t_off={t_off}, "
                         f"t_end={t_end}")
    opts = DEFAULT_OPTIONS if options is None else options
    T = device_array(torque, jnp.result_type(float))
    att = simulate_attitude(craft, omega0, T, t_end=t_end, n=n, torque_off=t_off,
                            options=opts)
    if not bool(att.ok):
        raise ValueError("the solver failed (raise options.max_steps?)")
    ts, w = np.asarray(att.ts), np.asarray(att.omegas)
    h2, dE, coast = (np.asarray(v) for v in _trajectory_measures(craft, att.omegas))
    A = float(craft.A)
    nut = np.degrees(np.arccos(np.clip(A * np.abs(w[:, 0]) / np.sqrt(h2), 0.0, 1.0)))
    return dict(times=ts, omegas=w, dE_max=dE, nutation_x_deg=nut,
                coast_nutation_deg=np.degrees(coast), t_off=t_off, torque=np.asarray(T))


@jax.jit  # one program for the three (as eager jnp operations: one program each)
def _trajectory_measures(craft, w):
    """(H^2, dE_max, coast nutation [rad]) at the samples w (n, 3) [rad/s]."""
    return h_squared(craft, w), delta_E_max(craft, w), coast_nutation_angle(craft, w)


class BurnResult(NamedTuple):
    """Outcome of :func:`burn_search` (angles in deg, lengths in m, torque in N m, times in
    s, mass in kg, rates in rpm).

    ``t_off`` the cut-off, ``propellant_kg`` = F t_off/(Isp g0), ``nu_final_deg`` the
    coast nutation (= nu_max), ``sep_margin`` cos^2 of it, ``t_sep`` the separatrix
    crossing, ``spin_rate_x_rpm`` w1 at cut-off; ``starts_deg``/``finals_deg``/
    ``finals_t_off`` the refined starts and their end points; ``grid_best_t_off`` the best
    grid value; ``uv_m`` the face offset (None without a face).
    """

    tilt_deg: tuple[float, float]
    direction: tuple[float, float, float]
    position: tuple[float, float, float]
    torque: tuple[float, float, float]
    t_off: float
    propellant_kg: float
    nu_final_deg: float
    sep_margin: float
    t_sep: float
    spin_rate_x_rpm: float
    converged: bool
    steps: int
    starts_deg: list[tuple[float, float]]
    finals_deg: list[tuple[float, float]]
    finals_t_off: list[float]
    uv_m: tuple[float, float] | None
    grid_best_t_off: float
    nu_max_deg: float


def _burn_kernel(batch, nu_max, t_end, options):
    def one(inertia, omega0, torque):
        craft = Spacecraft(inertia[0], inertia[1], inertia[2])
        m = _burn_metrics(craft, omega0, torque, nu_max, t_end, options)
        # the fields, not the module: map_padded's programs return plain containers
        return {f.name: getattr(m, f.name) for f in dataclasses.fields(m)}

    return jax.vmap(one)(*batch)


def evaluate_burns(craft, omega0, torque, *, nu_max, t_end=200.0, options=None) -> BurnMetrics:
    """:func:`burn_metrics` of a batch: ``craft`` a :class:`Spacecraft` or inertias
    (..., 3) [kg m^2], ``omega0`` (..., 3) [rad/s], ``torque`` (..., 3) [N m], broadcast
    to one batch; padded and chunked like the recovery evaluator
    (:func:`~flatspin_jax.recovery.evaluate.map_padded`: one compilation per bucket for
    every batch, craft, nu_max [rad] and t_end [s]). Returns numpy leaves of the batch
    shape."""
    _check_nu_max(nu_max)
    f = jnp.result_type(float)
    cols = [as_inertia(craft).astype(f), np.asarray(omega0, f), np.asarray(torque, f)]
    shape = np.broadcast_shapes(*(v.shape[:-1] for v in cols))
    n = int(np.prod(shape))
    cols = tuple(np.broadcast_to(v, shape + (3,)).reshape(n, 3) for v in cols)
    opts = EVALUATION_OPTIONS if options is None else options
    out = map_padded(_burn_kernel, cols, dynamic_scalar(nu_max), dynamic_scalar(t_end), opts)
    return BurnMetrics(**{k: v.reshape(shape + v.shape[1:]) for k, v in out.items()})


def _evaluate(craft, omega0, placement, xs, nu_max, t_end):
    """Burn metrics and torques at the search vectors xs (N, p), each distinct torque
    solved once (thruster.solve_distinct)."""
    T = placement_torques(placement, xs)
    return solve_distinct(lambda T: evaluate_burns(craft, omega0, T, nu_max=nu_max,
                                                   t_end=t_end), T), T


@forward_grad
def burn_loss(x, lane, data):
    """t_off / t_ref of one lane (propellant up to a constant factor), x the search
    vector; ``data`` = {"inertia" [kg m^2], "omega0" [rad/s], "nu_max" [rad], "t_end" [s],
    "placement", "t_ref" [s]}. Module level with its data as arguments: a second search
    reuses the compiled Adam step."""
    del lane
    i = data["inertia"]
    m = _burn_metrics(Spacecraft(i[0], i[1], i[2]), data["omega0"],
                      data["placement"].torque(x), data["nu_max"], data["t_end"], FORWARD)
    return m.t_off / data["t_ref"]


#: The relative rise of t_off that the guarded Adam treats as a jump onto another piece
#: (a smooth step of at most 1 deg changes t_off by well under 2 %).
_JUMP = 0.02


def burn_search(
    craft: Spacecraft,
    omega0,
    thruster: Thruster,
    *,
    nu_max_deg: float = 5.0,
    face: Face | None = None,
    n_grid: int = 11,
    n_starts: int = 4,
    t_end: float = 200.0,
    max_steps: int = 60,
    tol_deg: float = 1e-3,
    learning_rate: float = 1.0,
    progress: bool = False,
) -> BurnResult:
    """Least propellant [kg] burn: the tilt (a, b) [deg] in the mounting cone (and the
    offset on ``face``) whose first cut-off with final nutation <= ``nu_max_deg`` [deg]
    comes earliest (module docstring); propellant = F t_off / (Isp g0), g0 = 9.80665.

    ``t_end`` [s] the horizon, ``learning_rate`` [deg] the first Adam step (decaying by
    0.96 per step), ``tol_deg`` the per-step movement of every start below which the run
    counts as converged, or ``max_steps``. Raises ValueError on invalid inputs or when no
    grid point reaches nu_max within t_end.
    """
    w0 = check_inputs(craft, omega0, thruster, face, t_end)
    if not (isinstance(nu_max_deg, (int, float)) and 0.0 < nu_max_deg < 90.0):
        raise ValueError(f"nu_max_deg must be in (0, 90) deg, got {nu_max_deg!r}")
    check_search(n_grid, n_starts, max_steps, tol_deg, learning_rate)
    nu_max = math.radians(nu_max_deg)
    place, c, pts, xs = search_grid(thruster, face, n_grid)
    f = jnp.result_type(float)

    def loss_data(t_ref):
        return {"inertia": device_array(as_inertia(craft), f), "omega0": w0,
                "nu_max": device_array(nu_max, f), "t_end": device_array(t_end, f),
                "placement": place, "t_ref": device_array(t_ref, f)}

    options = AdamOptions(learning_rate=learning_rate, max_steps=max_steps, tol=tol_deg,
                          jump=_JUMP)
    if len(xs) >= n_starts:
        # n_starts lanes: the Adam step compiles in the background while the grid below
        # runs, where a command keeps its programs (adam.prefetch_step).
        prefetch_step(burn_loss, xs[:n_starts], project_placement, None, loss_data(t_end),
                      options=options)
    grid, T_grid = _evaluate(craft, w0, place, xs, nu_max, t_end)
    t_grid = np.where(np.isfinite(grid.t_off), grid.t_off, np.inf)
    if not np.any(np.isfinite(t_grid)):
        raise ValueError(f"no tilt on the grid over the {c:g} deg cone reaches a coast "
                         f"nutation of {nu_max_deg:g} deg within t_end = {t_end:g} s; "
                         "raise nu_max_deg or t_end")
    ig = int(np.argmin(t_grid))
    starts = pick_starts(pts, t_grid, n_starts, 2 * c / (n_grid - 1), torques=T_grid)
    x0 = xs[starts]
    run = projected_adam(burn_loss, x0, project_placement, None, loss_data(t_grid[ig]),
                         options=options, progress=progress, label="x", unit="(deg)")
    fin, T_fin = _evaluate(craft, w0, place, run.x, nu_max, t_end)
    t_fin = np.where(np.isfinite(fin.t_off), fin.t_off, np.inf)
    j = int(np.argmin(t_fin))
    if t_fin[j] <= t_grid[ig]:
        x_best, rec, T_best = run.x[j], jax.tree.map(lambda v: v[j], fin), T_fin[j]
    else:  # a jump took every start to a worse piece: keep the grid point
        x_best, rec, T_best = xs[ig], jax.tree.map(lambda v: v[ig], grid), T_grid[ig]
    t_off = float(rec.t_off)
    return BurnResult(
        **answer_fields(thruster, place, x_best, x0, run),
        torque=tuple(float(v) for v in T_best),
        t_off=t_off,
        propellant_kg=float(thruster.force) * t_off / (float(thruster.isp) * G0),
        nu_final_deg=math.degrees(float(rec.nu_final)),
        sep_margin=float(rec.sep_margin),
        t_sep=float(rec.t_sep),
        spin_rate_x_rpm=float(rec.w1_at_off) * 60.0 / (2.0 * math.pi),
        finals_t_off=[float(v) for v in fin.t_off],
        grid_best_t_off=float(t_grid[ig]),
        nu_max_deg=float(nu_max_deg),
    )
