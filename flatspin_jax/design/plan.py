"""Recovery plans for a craft's own fixed thrusters: which to fire, when, for how long.

A craft already in a flat spin has a fixed reaction-control set (physics/thrusters.py):
thruster i at r_i fires along d_i with thrust F_i, torque tau_i = r_i x F_i d_i [N m],
propellant flow F_i / (Isp_i g0) [kg/s], never shorter than its minimum on-time. A *plan*
is a firing schedule; every plan is simulated with its exact schedule
(recovery/schedule.py: one solve per constant-torque segment), and every plan ends with
all thrusters off and a coast nutation nu <= nu_max about the minor axis x (closed form,
physics/body.py ``coast_nutation_angle``: after the last pulse E and H^2 are constant).
Three kinds:

* ``constant`` - a subset S fired together from t = 0 to the cut-off t_off, the earliest
  time at which the coast nutation reaches nu_max (design/burn.py, the same event).
  Every non-empty subset is reduced to its torque sum, subsets of equal torque to the
  cheapest one (least total flow), and each distinct torque is solved once to t_max, which
  gives its motion class (recovery/classify.py, from the crossing and the w1 minima) and
  its cut-off together (a few hundred torques at most, one batch of one compiled kernel
  that the duty search's loss shares); only *fast* recoveries are kept. The plan is the
  least-propellant one, m = t_off sum_S mdot_i.
* ``duty`` - duty cycles u_i in [0, 1] on the support of the best constant subsets,
  i.e. the averaged torque T(u) = sum_i u_i tau_i (pulse-width modulation fast against
  the nutation period: the averaged and the pulsed motion differ by O(P / T_nut)).
  Propellant m(u) = t_off(T(u)) sum_i u_i mdot_i is minimised by projected Adam
  (design/adam.py, the guarded variant: t_off has jumps, and a point whose averaged
  recovery is not fast counts as a jump), with exact forward-mode gradients through the
  cut-off event. The answer is turned into its pulse train (period ``pwm_period_s``,
  each pulse at least the thruster's minimum on-time), and the pulse train itself is
  simulated: the reported numbers are those of the pulses, with the cut-off moved to the
  first period end after which the pulsed coast nutation is <= nu_max.
* ``synchronous`` - the sampled-data on/off law of recovery/schedule.py (``SyncLaw``):
  fire a thruster only while it lowers dE_sep (recovery), then only while it lowers
  dE_max without raising dE_sep (damping), stop when nu <= nu_max. From the energy rates

      d(dE_sep)/dt = sum_j (I_j/B - 1) w_j T_j,   d(dE_max)/dt = sum_j (I_j/A - 1) w_j T_j

  (E = sum I_j w_j^2 / 2, d(H^2)/dt = 2 sum I_j w_j T_j by the Euler equations, 000 eq. 1)
  every pulse of the recovery phase brings the state nearer the separatrix, so a torque far
  below the constant-torque minimum recovers, over several nutation cycles. Its free
  parameters (rate thresholds, switch-over margin, phase lead) are searched on a grid, all
  laws in one vmapped batch.

Every plan must also keep the angular momentum: |H| at the end >= ``h_min`` |H(0)| (default
1). A recovery moves the flat spin's momentum onto the minor axis; a thruster that opposes
the spin (a z couple against w3) lowers dE_sep too, by despinning the craft, which the
energy rates alone would happily exploit (measured on the papers' craft: a duty-cycled z
couple "recovers" in 13 s for 0.15 kg and leaves 1.1 rpm about x, against 7 rpm for the
best equatorial firing). ``h_min = 0`` allows such plans.

The comparison: propellant, time to the separatrix crossing, time to nu <= nu_max (the end
of the last pulse), final nutation, for each kind; and the propellant-time Pareto front of
every candidate evaluated (constant subsets, the duty plan, synchronous laws).

Compiled programs: most of a cold run is compilation, so the kinds share programs. Every
reported plan (and the figure's samples, app/plan_job.py) is flown by one replay program
(:func:`replay_schedules`: one vmapped ``simulate_schedule`` shape, segments refined to
at most 1 s); the constant screening and the duty loss share their firing solve; the
synchronous search flies its laws without locating the crossing (``synchronous_firing``)
and leaves that to the replay of the best: 4 large programs where there were 8.
"""

from __future__ import annotations

import itertools
import math
import time
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..physics.body import Spacecraft, coast_nutation_angle, delta_E_sep
from ..physics.dynamics import euler_rates
from ..physics.thrusters import CraftFile, ThrusterSet
from ..physics.units import rad_s_to_rpm
from ..recovery.classify import FAST_RECOVERY, motion_code_of
from ..recovery.evaluate import EVALUATION_OPTIONS, map_padded
from ..recovery.events import find_event
from ..recovery.schedule import (
    Schedule,
    SyncLaw,
    firings_from_schedule,
    pulse_train,
    refine_schedule,
    schedule_from_firings,
    simulate_schedule,
    synchronous_firing,
)
from ..recovery.simulate import dynamic_scalar, simulate
from .adam import FORWARD, AdamOptions, clip_to_box, forward_grad, projected_adam
from .burn import sin2_coast_nutation

