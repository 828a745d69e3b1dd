"""Independent scipy reference for the tests (no flatspin_jax import on purpose).

Everything here is written out by hand from the papers and solved with
``scipy.integrate.solve_ivp`` (DOP853, rtol = 1e-12, atol = 1e-14), so the library is
checked against code that shares none of its modules:

* :func:`euler_rhs` - the Euler equations (000 eq. 1 with its (1c) slip corrected:
  C w3' + (B - A) w1 w2 = T3);
* :func:`reference_events` - the recovery events of flatspin_jax/recovery/events.py as scipy
  events: first local minimum of w1 (w1' from - to +), the separatrix crossing
  dE_sep = H^2/2B - E from + to -, the first w3 = 0 and the first w2 = 0 after it;
* :func:`critical_torque_T1` - the critical T1* of 000 eqs. (26)-(27), generalised to a
  nutated initial state, by ``brentq``;
* :func:`long_run_asymptotes` - dE_max(inf) and t_s from a long run by plain tail means;
* :func:`turning_angle_run` - the Euler equations augmented with u' = w1 (001 eq. 36c).

Units: inertias kg m^2, rates rad/s, torques N m, times s, energies N m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

RTOL = 1e-12
ATOL = 1e-14
PAPER_INERTIA = (200.0, 300.0, 400.0)  # 000 eq. (23)


def rpm(x: float) -> float:
    """rev/min to rad/s."""
    return x * 2.0 * math.pi / 60.0


def flat_spin_state(spin_rpm: float = 5.0, sign: float = 1.0) -> np.ndarray:
    """Pure flat spin (0, 0, +-Omega0) [rad/s]; 5 rpm is the papers' case (000 eq. 24)."""
    return np.array([0.0, 0.0, sign * rpm(spin_rpm)])


# -- the Euler equations and their invariants --------------------------------------------


def euler_rhs(t, w, A, B, C, T1, T2, T3):
    """w' [rad/s^2] of A w1' + (C-B) w2 w3 = T1, B w2' - (C-A) w1 w3 = T2,
    C w3' + (B-A) w1 w2 = T3."""
    w1, w2, w3 = w[0], w[1], w[2]
    return np.array(
        [
            (T1 - (C - B) * w2 * w3) / A,
            (T2 + (C - A) * w1 * w3) / B,
            (T3 - (B - A) * w1 * w2) / C,
        ]
    )


def energy(inertia, w):
    A, B, C = inertia
    w = np.asarray(w)
    return 0.5 * (A * w[..., 0] ** 2 + B * w[..., 1] ** 2 + C * w[..., 2] ** 2)


def h2(inertia, w):
    A, B, C = inertia
    w = np.asarray(w)
    return (A * w[..., 0]) ** 2 + (B * w[..., 1]) ** 2 + (C * w[..., 2]) ** 2


def dE_max(inertia, w):
    """H^2/2A - E in the sum-of-squares form (001 eq. 20a) [N m]."""
    A, B, C = inertia
    w = np.asarray(w)
    return (B * (B - A) * w[..., 1] ** 2 + C * (C - A) * w[..., 2] ** 2) / (2.0 * A)


def dE_sep(inertia, w):
    """H^2/2B - E (001 eq. 20b) [N m]: > 0 about z, < 0 about x."""
    A, B, C = inertia
    w = np.asarray(w)
    return (C * (C - B) * w[..., 2] ** 2 - A * (B - A) * w[..., 0] ** 2) / (2.0 * B)


# -- events -------------------------------------------------------------------------------


@dataclass
class RefEvents:
    """Event times [s] (NaN when absent) and the scipy solution (dense output)."""

    t_first_min_w1: float
    t_second_min_w1: float
    t_sep: float
    t_w3_zero: float
    t_w2_zero: float
    sol: object

    def w1(self, t: float) -> float:
        return float(self.sol.sol(t)[0]) if np.isfinite(t) else math.nan


def _first(ts, after=-math.inf):
    ts = [t for t in np.asarray(ts) if t > after]
    return float(ts[0]) if ts else math.nan


