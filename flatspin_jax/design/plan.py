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
  Subsets are screened with the Taylor batch engine (batch/taylor.py): every non-empty
  subset is reduced to its torque sum, subsets of equal torque to the cheapest one (least
  total flow), and only torques whose constant firing is a *fast* recovery
  (recovery/classify.py) are kept; their cut-offs come from one batch of burn solves
  (``evaluate_burns``). The plan is the least-propellant one, m = t_off sum_S mdot_i.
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
"""

from __future__ import annotations

import itertools
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..batch.taylor import classify_batch
from ..physics.body import Spacecraft, delta_E_sep
from ..physics.thrusters import CraftFile, ThrusterSet
from ..physics.units import rad_s_to_rpm
from ..recovery.classify import FAST_RECOVERY, is_fast
from ..recovery.events import find_event, metrics_from_trajectory
from ..recovery.schedule import (
    Schedule,
    SyncLaw,
    firings_from_schedule,
    pulse_train,
    schedule_from_firings,
    simulate_schedule,
    synchronous_schedule,
)
from ..recovery.simulate import simulate
from .adam import FORWARD, AdamOptions, clip_to_box, forward_grad, projected_adam
from .burn import evaluate_burns, sin2_coast_nutation

__all__ = ["Plan", "PlanResult", "plan_recovery", "constant_plan", "duty_plan",
           "synchronous_plan", "synchronous_laws", "subset_torques", "pareto_indices"]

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
    """The plans' one acceptance rule on (batched) schedule results: recovered (a
    crossing), final nutation <= nu_max, and |H| kept (module docstring)."""
    return (_within_nu_max(res.nu_end, nu_max) & np.isfinite(np.asarray(res.t_sep, float))
            & _keeps_momentum(craft, omega0, np.asarray(res.omega_end), h_min))


def constant_plan(craft: Spacecraft, omega0, thrusters: ThrusterSet, *, nu_max: float,
                  t_max: float = 300.0, h_min: float = 1.0):
    """The least-propellant constant firing (module docstring) and the screening table.

    Returns (plan or None, table) with table = dict of numpy arrays over the distinct
    subset torques: ``torque`` (M, 3), ``flow`` [kg/s], ``subsets``, ``motion`` (Taylor
    engine codes), ``t_off`` [s] (NaN: not fast, nu_max not reached by ``t_max``, or |H|
    at the cut-off below ``h_min`` |H(0)|), ``propellant`` [kg]."""
    T, flow, subs = subset_torques(thrusters)
    cls = classify_batch(craft, omega0, T, t_end=t_max)
    fast = np.asarray(cls.motion) == FAST_RECOVERY
    t_off = np.full(len(T), np.nan)
    t_sep = np.asarray(cls.t_sep, float)
    if fast.any():
        bm = evaluate_burns(craft, omega0, T[fast], nu_max=nu_max, t_end=t_max)
        keeps = _keeps_momentum(craft, omega0, np.asarray(bm.omega_off), h_min)
        t_off[fast] = np.where(np.asarray(bm.found) & keeps, np.asarray(bm.t_off), np.nan)
    prop = t_off * flow
    table = dict(torque=T, flow=flow, subsets=subs, motion=np.asarray(cls.motion),
                 t_off=t_off, propellant=prop, t_sep=t_sep)
    if not np.any(np.isfinite(prop)):
        return None, table
    j = int(np.nanargmin(prop))
    firings = [(i, 0.0, float(t_off[j])) for i in subs[j]]
    sched = schedule_from_firings(firings, thrusters.n)
    res = simulate_schedule(craft, omega0, thrusters, sched)
    plan = _plan_from("constant", craft, thrusters, sched, res, nu_max, T[j],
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


@forward_grad
def duty_loss(u, lane, data):
    """Propellant of the averaged duty-cycled firing, t_off(T(u)) sum u_i mdot_i, over
    ``data["p_ref"]`` [kg]; +inf where the averaged recovery is not fast or the cut-off is
    not reached, or |H| at the cut-off is below ``data["H_min"]`` (the guarded Adam then
    backs off). ``lane`` = {"tau" (p, 3) [N m], "mdot" (p,) [kg/s], "lo"/"hi" (p,) the
    duty box}; ``data`` = {"inertia", "omega0", "nu_max", "t_end", "p_ref", "H_min"}.
    Module level: a second search reuses the compiled Adam step."""
    i = data["inertia"]
    craft = Spacecraft(i[0], i[1], i[2])
    T = u @ lane["tau"]
    traj = simulate(craft, data["omega0"], T, t_end=data["t_end"], options=FORWARD)
    s2 = jnp.sin(data["nu_max"]) ** 2
    off = find_event(traj, lambda y: sin2_coast_nutation(craft, y) - s2, "down")
    m = metrics_from_trajectory(craft, traj, nan_gradients=False)
    H_off = jnp.linalg.norm(i * traj.evaluate(jnp.where(off.found, off.t, 0.0)))
    good = off.found & is_fast(m) & traj.ok & (H_off >= data["H_min"])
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
    lanes = {"tau": jnp.asarray(np.broadcast_to(tau_g, (len(order), p, 3)), f),
             "mdot": jnp.asarray(np.broadcast_to(mdot_g, (len(order), p)), f),
             "lo": jnp.zeros((len(order), p), f), "hi": jnp.asarray(box, f)}
    # The loss needs the trajectory only up to the cut-off (the class is settled by then:
    # the crossing and the second w1 minimum come first), so it solves to 1.5 times the
    # latest start's cut-off instead of t_max (68 s instead of 300 s on the papers'
    # craft); a lane whose cut-off would move past that counts as a jump and backs off.
    horizon = min(t_max, 1.5 * max(float(table["t_off"][j]) for j in order))
    data = {"inertia": jnp.asarray(craft.inertia, f), "omega0": jnp.asarray(omega0, f),
            "nu_max": jnp.asarray(nu_max, f), "t_end": jnp.asarray(horizon, f),
            "p_ref": jnp.asarray(prop[order[0]], f),
            "H_min": jnp.asarray(h_min * _momentum(craft, omega0) * (1 - 1e-9), f)}
    run = projected_adam(duty_loss, x0, clip_to_box, lanes, data,
                         options=AdamOptions(learning_rate=0.2, decay=0.95,
                                             max_steps=max_steps,
                                             tol=1e-3, jump=0.02),
                         progress=progress, label="u", unit="")
    cands = []
    # The averaged optimum of a lane may sit where the coast nutation only just dips
    # under nu_max, a dip that the pulses (off the average by O(P / T_nut)) can miss:
    # the lanes are tried best first until one's pulse train meets nu_max.
    plan = None
    for r in np.argsort(np.where(np.isfinite(run.value), run.value, np.inf)):
        if not np.isfinite(run.value[r]):
            break
        u = {i: float(run.x[r, c]) for c in range(p) if run.x[r, c] > 1e-3
             for i in members[c]}
        found = _pulsed(craft, omega0, thrusters, u, nu_max, t_max, pwm_period_s, h_min)
        if found is not None:
            sched, res, details = found
            details["adam_steps"] = int(run.steps)
            plan = _plan_from("duty", craft, thrusters, sched, res, nu_max,
                              sum(u[i] * tau_all[i] for i in u), details)
            break
    if plan is None:
        return None, cands
    cands.append(("duty", float(res.propellant_kg), float(res.t_end)))
    return plan, cands


def _pulsed(craft, omega0, thrusters, u, nu_max, t_max, pwm_period_s, h_min):
    """The pulse train of duty cycles ``u`` {index: duty} whose coast nutation first
    meets nu_max: (schedule, result, details) or None. Cut-offs at whole PWM periods from
    3 periods before the averaged cut-off to 12 after it, simulated as one batch."""
    tau = np.asarray(thrusters.torques(), float)
    T_avg = sum(u[i] * tau[i] for i in u)
    bm = evaluate_burns(craft, omega0, T_avg[None], nu_max=nu_max, t_end=t_max)
    t_avg = float(bm.t_off[0])
    if not math.isfinite(t_avg):
        return None
    # PWM period: pwm_period_s, or longer where a pulse u_i P would be shorter than the
    # thruster's minimum on-time.
    period = max([pwm_period_s] + [float(thrusters.min_on_s[i]) / u[i] for i in u])
    u_vec = np.zeros(thrusters.n)
    for i, v in u.items():
        u_vec[i] = v
    k0 = max(1, int(math.floor(t_avg / period)) - 3)
    cuts = [(k0 + k) * period for k in range(16)]
    # Segment count rounded up to a power of two: few distinct compiled shapes.
    need = 2 * len(u) * (int(math.ceil(cuts[-1] / period)) + 1) + 2
    n_seg = 1 << (need - 1).bit_length()
    trains = [pulse_train(Schedule(boundaries=jnp.asarray([0.0, c]),
                                   levels=jnp.asarray(u_vec[None])), period, n_segments=n_seg)
              for c in cuts]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *trains)
    out = jax.vmap(lambda sc: simulate_schedule(craft, omega0, thrusters, sc,
                                                max_steps_per_segment=256))(stacked)
    meets = _acceptable(craft, omega0, out, nu_max, h_min)
    if not meets.any():
        return None
    k = int(np.argmax(meets))
    details = {"duty": {thrusters.ids[i]: v for i, v in u.items()}, "pwm_period_s": period,
               "averaged_cut_off_s": t_avg, "pulsed_cut_off_s": cuts[k]}
    return trains[k], jax.tree.map(lambda v: np.asarray(v)[k], out), details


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


def synchronous_plan(craft: Spacecraft, omega0, thrusters: ThrusterSet, *, nu_max: float,
                     t_max: float = 600.0, control_period: float = 0.1, h_min: float = 1.0):
    """The least-propellant synchronous plan over the law grid of
    :func:`synchronous_laws` (module docstring). Returns (plan or None, candidates)."""
    laws = synchronous_laws(craft, thrusters, nu_max)

    def one(law):
        return synchronous_schedule(craft, omega0, thrusters, law, t_max=t_max,
                                    control_period=control_period)

    scheds, res = jax.vmap(one)(laws)
    prop = np.asarray(res.propellant_kg)
    t_end = np.asarray(res.t_end)
    meets = _acceptable(craft, omega0, res, nu_max, h_min)
    names = ["recover_rate", "damp_rate", "switch_margin", "lead_s"]
    cands = [(f"synchronous law {k}", float(prop[k]), float(t_end[k]))
             for k in range(len(prop)) if meets[k]]
    if not meets.any():
        return None, cands
    k = int(np.argmin(np.where(meets, prop, np.inf)))
    sched = jax.tree.map(lambda v: np.asarray(v)[k], scheds)
    one_res = jax.tree.map(lambda v: np.asarray(v)[k], res)
    params = {nm: float(np.asarray(getattr(laws, nm))[k]) for nm in names}
    params["control_period_s"] = control_period
    plan = _plan_from("synchronous", craft, thrusters, sched, one_res, nu_max,
                      None, {"law": params, "laws_searched": int(len(prop)),
                             "laws_meeting_nu_max": int(meets.sum())})
    return plan, cands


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
        log("constant firing: every thruster subset screened with the batch engine ...")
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