__all__ = ["Plan", "PlanResult", "plan_recovery", "constant_plan", "duty_plan",
           "synchronous_plan", "synchronous_laws", "subset_torques", "pareto_indices",
           "replay_schedules", "duty_loss"]

#: Largest thruster set whose subsets are all enumerated (2^16 - 1 torque sums).
MAX_ENUMERATED = 16


class Plan(NamedTuple):
    """One firing plan, replayable from ``firings`` alone (times in s, mass in kg).

    ``kind`` 'constant', 'duty' or 'synchronous'; ``firings`` [{thruster (id), t_on,
    t_off}] the actual pulse train; ``propellant_kg``, ``t_sep`` (NaN: no crossing),
    ``t_end`` the end of the last pulse (= time to nu <= nu_max when ``meets_nu_max``),
    ``nu_final_deg`` the coast nutation after it; ``torque`` [N m] the (averaged) torque
    while firing (None for synchronous); ``details`` kind-specific numbers (duty cycles,
    law parameters); ``schedule`` the :class:`~flatspin_jax.recovery.schedule.Schedule`
    that was simulated."""

    kind: str
    firings: list
    propellant_kg: float
    t_sep: float
    t_end: float
    nu_final_deg: float
    meets_nu_max: bool
    torque: tuple | None
    details: dict
    spin_rate_x_rpm: float
    H_end: float
    schedule: Schedule

    def to_json(self) -> dict:
        """The plan's JSON object (keys of the ``flatspin plan --json`` schema)."""
        return {"kind": self.kind, "firings": self.firings,
                "propellant_kg": _num(self.propellant_kg), "t_sep": _num(self.t_sep),
                "nu_final_deg": _num(self.nu_final_deg), "t_end": _num(self.t_end),
                "meets_nu_max": bool(self.meets_nu_max),
                "torque": None if self.torque is None else [float(v) for v in self.torque],
                "spin_rate_x_rpm": _num(self.spin_rate_x_rpm), "H_end": _num(self.H_end),
                "details": self.details}


class PlanResult(NamedTuple):
    """Outcome of :func:`plan_recovery`: the plans (one per kind that found one), the
    index of the recommended one (least propellant among those meeting nu_max), every
    candidate evaluated as (kind, label, propellant [kg], time to nu <= nu_max [s]) and the
    indices of the Pareto-optimal ones, the timing per stage [s], and ``notes``: why a
    kind has no plan."""

    plans: list
    recommended: int | None
    candidates: list
    pareto: list
    nu_max_deg: float
    timing: dict
    notes: list


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


# -- the one replay program ---------------------------------------------------------------

#: Schedules per replay call (a vmapped batch; shorter batches repeat their last one).
REPLAY_LANES = 16
#: Least segment count of a replay (schedules are padded to it, or to the next power of
#: two above the longest one), so that every replay of a run shares one compiled program.
REPLAY_SEGMENTS = 1024
#: Longest replayed segment [s]: longer ones are cut (``refine_schedule``) so that
#: :data:`REPLAY_STEPS` solver steps per segment suffice (measured on the papers' craft:
#: 1.4 steps per second in the 5 rpm flat spin, 7 per second on average over 300 s at
#: 24 N m as it spins up; a step budget shared by every plan is what lets them share the
#: program, and a replay that runs out of it fails ``ok`` and is not accepted).
REPLAY_SEGMENT_S = 1.0
#: Solver steps per replayed segment (``simulate_schedule``'s ``max_steps_per_segment``).
REPLAY_STEPS = 256


@eqx.filter_jit
def _replay(craft, omega0, thrusters, schedules):
    # Values only (gradients=False): no plan differentiates its replay.
    return jax.vmap(lambda sc: simulate_schedule(craft, omega0, thrusters, sc,
                                                 max_steps_per_segment=REPLAY_STEPS,
                                                 gradients=False))(schedules)


def replay_schedules(craft: Spacecraft, omega0, thrusters: ThrusterSet, schedules):
    """Fly each of ``schedules`` with :func:`~flatspin_jax.recovery.schedule.
    simulate_schedule`, all through one compiled program: (compact schedules, results).

    Every schedule is refined to segments of at most :data:`REPLAY_SEGMENT_S` (the same
    firing, ``refine_schedule``), padded with zero-length segments to
    max(:data:`REPLAY_SEGMENTS`, the next power of two above the longest) and flown in
    vmapped batches of :data:`REPLAY_LANES` with :data:`REPLAY_STEPS` solver steps per
    segment: the constant plan, the duty plan's pulse trains, the best synchronous laws
    and the figure's samples (app/plan_job.py) of one run all reuse one program instead
    of compiling one per schedule length. Returns the refined schedules without their
    padding (what each plan reports as simulated) and the results as one
    :class:`~flatspin_jax.recovery.schedule.ScheduleResult` of numpy arrays with a leading
    axis over ``schedules`` (``omega_boundaries`` padded: row k <= K_i of schedule i is
    the state at its boundary k)."""
    refined = [refine_schedule(sc, max_segment_s=REPLAY_SEGMENT_S) for sc in schedules]
    if not refined:
        raise ValueError("replay_schedules needs at least one schedule")
    need = max(int(r.levels.shape[0]) for r in refined)
    n_seg = max(REPLAY_SEGMENTS, 1 << (need - 1).bit_length())
    padded = [refine_schedule(r, n_segments=n_seg) for r in refined]
    f = jnp.result_type(float)
    w0 = jnp.asarray(omega0, f)
    parts = []
    for c in range(0, len(padded), REPLAY_LANES):
        chunk = padded[c:c + REPLAY_LANES]
        m = len(chunk)
        chunk = chunk + [chunk[-1]] * (REPLAY_LANES - m)
        stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *chunk)
        res = _replay(craft, w0, thrusters, stacked)
        parts.append(jax.tree.map(lambda v: np.asarray(v)[:m], res))  # noqa: B023
    out = jax.tree.map(lambda *vs: np.concatenate(vs), *parts)
    return refined, out