def reference_events(inertia, omega0, torque, *, t_end: float = 200.0,
                     rtol: float = RTOL, atol: float = ATOL,
                     stop_at_crossing: bool = False) -> RefEvents:
    """Solve 0 <= t <= t_end and return the recovery events (module docstring).

    ``stop_at_crossing`` ends the solve at the separatrix crossing (enough for the motion
    class and t_sep; the w3/w2 zeros after it are then NaN)."""
    A, B, C = (float(v) for v in inertia)
    T = [float(v) for v in torque] + [0.0] * (3 - len(torque))
    args = (A, B, C, *T)

    def w1_rate(t, w, *a):
        return euler_rhs(t, w, *a)[0]

    w1_rate.direction = +1.0  # - to +: a local minimum of w1

    def sep(t, w, *a):
        return dE_sep((A, B, C), w)

    sep.direction = -1.0
    sep.terminal = stop_at_crossing

    def w3(t, w, *a):
        return w[2]

    def w2(t, w, *a):
        return w[1]

    sol = solve_ivp(euler_rhs, (0.0, t_end), np.asarray(omega0, float), method="DOP853",
                    rtol=rtol, atol=atol, args=args, events=[w1_rate, sep, w3, w2],
                    dense_output=not stop_at_crossing)
    if sol.status not in (0, 1):
        raise RuntimeError(sol.message)
    # scipy reports an event at t0 when g(t0) == 0 exactly (w2 of a flat spin): skip t = 0.
    mins = [t for t in sol.t_events[0] if t > 0]
    t_w3 = _first(sol.t_events[2], 0.0)
    return RefEvents(
        t_first_min_w1=float(mins[0]) if mins else math.nan,
        t_second_min_w1=float(mins[1]) if len(mins) > 1 else math.nan,
        t_sep=_first(sol.t_events[1], 0.0),
        t_w3_zero=t_w3,
        t_w2_zero=_first(sol.t_events[3], t_w3) if np.isfinite(t_w3) else math.nan,
        sol=sol,
    )


def first_zero_dense(sol, component: int, t_from: float = 0.0, per_step: int = 16) -> float:
    """First zero [s] after ``t_from`` of the rate ``component`` of a dense ``solve_ivp``
    solution, found by sampling each solver step at ``per_step`` points and ``brentq``.

    scipy's own event location tests the sign at step ends only, so a zero pair inside
    one step (a shallow dip through zero) escapes it; the samples catch every dip wider
    than a step / ``per_step``."""
    edges = np.concatenate([[t_from], sol.t[sol.t > t_from]])
    ts = np.concatenate([np.linspace(a, b, per_step + 1)[:-1]
                         for a, b in zip(edges[:-1], edges[1:], strict=True)] + [edges[-1:]])
    ts = ts[ts > t_from]  # a zero at t_from itself does not count
    g = sol.sol(ts)[component]
    idx = np.nonzero(np.sign(g[1:]) != np.sign(g[:-1]))[0]
    if not idx.size:
        return math.nan
    i = idx[0]
    return float(brentq(lambda t: sol.sol(t)[component], ts[i], ts[i + 1], xtol=1e-14))


def event_times(inertia, omega0, torque, **kw):
    """(t_first_min_w1, t_sep, t_w3_zero, t_w2_zero) [s]."""
    ev = reference_events(inertia, omega0, torque, **kw)
    return ev.t_first_min_w1, ev.t_sep, ev.t_w3_zero, ev.t_w2_zero


# -- long runs: asymptotic metrics by plain tail means --------------------------------------


def long_run_asymptotes(inertia, omega0, torque, *, t_end: float = 3000.0,
                        tail_fraction: float = 0.1, samples: int = 200_001):
    """(dE_max(inf) [N m], t_s [s]) as plain means over the last ``tail_fraction`` of a
    long run: dE_max oscillates about its limit with an amplitude ~ 1/w1 and
    w1 ~ m1 (t - t_s) + periodic (001 sec. 5), so at t_end = 3000 s (w1 ~ 150 rad/s for
    the paper craft) a tail mean converges to ~1e-4 relative. Slow (~1 min)."""
    A = float(inertia[0])
    T = [float(v) for v in torque] + [0.0] * (3 - len(torque))
    sol = solve_ivp(euler_rhs, (0.0, t_end), np.asarray(omega0, float), method="DOP853",
                    rtol=RTOL, atol=ATOL, args=(*map(float, inertia), *T), dense_output=True)
    if sol.status != 0:
        raise RuntimeError(sol.message)
    t = np.linspace(t_end * (1.0 - tail_fraction), t_end, samples)
    y = sol.sol(t)
    dE = dE_max(inertia, y.T)
    m1 = T[0] / A
    return float(np.mean(dE)), float(np.mean(t - y[0] / m1))


# -- the turning angle u = int w1 dt (001 eq. 36c) -----------------------------------------


def turning_angle_run(inertia, omega0, torque, *, t_end: float = 200.0):
    """Solve the Euler equations augmented with u' = w1; returns the scipy solution (state
    (w1, w2, w3, u)) and the first separatrix crossing t_sep [s] (NaN if none)."""
    A, B, C = (float(v) for v in inertia)
    T = [float(v) for v in torque] + [0.0] * (3 - len(torque))

    def rhs(t, y):
        return np.concatenate([euler_rhs(t, y[:3], A, B, C, *T), y[:1]])

    def sep(t, y):
        return dE_sep((A, B, C), y[:3])

    sep.direction = -1.0
    y0 = np.concatenate([np.asarray(omega0, float), [0.0]])
    sol = solve_ivp(rhs, (0.0, t_end), y0, method="DOP853", rtol=RTOL, atol=ATOL,
                    events=[sep], dense_output=True)
    if sol.status != 0:
        raise RuntimeError(sol.message)
    return sol, _first(sol.t_events[0], 0.0)


