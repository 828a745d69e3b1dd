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
point seen and backtracks over jumps (:func:`_guarded_adam`; measured: plain Adam's
momentum carried the best start over a jump, from t_off = 44.7 s to 104 s), and the best
of all (never worse than the best grid point).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..physics.body import Spacecraft, coast_nutation_angle, delta_E_max, delta_E_sep, h_squared
from ..physics.torque import G0, Face, Thruster
from ..recovery.events import find_event
from ..recovery.simulate import DEFAULT_OPTIONS, dynamic_scalar, simulate
from ._adam import FORWARD, forward_grad
from .thruster import Placement, check_count, check_inputs, cone_deg, cone_grid, pick_starts

__all__ = ["BurnMetrics", "burn_metrics", "burn_trajectory", "BurnResult", "burn_search"]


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
    t_off < t <= ``t_end`` [s] (two solves), sampled at n times, for plotting.

    Returns times (n,) [s], omegas (n, 3) [rad/s], dE_max (n,) [N m], nutation_x_deg (n,)
    (angle between H and the x axis, either end), t_off, torque.
    """
    check_count("n", n, 2)
    t_off, t_end = float(t_off), float(t_end)
    if not (math.isfinite(t_off) and math.isfinite(t_end) and 0.0 < t_off <= t_end):
        raise ValueError(f"need 0 < t_off <= t_end (finite) [s], got t_off={t_off}, "
                         f"t_end={t_end}")
    opts = DEFAULT_OPTIONS if options is None else options
    T = jnp.asarray(torque, dtype=jnp.result_type(float))
    burn = simulate(craft, omega0, T, t_end=t_off, options=opts)
    w_off = burn.evaluate(burn.t_end)
    coast_len = max(t_end - t_off, 1e-9)  # a zero-length coast still needs t1 > t0
    coast = simulate(craft, w_off, jnp.zeros_like(T), t_end=coast_len, options=opts)
    if not (bool(burn.ok) and bool(coast.ok)):
        raise ValueError("the solver failed (raise options.max_steps?)")
    ts = np.linspace(0.0, t_end, n)
    on = ts <= t_off
    w = np.empty((n, 3))
    w[on] = np.asarray(jax.vmap(burn.evaluate)(jnp.asarray(ts[on])))
    w[~on] = np.asarray(jax.vmap(coast.evaluate)(jnp.minimum(jnp.asarray(ts[~on]) - t_off,
                                                             coast_len)))
    A = float(craft.A)
    h = np.sqrt(np.asarray(h_squared(craft, jnp.asarray(w))))
    nut = np.degrees(np.arccos(np.clip(A * np.abs(w[:, 0]) / h, 0.0, 1.0)))
    return dict(times=ts, omegas=w, dE_max=np.asarray(delta_E_max(craft, jnp.asarray(w))),
                nutation_x_deg=nut, t_off=t_off, torque=np.asarray(T))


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


@eqx.filter_jit
def _evaluate(craft, omega0, placement, xs, nu_max, t_end):
    def one(x):
        T = placement.torque(x)
        return burn_metrics(craft, omega0, T, nu_max=nu_max, t_end=t_end), T

    return jax.vmap(one)(xs)


def _evaluate_padded(craft, omega0, placement, xs, nu_max, t_end, size):
    """Batch evaluation padded to ``size`` rows, so that every call reuses one compile."""
    xs = np.asarray(xs, float)
    pad = np.concatenate([xs, np.repeat(xs[:1], max(size - len(xs), 0), axis=0)])
    met, T = _evaluate(craft, omega0, placement, jnp.asarray(pad), dynamic_scalar(nu_max),
                       dynamic_scalar(t_end))
    out = {k: np.asarray(getattr(met, k))[: len(xs)] for k in
           ("t_off", "nu_final", "sep_margin", "t_sep", "w1_at_off")}
    out["torque"] = np.asarray(T)[: len(xs)]
    return out


class _Run(NamedTuple):
    x: np.ndarray  # best point seen per start
    value: np.ndarray
    converged: bool
    steps: int


def _guarded_adam(loss, x0, project, *, learning_rate, max_steps, tol, progress,
                  decay=0.96, jump=0.02):
    """Projected Adam for a piecewise smooth loss with jumps, all starts in one jitted
    batch. Unlike ``_adam.projected_adam`` it keeps the best point seen per start and
    backtracks over jumps: a step whose loss exceeds the best by more than the relative
    ``jump`` (a smooth step changes it far less) goes back to the best point with the
    moments reset and half the step size. Converged: every start moved less than ``tol``
    in one step (or its step size fell below ``tol``), or ``max_steps``."""
    opt = optax.adam(optax.exponential_decay(learning_rate, transition_steps=1,
                                             decay_rate=decay, end_value=1e-3))
    x = jax.vmap(project)(jnp.asarray(x0, dtype=jnp.result_type(float)))
    state = jax.vmap(opt.init)(x)
    n_lanes = x.shape[0]

    @eqx.filter_jit
    def step(x, state, scale, best_x, best_v):
        val, g = jax.vmap(jax.value_and_grad(lambda xi: loss(xi, None)))(x)
        bad = ~(jnp.isfinite(val) & jnp.all(jnp.isfinite(g), axis=1))
        val = jnp.where(bad, jnp.inf, val)
        better = val < best_v
        best_x = jnp.where(better[:, None], x, best_x)
        best_v = jnp.where(better, val, best_v)
        jumped = bad | (val > best_v * (1 + jump))
        upd, new_state = jax.vmap(opt.update)(jnp.where(bad[:, None], 0.0, g), state)
        x_new = jax.vmap(project)(x + scale[:, None] * upd)
        # A jump: back to the best point with fresh Adam moments (state[0]; its count
        # restarts the bias correction), the decay schedule (state[1]) runs on, half step.
        fresh = jax.vmap(opt.init)(x)[0]
        adam = jax.tree.map(
            lambda f, s: jnp.where(jumped.reshape((-1,) + (1,) * (s.ndim - 1)), f, s),
            fresh, new_state[0])
        new_state = (adam, *new_state[1:])
        x_new = jnp.where(jumped[:, None], best_x, x_new)
        scale = jnp.where(jumped, 0.5 * scale, scale)
        return x_new, new_state, scale, best_x, best_v, val

    scale = jnp.ones(n_lanes)
    best_x, best_v = x, jnp.full(n_lanes, jnp.inf)
    converged, n = False, 0
    for n in range(1, max_steps + 1):
        x_new, state, scale, best_x, best_v, val = step(x, state, scale, best_x, best_v)
        moved = np.max(np.abs(np.asarray(x_new - x)), axis=1)
        x = x_new
        if progress and (n % 10 == 0 or n == 1):
            print(f"  step {n:4d}: x = {np.round(np.asarray(x), 4).tolist()} (deg), "
                  f"loss = {np.round(np.asarray(val), 5).tolist()}", flush=True)
        lr = learning_rate * max(decay ** n, 1e-3) * np.asarray(scale)
        if np.all((moved < tol) | (lr < tol)):
            converged = True
            break
    # best_x holds evaluated points only (the last, unevaluated move is < tol anyway).
    return _Run(x=np.asarray(best_x), value=np.asarray(best_v), converged=converged, steps=n)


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
    check_count("n_grid", n_grid, 2)
    check_count("n_starts", n_starts, 1)
    check_count("max_steps", max_steps, 1)
    if not (tol_deg > 0 and learning_rate > 0):
        raise ValueError(f"need tol_deg > 0 and learning_rate > 0, got {tol_deg!r}, "
                         f"{learning_rate!r}")
    nu_max = math.radians(nu_max_deg)
    place = Placement(thruster, face)
    c = cone_deg(thruster)
    pts = cone_grid(c, n_grid)
    xs = place.x_of(pts, place.start_uv)
    grid = _evaluate_padded(craft, w0, place, xs, nu_max, t_end, len(xs))
    t_grid = np.where(np.isfinite(grid["t_off"]), grid["t_off"], np.inf)
    if not np.any(np.isfinite(t_grid)):
        raise ValueError(f"no tilt on the grid over the {c:g} deg cone reaches a coast "
                         f"nutation of {nu_max_deg:g} deg within t_end = {t_end:g} s; "
                         "raise nu_max_deg or t_end")
    ig = int(np.argmin(t_grid))
    starts = pick_starts(pts, t_grid, n_starts, 2 * c / (n_grid - 1))
    x0 = xs[starts]
    t_ref = float(t_grid[ig])

    # t_off / t_ref: propellant up to a constant factor; forward-mode gradient (2-4
    # parameters, _adam.forward_grad).
    @forward_grad
    def loss(x, _lane):
        return burn_metrics(craft, w0, place.torque(x), nu_max=nu_max, t_end=t_end,
                            options=FORWARD).t_off / t_ref

    run = _guarded_adam(loss, x0, place.project, learning_rate=learning_rate,
                        max_steps=max_steps, tol=tol_deg, progress=progress)
    fin = _evaluate_padded(craft, w0, place, run.x, nu_max, t_end, len(xs))
    t_fin = np.where(np.isfinite(fin["t_off"]), fin["t_off"], np.inf)
    j = int(np.argmin(t_fin))
    if t_fin[j] <= t_grid[ig]:
        x_best, rec = run.x[j], {k: v[j] for k, v in fin.items()}
    else:  # a jump took every start to a worse piece: keep the grid point
        x_best, rec = xs[ig], {k: v[ig] for k, v in grid.items()}
    xb = jnp.asarray(x_best)
    uv = place.uv(xb)
    t_off = float(rec["t_off"])
    return BurnResult(
        tilt_deg=(float(x_best[0]), float(x_best[1])),
        direction=tuple(float(v) for v in thruster.direction(jnp.deg2rad(xb[:2]))),
        position=tuple(float(v) for v in place.position(xb)),
        torque=tuple(float(v) for v in rec["torque"]),
        t_off=t_off,
        propellant_kg=float(thruster.force) * t_off / (float(thruster.isp) * G0),
        nu_final_deg=math.degrees(float(rec["nu_final"])),
        sep_margin=float(rec["sep_margin"]),
        t_sep=float(rec["t_sep"]),
        spin_rate_x_rpm=float(rec["w1_at_off"]) * 60.0 / (2.0 * math.pi),
        converged=bool(run.converged),
        steps=int(run.steps),
        starts_deg=[(float(x[0]), float(x[1])) for x in x0],
        finals_deg=[(float(x[0]), float(x[1])) for x in run.x],
        finals_t_off=[float(v) for v in fin["t_off"]],
        uv_m=None if uv is None else (float(uv[0]), float(uv[1])),
        grid_best_t_off=float(t_grid[ig]),
        nu_max_deg=float(nu_max_deg),
    )