def _pick(res, k):
    return jax.tree.map(lambda v: v[k], res)


# -- constant firing ---------------------------------------------------------------------


def subset_torques(thrusters: ThrusterSet):
    """Every distinct torque a subset of ``thrusters`` fired together makes, each with its
    cheapest subset: (torques (M, 3) [N m], flows (M,) [kg/s], subsets: list of index
    tuples). Subsets whose torques cancel in part are never cheaper than the subset
    without them, so this is the set a least-propellant plan picks from."""
    n = thrusters.n
    if n > MAX_ENUMERATED:
        raise ValueError(f"{n} thrusters: at most {MAX_ENUMERATED} are enumerated")
    tau = np.asarray(thrusters.torques(), float)
    mdot = np.asarray(thrusters.mass_flow(), float)
    scale = max(float(np.max(np.abs(tau))), 1e-300)
    best: dict = {}
    for k in range(1, n + 1):
        for sub in itertools.combinations(range(n), k):
            T = tau[list(sub)].sum(axis=0)
            if float(np.max(np.abs(T))) < 1e-9 * scale:
                continue  # no torque: only force
            key = tuple(np.round(T / scale, 9))
            flow = float(mdot[list(sub)].sum())
            if key not in best or flow < best[key][1]:
                best[key] = (T, flow, sub)
    vals = list(best.values())
    return (np.array([v[0] for v in vals]), np.array([v[1] for v in vals]),
            [v[2] for v in vals])


def _plan_from(kind, craft, thrusters, sched, res, nu_max, torque, details):
    nu = float(res.nu_end)
    w = np.asarray(res.omega_end, float)
    return Plan(kind=kind, firings=firings_from_schedule(sched, thrusters.ids),
                propellant_kg=float(res.propellant_kg), t_sep=float(res.t_sep),
                t_end=float(res.t_end), nu_final_deg=math.degrees(nu) if math.isfinite(nu)
                else math.nan, meets_nu_max=bool(_within_nu_max(nu, nu_max)),
                torque=None if torque is None else tuple(float(v) for v in torque),
                details=details, spin_rate_x_rpm=float(rad_s_to_rpm(w[0])),
                H_end=float(_momentum(craft, w)), schedule=sched)


def _within_nu_max(nu_end, nu_max):
    """Final coast nutation <= nu_max [rad] (NaN: False); a relative 1e-6 slack for a
    cut-off located on the bound itself."""
    nu_end = np.asarray(nu_end, float)
    with np.errstate(invalid="ignore"):
        return np.isfinite(nu_end) & (nu_end <= nu_max * (1 + 1e-6))


def _acceptable(craft, omega0, res, nu_max, h_min):
    """The plans' one acceptance rule on (batched) schedule results: every segment's solve
    succeeded, recovered (a crossing), final nutation <= nu_max, and |H| kept (module
    docstring)."""
    return (np.asarray(res.ok) & _within_nu_max(res.nu_end, nu_max)
            & np.isfinite(np.asarray(res.t_sep, float))
            & _keeps_momentum(craft, omega0, np.asarray(res.omega_end), h_min))


def constant_plan(craft: Spacecraft, omega0, thrusters: ThrusterSet, *, nu_max: float,
                  t_max: float = 300.0, h_min: float = 1.0):
    """The least-propellant constant firing (module docstring) and the screening table.

    Returns (plan or None, table) with table = dict of numpy arrays over the distinct
    subset torques: ``torque`` (M, 3), ``flow`` [kg/s], ``subsets``, ``motion``
    (recovery/classify.py codes), ``t_off`` [s] (NaN: not fast, nu_max not reached by
    ``t_max``, or |H| at the cut-off below ``h_min`` |H(0)|), ``propellant`` [kg],
    ``t_sep`` [s]. Every subset torque is one solve to ``t_max`` that gives its class and
    its cut-off together (one compiled kernel, which the duty search's loss shares)."""
    T, flow, subs = subset_torques(thrusters)
    out = _constant_firings(craft, omega0, T, nu_max=nu_max, t_end=t_max)
    fast = out["motion"] == FAST_RECOVERY
    keeps = _keeps_momentum(craft, omega0, out["omega_off"], h_min)
    t_off = np.where(fast & keeps, out["t_off"], np.nan)
    prop = t_off * flow
    table = dict(torque=T, flow=flow, subsets=subs, motion=out["motion"], t_off=t_off,
                 propellant=prop, t_sep=out["t_sep"])
    if not np.any(np.isfinite(prop)):
        return None, table
    j = int(np.nanargmin(prop))
    firings = [(i, 0.0, float(t_off[j])) for i in subs[j]]
    scheds, res = replay_schedules(craft, omega0, thrusters,
                                   [schedule_from_firings(firings, thrusters.n)])
    plan = _plan_from("constant", craft, thrusters, scheds[0], _pick(res, 0), nu_max, T[j],
                      {"subset": [thrusters.ids[i] for i in subs[j]],
                       "cut_off_s": float(t_off[j])})
    return plan, table