# -- critical torque on the minor axis (000 eqs. 13-27) ------------------------------------


@dataclass
class CriticalTorque:
    T1: float  # critical torque T1* = A t1* [N m]
    u_star: float  # u at the tangency w1 = 0 [rad]
    u0: float  # initial eccentric anomaly [rad] (000 eq. 16b)
    endpoint: bool  # True when the supremum sits at u = u0 (000 Table 1 case 2A)


def critical_torque_T1(inertia, omega0) -> CriticalTorque:
    """Critical torque T1* [N m] on the minor axis for a state about +z (000 eqs. 19-27).

    With w2 = a cos u, w3 = b sin u (000 eq. 13), u' = -k w1, the first integral
    (000 eq. 19, derived again here) is

        w1^2(u) = w10^2 + (K0/k^2) (cos 2u0 - cos 2u) + 2 (t1/k) (u0 - u),

    K0 = (C - B) dE/(BC), k = sqrt(k2 k3), t1 = T1/A. The body recovers iff w1^2 > 0 for
    all u < u0, i.e. t1 > sup_{u < u0} f(u) with

        f(u) = [(K0/k) (cos 2u - cos 2u0) - k w10^2] / (2 (u0 - u)).

    (000 eq. 25 prints +k w10^2; its Table 1 rows C/D need the minus sign, see ERRATA.md.)
    An interior maximum satisfies f' = 0, i.e. the generalised eq. (27)

        cos 2u - cos 2u0 + 2 (u - u0) sin 2u - k^2 w10^2 / K0 = 0,

    where f = (K0/k) sin 2u (eq. 26). When w10 = 0 the limit u -> u0 gives
    f = (K0/k) sin 2u0 (w1' >= 0 at t = 0), which wins in case 2A (u* = u0).
    """
    A, B, C = (float(v) for v in inertia)
    w10, w20, w30 = (float(v) for v in omega0)
    k2, k3 = (C - A) / B, (B - A) / C
    k = math.sqrt(k2 * k3)
    dE = dE_max((A, B, C), np.array([w10, w20, w30]))
    K0 = (C - B) * dE / (B * C)
    u0 = math.atan2(math.sqrt(k2 / k3) * w30, w20)

    def f(u):
        return ((K0 / k) * (np.cos(2 * u) - math.cos(2 * u0)) - k * w10**2) / (2 * (u0 - u))

    def g(u):
        return (np.cos(2 * u) - math.cos(2 * u0) + 2 * (u - u0) * np.sin(2 * u)
                - k**2 * w10**2 / K0)

    # f -> 0 for u0 - u -> inf; its supremum lies within a few radians below u0.
    grid = u0 - np.linspace(1e-9, 3 * math.pi, 300_001)[::-1]
    i = int(np.argmax(f(grid)))
    best_T, best_u, endpoint = -math.inf, math.nan, False
    if 0 < i < grid.size - 1:
        # Interior maximum: refine on the stationarity condition (generalised eq. 27).
        lo, hi = grid[i - 1], grid[i + 1]
        u_star = brentq(g, lo, hi, xtol=1e-15, rtol=1e-15)
        best_T, best_u = A * (K0 / k) * math.sin(2 * u_star), u_star
    if w10 == 0.0:
        T_end = A * (K0 / k) * math.sin(2 * u0)
        if T_end > best_T:
            best_T, best_u, endpoint = T_end, u0, True
    if not np.isfinite(best_T):
        raise RuntimeError("no maximum of f found")
    return CriticalTorque(T1=best_T, u_star=best_u, u0=u0, endpoint=endpoint)


def paper_T1_star() -> float:
    """T1* [N m] of the paper craft in a 5 rpm flat spin (000 eqs. 26-27, 001 Table 1)."""
    return critical_torque_T1(PAPER_INERTIA, flat_spin_state()).T1