def _momentum(craft, w):
    return np.linalg.norm(np.asarray(craft.inertia, float) * np.asarray(w, float), axis=-1)


def _keeps_momentum(craft, omega0, w_end, h_min):
    """|H(w_end)| >= h_min |H(omega0)| (NaN states: False); a relative 1e-9 slack for
    plans that exactly keep it."""
    with np.errstate(invalid="ignore"):
        return _momentum(craft, w_end) >= h_min * _momentum(craft, omega0) * (1 - 1e-9)


# -- duty-cycled firing ------------------------------------------------------------------


def _constant_firing(craft, omega0, torque, nu_max, t_end, options):
    """One constant firing of ``torque`` [N m] from ``omega0`` solved to ``t_end`` [s]:
    (cut-off event (first + to - zero of sin^2 nu_coast - sin^2 nu_max, design/burn.py),
    motion code, state at the cut-off [rad/s], crossing event, solve ok).

    The motion class from its three events only (recovery/classify.py's rule, fed as
    metrics_from_trajectory feeds it): the full metrics' other events and their
    dE_max(inf) tail fit, never read here, would be most of the compile and the run."""
    traj = simulate(craft, omega0, torque, t_end=t_end, options=options)
    s2 = jnp.sin(nu_max) ** 2
    off = find_event(traj, lambda y: sin2_coast_nutation(craft, y) - s2, "down")

    def w1_rate(y):
        return euler_rates(traj.inertia, traj.torque, y)[0]

    first = find_event(traj, w1_rate, "up")
    second = find_event(traj, w1_rate, "up", after_index=first.index + 1)
    sep = find_event(traj, lambda y: delta_E_sep(craft, y), "down")
    t_second = jnp.where(first.found & second.found, second.t, jnp.nan)
    ok = traj.ok & craft.is_valid() & (delta_E_sep(craft, traj.ys[0]) > 0)
    code = motion_code_of(sep.found, sep.t, t_second, ok)
    y_off = traj.evaluate(jnp.where(off.found, off.t, 0.0))
    return off, code, y_off, sep, traj.ok


def _constant_kernel(batch, inertia, omega0, nu_max, t_end):
    """:func:`_constant_firing` of a batch of torques (``recovery.evaluate.map_padded``):
    the cut-off t_off [s] (NaN: not reached or the solve failed), the motion code, the
    state at the cut-off and the crossing t_sep [s] (NaN: none)."""
    (torques,) = batch
    craft = Spacecraft(inertia[0], inertia[1], inertia[2])

    def one(T):
        off, code, y_off, sep, ok = _constant_firing(craft, omega0, T, nu_max, t_end,
                                                     EVALUATION_OPTIONS)
        found = off.found & ok
        return {"t_off": jnp.where(found, off.t, jnp.nan), "motion": code,
                "omega_off": jnp.where(found, y_off, jnp.nan),
                "t_sep": jnp.where(sep.found, sep.t, jnp.nan)}

    return jax.vmap(one)(torques)


def _constant_firings(craft, omega0, torques, *, nu_max, t_end):
    """:func:`_constant_kernel` over ``torques`` (M, 3) [N m]: dict of numpy arrays.

    The batch is sorted by |T| before it is cut into the kernel's chunks: a vmapped
    solve takes as many steps as its slowest lane, and the step count grows with the
    spin-up, i.e. with |T|, so similar torques share a chunk."""
    f = jnp.result_type(float)
    T = np.asarray(torques, f)
    order = np.argsort(np.linalg.norm(T, axis=1), kind="stable")
    out = map_padded(_constant_kernel, (T[order],), jnp.asarray(craft.inertia, f),
                     jnp.asarray(omega0, f), dynamic_scalar(nu_max), dynamic_scalar(t_end))
    back = np.empty_like(order)
    back[order] = np.arange(order.size)
    return {k: v[back] for k, v in out.items()}


@forward_grad
def duty_loss(u, lane, data):
    """Propellant of the averaged duty-cycled firing, t_off(T(u)) sum u_i mdot_i, over
    ``data["p_ref"]`` [kg]; +inf where the averaged recovery is not fast or the cut-off is
    not reached by ``lane["t_end"]``, or |H| at the cut-off is below ``data["H_min"]`` (the
    guarded Adam then backs off). ``lane`` = {"tau" (p, 3) [N m], "mdot" (p,) [kg/s],
    "lo"/"hi" (p,) the duty box, "t_end" [s] the horizon}; ``data`` = {"inertia",
    "omega0", "nu_max", "p_ref", "H_min"}. Module level: a second search reuses the
    compiled Adam step; forward-mode gradients (design/adam.py ``forward_grad``)."""
    i = data["inertia"]
    craft = Spacecraft(i[0], i[1], i[2])
    off, code, y_off, _, ok = _constant_firing(craft, data["omega0"], u @ lane["tau"],
                                               data["nu_max"], lane["t_end"], FORWARD)
    H_off = jnp.linalg.norm(i * y_off)
    good = off.found & (code == FAST_RECOVERY) & ok & (H_off >= data["H_min"])
    J = off.t * jnp.dot(u, lane["mdot"]) / data["p_ref"]
    return jnp.where(good, J, jnp.inf)

def duty_plan(craft: Spacecraft, omega0, thrusters: ThrusterSet, table: dict, *,
              nu_max: float, t_max: float = 300.0, h_min: float = 1.0, n_starts: int = 3,
              max_steps: int = 30, pwm_period_s: float = 1.0, progress: bool = False):
    """The least-propellant duty-cycled firing (module docstring), started from the
    ``n_starts`` cheapest constant subsets of ``table`` (:func:`constant_plan`).
    Returns (plan or None, candidates [(label, propellant, t_end)])."""
    prop = np.asarray(table["propellant"])
    # Distinct starts: from a pure flat spin the mirror (T1, T2, T3) -> (-T1, -T2, T3) of a
    # subset (a symmetry of the Euler equations, batch/taylor.py) costs exactly the same
    # propellant and would only repeat its lane; equal costs are skipped.
    order = []
    for j in np.argsort(np.where(np.isfinite(prop), prop, np.inf)):
        if not np.isfinite(prop[j]) or len(order) == n_starts:
            break
        if all(abs(prop[j] - prop[k]) > 1e-9 * prop[k] for k in order):
            order.append(int(j))
    if not order:
        return None, []
    tau_all = np.asarray(thrusters.torques(), float)
    mdot_all = np.asarray(thrusters.mass_flow(), float)
    # Thrusters of equal torque and flow (the two halves of a couple's side, say) enter the
    # averaged torque and the propellant only through the sum of their duties: one duty per
    # such group (shared by its members, so a couple stays a pure couple) removes the
    # directions along which the loss is flat.
    scale = float(np.max(np.abs(tau_all)))
    groups: dict = {}
    for i in sorted({i for j in order for i in table["subsets"][j]}):
        key = (tuple(np.round(tau_all[i] / scale, 9)), round(mdot_all[i] / mdot_all.max(), 9))
        groups.setdefault(key, []).append(i)
    members = list(groups.values())
    p = len(members)
    tau_g = np.array([tau_all[m].sum(axis=0) for m in members])
    mdot_g = np.array([mdot_all[m].sum() for m in members])
    x0 = np.array([[len(set(m) & set(table["subsets"][j])) / len(m) for m in members]
                   for j in order])
    box = (x0 > 0).astype(float)  # each lane keeps its start's support
    f = jnp.result_type(float)
    lanes = {"tau": np.broadcast_to(tau_g, (len(order), p, 3)),
             "mdot": np.broadcast_to(mdot_g, (len(order), p)),
             "lo": np.zeros((len(order), p)), "hi": box}
    # The loss needs the trajectory only up to the cut-off (the class is settled by then:
    # the crossing and the second w1 minimum come first), so each lane solves to 1.5
    # times its own start's cut-off instead of t_max (41 s instead of 300 s for the best
    # start on the papers' craft); a lane whose cut-off would move past that counts as a
    # jump and backs off. The lanes run one after the other: a vmapped solve takes the
    # steps of its slowest lane, and the spin-up makes a late start's horizon cost 30
    # times the best one's (measured: 1861 steps against 59 on the papers' craft).
    lanes["t_end"] = np.array([min(t_max, 1.5 * float(table["t_off"][j])) for j in order])
    data = {"inertia": jnp.asarray(craft.inertia, f), "omega0": jnp.asarray(omega0, f),
            "nu_max": jnp.asarray(nu_max, f), "p_ref": jnp.asarray(prop[order[0]], f),
            "H_min": jnp.asarray(h_min * _momentum(craft, omega0) * (1 - 1e-9), f)}
    opts = AdamOptions(learning_rate=0.2, decay=0.95, max_steps=max_steps, tol=1e-3,
                       jump=0.02)
    lane_runs = [projected_adam(duty_loss, x0[r:r + 1], clip_to_box,
                                {k: jnp.asarray(v[r:r + 1], f) for k, v in lanes.items()},
                                data,
                                options=opts, progress=progress, label="u", unit="")
                 for r in range(len(order))]
    run_x = np.concatenate([q.x for q in lane_runs])
    run_value = np.concatenate([q.value for q in lane_runs])
    cands = []
    # The averaged optimum of a lane may sit where the coast nutation only just dips
    # under nu_max, a dip that the pulses (off the average by O(P / T_nut)) can miss:
    # the lanes are tried best first until one's pulse train meets nu_max.
    plan = None
    for r in np.argsort(np.where(np.isfinite(run_value), run_value, np.inf)):
        if not np.isfinite(run_value[r]):
            break
        u = {i: float(run_x[r, c]) for c in range(p) if run_x[r, c] > 1e-3
             for i in members[c]}
        # The loss is t_off(u) sum u_i mdot_i / p_ref at the best point: the averaged
        # cut-off without another burn solve, unless a duty <= 1e-3 was dropped above.
        t_avg = None
        if np.all((run_x[r] > 1e-3) | (run_x[r] == 0.0)):
            t_avg = float(run_value[r]) * float(prop[order[0]]) / float(run_x[r] @ mdot_g)
        found = _pulsed(craft, omega0, thrusters, u, nu_max, t_max, pwm_period_s, h_min,
                        t_avg)
        if found is not None:
            sched, res, details = found
            details["adam_steps"] = int(lane_runs[r].steps)
            plan = _plan_from("duty", craft, thrusters, sched, res, nu_max,
                              sum(u[i] * tau_all[i] for i in u), details)
            break
    if plan is None:
        return None, cands
    cands.append(("duty", float(res.propellant_kg), float(res.t_end)))
    return plan, cands