def nutated_state(inertia, H0: float, nu_deg: float, case: str) -> np.ndarray:
    """000 Table 1 initial states, eqs. (29)-(32), written out independently.

    A/B: w10 = 0, w20 = +-(H0/B) sin nu, w30 = (H0/C) cos nu; C/D: w20 = 0 with the same
    H0 and E0 (eq. 30a), w10 = +-sqrt((2C E0 - H0^2)/(A (C - A))),
    w30 = sqrt((H0^2 - 2A E0)/(C (C - A))).
    """
    A, B, C = (float(v) for v in inertia)
    nu = math.radians(nu_deg)
    if case in ("A", "B"):
        s = 1.0 if case == "A" else -1.0
        return np.array([0.0, s * H0 / B * math.sin(nu), H0 / C * math.cos(nu)])
    E0 = 0.5 * H0**2 * (math.sin(nu) ** 2 / B + math.cos(nu) ** 2 / C)
    s = 1.0 if case == "C" else -1.0
    return np.array([
        s * math.sqrt((2 * C * E0 - H0**2) / (A * (C - A))),
        0.0,
        math.sqrt((H0**2 - 2 * A * E0) / (C * (C - A))),
    ])


# -- motion class with event location inside the steps ------------------------------------


def _roots_sampled(ts, g, fun, direction):
    """Roots of ``fun`` of the given direction (+1: - to +, -1: + to -) from samples g at
    ts: a brentq per sign change between samples, and per sampled extremum that points
    toward zero a bounded minimisation of s fun, with two brentq roots where it reaches
    the other sign (a dip narrower than the sample spacing)."""
    from scipy.optimize import minimize_scalar

    roots = []
    for j in range(len(ts) - 1):
        a, b = g[j], g[j + 1]
        if (direction > 0 and a < 0 <= b) or (direction < 0 and a > 0 >= b):
            roots.append(brentq(fun, ts[j], ts[j + 1], xtol=1e-14, rtol=1e-15)
                         if b != 0 else ts[j + 1])
    for j in range(1, len(ts) - 1):
        s = math.copysign(1.0, g[j])
        if not (s * g[j] < s * g[j - 1] and s * g[j] <= s * g[j + 1] and s * g[j - 1] > 0
                and s * g[j + 1] > 0):
            continue
        res = minimize_scalar(lambda t, s=s: s * fun(t), bounds=(ts[j - 1], ts[j + 1]),
                              method="bounded", options={"xatol": 1e-13})
        if s * res.fun < 0:
            r1 = brentq(fun, ts[j - 1], res.x, xtol=1e-14, rtol=1e-15)
            r2 = brentq(fun, res.x, ts[j + 1], xtol=1e-14, rtol=1e-15)
            # r1 goes from sign s to -s, r2 back
            for r, dirn in ((r1, -s), (r2, s)):
                if dirn == direction:
                    roots.append(r)
    return sorted(roots)


def reference_class(inertia, omega0, torque, *, t_end: float = 200.0, samples: int = 32,
                    rtol: float = RTOL, atol: float = ATOL):
    """Motion class (flatspin_jax/recovery/classify.py) from a DOP853 solve with its own
    event location.

    Returns (code, t_sep, t_second_min_w1): code 0 no recovery, 1 fast, 2 slow (the
    crossing dE_sep + to - before / after the second - to + zero of w1'). Both conditions
    are sampled ``samples`` times per solver step on the dense output and root-found
    (:func:`_roots_sampled`), so a sign change inside a step counts. The solve ends at
    scipy's own (step-end) crossing event; a crossing inside an earlier step is found by
    the sampling all the same."""
    A, B, C = (float(v) for v in inertia)
    T = [float(v) for v in torque] + [0.0] * (3 - len(torque))
    args = (A, B, C, *T)

    def sep_ev(t, w, *a):
        return dE_sep((A, B, C), w)

    sep_ev.terminal, sep_ev.direction = True, -1.0
    sol = solve_ivp(euler_rhs, (0.0, t_end), np.asarray(omega0, float), method="DOP853",
                    rtol=rtol, atol=atol, args=args, events=[sep_ev], dense_output=True)
    if sol.status not in (0, 1):
        raise RuntimeError(sol.message)
    frac = np.arange(samples) / samples
    ts = np.concatenate([(sol.t[:-1, None] + frac * np.diff(sol.t)[:, None]).ravel(),
                         sol.t[-1:]])
    ws = sol.sol(ts)
    g_sep = dE_sep((A, B, C), ws.T)
    g_w1 = euler_rhs(0.0, ws, *args)[0]

    def f_sep(t):
        return float(dE_sep((A, B, C), sol.sol(t)))

    def f_w1(t):
        return float(euler_rhs(t, sol.sol(t), *args)[0])

    seps = _roots_sampled(ts, g_sep, f_sep, -1)
    if sol.status == 1:  # the solve ends on scipy's crossing, where g is ~0 either side
        seps.append(float(sol.t_events[0][0]))
    mins = [t for t in _roots_sampled(ts, g_w1, f_w1, +1) if t > 0]
    t_sep = min(seps) if seps else math.nan
    t2 = mins[1] if len(mins) > 1 else math.nan
    if not seps:
        return 0, t_sep, t2
    return (2 if (len(mins) > 1 and t2 < t_sep) else 1), t_sep, t2