def _pulsed(craft, omega0, thrusters, u, nu_max, t_max, pwm_period_s, h_min, t_avg=None):
    """The pulse train of duty cycles ``u`` {index: duty} whose coast nutation first
    meets nu_max: (schedule, result, details) or None. Cut-offs at whole PWM periods from
    3 periods before the averaged cut-off ``t_avg`` [s] (None: one more solve finds it) to
    12 after it, flown as one replay batch."""
    if t_avg is None:
        tau = np.asarray(thrusters.torques(), float)
        T_avg = sum(u[i] * tau[i] for i in u)
        t_avg = float(_constant_firings(craft, omega0, T_avg[None], nu_max=nu_max,
                                        t_end=t_max)["t_off"][0])
    if not math.isfinite(t_avg):
        return None
    # PWM period: pwm_period_s, or longer where a pulse u_i P would be shorter than the
    # thruster's minimum on-time.
    period = max([pwm_period_s] + [float(thrusters.min_on_s[i]) / u[i] for i in u])
    u_vec = np.zeros(thrusters.n)
    for i, v in u.items():
        u_vec[i] = v
    k0 = max(1, int(math.floor(t_avg / period)) - 3)
    cuts = [(k0 + k) * period for k in range(REPLAY_LANES)]
    trains = [pulse_train(Schedule(boundaries=jnp.asarray([0.0, c]),
                                   levels=jnp.asarray(u_vec[None])), period)
              for c in cuts]
    scheds, out = replay_schedules(craft, omega0, thrusters, trains)
    meets = _acceptable(craft, omega0, out, nu_max, h_min)
    if not meets.any():
        return None
    k = int(np.argmax(meets))
    details = {"duty": {thrusters.ids[i]: v for i, v in u.items()}, "pwm_period_s": period,
               "averaged_cut_off_s": t_avg, "pulsed_cut_off_s": cuts[k]}
    return scheds[k], _pick(out, k), details


# -- synchronous firing ------------------------------------------------------------------


def synchronous_laws(craft: Spacecraft, thrusters: ThrusterSet, nu_max: float) -> SyncLaw:
    """The grid of :class:`SyncLaw` parameters searched (one batch, 81 laws).

    Scale: r0 = ((B - A)/B) max_i |tau_i|^2 / A [N m/s^2], the growth rate of a thruster's
    dE_sep rate when it fires from a pure flat spin (w1 = m1 t). The law decides on the
    rates predicted ``lead_s`` ahead, so from a flat spin a thruster starts only if its
    threshold is below r0 lead_s (recovery/schedule.py): recover_rate = f r0 lead_s with
    f in {0, 0.3, 0.6}; damp_rate = g r0 (1 s) with g in {0, 0.1, 0.3}; lead_s in {0.25,
    0.5, 1} s; switch_margin in {0.3, 0.6, 0.9}."""
    A, B = float(craft.A), float(craft.B)
    tau = np.asarray(thrusters.torques(), float)
    r0 = (B - A) / B * float(np.max(np.sum(tau ** 2, axis=1))) / A
    g = np.array(list(itertools.product((0.0, 0.3, 0.6), (0.0, 0.1, 0.3), (0.25, 0.5, 1.0),
                                        (0.3, 0.6, 0.9))), float)
    f = jnp.result_type(float)
    return SyncLaw(recover_rate=jnp.asarray(g[:, 0] * r0 * g[:, 2], f),
                   damp_rate=jnp.asarray(g[:, 1] * r0, f), lead_s=jnp.asarray(g[:, 2], f),
                   switch_margin=jnp.asarray(g[:, 3], f), nu_max=jnp.full(len(g), nu_max, f))


@eqx.filter_jit
def _sync_search(craft, omega0, thrusters, laws, t_max, control_period):
    """Every law of the batch ``laws`` flown (``synchronous_firing``, vmapped): the
    schedules, the end states, ok, and per law the propellant [kg], dE_sep at the end
    [N m] and the coast nutation after it [rad]."""
    scheds, w_end, ok = jax.vmap(lambda law: synchronous_firing(
        craft, omega0, thrusters, law, t_max=t_max, control_period=control_period))(laws)
    mdot = thrusters.mass_flow().astype(w_end.dtype)
    prop = jnp.sum(scheds.levels * scheds.durations[..., None] * mdot, axis=(-2, -1))
    sep_end = jax.vmap(lambda y: delta_E_sep(craft, y))(w_end)
    nu_end = jax.vmap(lambda y: coast_nutation_angle(craft, y))(w_end)
    return scheds, w_end, ok, prop, sep_end, nu_end


def synchronous_plan(craft: Spacecraft, omega0, thrusters: ThrusterSet, *, nu_max: float,
                     t_max: float = 600.0, control_period: float = 0.1, h_min: float = 1.0):
    """The least-propellant synchronous plan over the law grid of
    :func:`synchronous_laws` (module docstring). Returns (plan or None, candidates).

    Every law is flown once (``synchronous_firing``: its schedule and end state; from
    above the separatrix an end below it means a crossing), and the laws that meet
    nu_max and keep |H| are replayed, least propellant first, in batches of
    :data:`REPLAY_LANES` (:func:`replay_schedules`, which locates the crossing): the plan
    is the first whose replay meets the acceptance rule too."""
    laws = synchronous_laws(craft, thrusters, nu_max)
    w0 = jnp.asarray(omega0, jnp.result_type(float))
    scheds, w_end, ok, prop, sep_end, nu_end = jax.tree.map(
        np.asarray, _sync_search(craft, w0, thrusters, laws, float(t_max),
                                 float(control_period)))
    t_end = np.asarray(scheds.boundaries)[:, -1]
    with np.errstate(invalid="ignore"):
        nu_end = np.where(sep_end < 0, nu_end, np.nan)
    meets = (ok & _within_nu_max(nu_end, nu_max)
             & _keeps_momentum(craft, omega0, w_end, h_min))
    names = ["recover_rate", "damp_rate", "switch_margin", "lead_s"]
    cands = [(f"synchronous law {k}", float(prop[k]), float(t_end[k]))
             for k in range(len(prop)) if meets[k]]
    order = [int(k) for k in np.argsort(np.where(meets, prop, np.inf), kind="stable")
             if meets[k]]
    for c in range(0, len(order), REPLAY_LANES):
        ks = order[c:c + REPLAY_LANES]
        # Each law's firings as one schedule between its switch times (the control
        # instants without a switch are no switch times: fewer, longer segments).
        trains = [schedule_from_firings(
            [(int(f["thruster"]), f["t_on"], f["t_off"]) for f in
             firings_from_schedule(_pick(scheds, k))], thrusters.n) for k in ks]
        flown, res = replay_schedules(craft, omega0, thrusters, trains)
        good = _acceptable(craft, omega0, res, nu_max, h_min)
        if not good.any():
            continue
        r = int(np.argmax(good))
        k = ks[r]
        params = {nm: float(np.asarray(getattr(laws, nm))[k]) for nm in names}
        params["control_period_s"] = control_period
        plan = _plan_from("synchronous", craft, thrusters, flown[r], _pick(res, r), nu_max,
                          None, {"law": params, "laws_searched": int(len(prop)),
                                 "laws_meeting_nu_max": int(meets.sum())})
        return plan, cands
    return None, cands


# -- the comparison ----------------------------------------------------------------------


def pareto_indices(prop, times) -> list[int]:
    """Indices of the candidates not dominated in (propellant, time) (both minimised;
    NaN entries never on the front; one index per distinct point), ordered by
    propellant."""
    prop, times = np.asarray(prop, float), np.asarray(times, float)
    ok = np.isfinite(prop) & np.isfinite(times)
    out = []
    for i in np.argsort(np.where(ok, prop, np.inf)):
        if not ok[i] or any(prop[j] == prop[i] and times[j] == times[i] for j in out):
            continue  # one entry per point
        if not any((prop[j] <= prop[i]) & (times[j] <= times[i])
                   & ((prop[j] < prop[i]) | (times[j] < times[i])) for j in np.flatnonzero(ok)):
            out.append(int(i))
    return out


def plan_recovery(craft_file: CraftFile, *, omega0=None, nu_max_deg: float = 5.0,
                  t_max: float = 300.0, sync_t_max: float = 600.0,
                  kinds=("constant", "duty", "synchronous"), h_min: float = 1.0,
                  duty_steps: int = 30, progress: bool = False) -> PlanResult:
    """Plans of every kind for ``craft_file`` (its thrusters, inertia and measured rates,
    or ``omega0`` [rad/s] instead) with final coast nutation <= ``nu_max_deg`` [deg];
    ``t_max`` [s] the horizon of the constant and duty firings, ``sync_t_max`` [s] of the
    synchronous law, ``h_min`` the fraction of |H(0)| every plan must keep (module
    docstring), ``duty_steps`` the most Adam steps of the duty search (30: on the papers'
    craft the next 30 steps gain another 0.9 % of propellant, measured). The
    recommended plan is the one with the least propellant among
    those meeting nu_max (module docstring)."""
    if not isinstance(craft_file, CraftFile):
        raise ValueError(f"craft_file must be a CraftFile, got {type(craft_file).__name__}")
    if not (isinstance(nu_max_deg, (int, float)) and 0.0 < nu_max_deg < 90.0):
        raise ValueError(f"nu_max_deg must be in (0, 90) deg, got {nu_max_deg!r}")
    for name, v in (("t_max", t_max), ("sync_t_max", sync_t_max)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number [s], got {v!r}")
    if not (isinstance(h_min, (int, float)) and 0.0 <= h_min < 10.0):
        raise ValueError(f"h_min must be a fraction of |H(0)| in [0, 10), got {h_min!r}")
    unknown = set(kinds) - {"constant", "duty", "synchronous"}
    if unknown:
        raise ValueError(f"unknown plan kinds {sorted(unknown)}")
    craft = craft_file.spacecraft()
    w0 = np.asarray(craft_file.omega0 if omega0 is None else omega0, float)
    if w0.shape != (3,) or not np.all(np.isfinite(w0)):
        raise ValueError(f"omega0 needs 3 finite rates [rad/s], got {omega0!r}")
    if not float(delta_E_sep(craft, jnp.asarray(w0))) > 0:
        raise ValueError("omega0 is not a spin about the major axis (dE_sep <= 0): nothing "
                         "to recover")
    thr = craft_file.thrusters
    nu_max = math.radians(nu_max_deg)
    plans, cands, timing, notes = [], [], {}, []

    def log(msg):
        if progress:
            print(msg, flush=True)

    t0 = time.perf_counter()
    table = None
    if "constant" in kinds or "duty" in kinds:
        log("constant firing: every distinct subset torque solved to its cut-off ...")
        plan, table = constant_plan(craft, w0, thr, nu_max=nu_max, t_max=t_max, h_min=h_min)
        cands += [(f"constant {'+'.join(thr.ids[i] for i in table['subsets'][j])}",
                   float(table["propellant"][j]), float(table["t_off"][j]))
                  for j in range(len(table["propellant"]))
                  if np.isfinite(table["propellant"][j])]
        if plan is not None and "constant" in kinds:
            plans.append(plan)
        elif plan is None:
            n_fast = int(np.sum(table["motion"] == FAST_RECOVERY))
            big = float(np.max(np.linalg.norm(table["torque"], axis=1)))
            notes.append(f"constant: {n_fast} of {len(table['motion'])} distinct subset "
                         f"torques (largest |T| = {big:.3g} N m) recover fast, none of them "
                         f"reaches nu <= {nu_max_deg:g} deg within t_max = {t_max:g} s "
                         f"keeping |H| >= {h_min:g} |H(0)|"
                         if n_fast else
                         f"constant: no subset of the {thr.n} thrusters recovers fast when "
                         f"fired together (largest |T| = {big:.3g} N m)")
        timing["constant_s"] = time.perf_counter() - t0
    if "duty" in kinds and table is not None:
        t1 = time.perf_counter()
        log("duty-cycled firing: projected Adam on the duty cycles ...")
        plan, c = duty_plan(craft, w0, thr, table, nu_max=nu_max, t_max=t_max,
                            h_min=h_min, max_steps=duty_steps, progress=progress)
        cands += c
        if plan is not None:
            plans.append(plan)
        else:
            notes.append("duty: no duty-cycled firing starts from a feasible constant subset"
                         if not np.any(np.isfinite(table["propellant"])) else
                         "duty: no pulse train met nu_max near the averaged cut-off")
        timing["duty_s"] = time.perf_counter() - t1
    if "synchronous" in kinds:
        t1 = time.perf_counter()
        log("synchronous firing: grid of on/off laws in one batch ...")
        plan, c = synchronous_plan(craft, w0, thr, nu_max=nu_max, t_max=sync_t_max,
                                   h_min=h_min)
        cands += c
        if plan is not None:
            plans.append(plan)
        else:
            notes.append(f"synchronous: no law of the grid reaches nu <= {nu_max_deg:g} deg "
                         f"within sync_t_max = {sync_t_max:g} s keeping |H| >= {h_min:g} "
                         "|H(0)|")
        timing["synchronous_s"] = time.perf_counter() - t1
    ok = [k for k, p in enumerate(plans) if p.meets_nu_max]
    rec = min(ok, key=lambda k: plans[k].propellant_kg) if ok else None
    front = pareto_indices([c[1] for c in cands], [c[2] for c in cands])
    return PlanResult(plans=plans, recommended=rec, candidates=cands, pareto=front,
                      nu_max_deg=float(nu_max_deg), timing=timing, notes=notes)
