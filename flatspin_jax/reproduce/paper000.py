"""Paper 000 (Janssens & van der Ha 2014, torque on the minor axis x): one builder per table
and figure.

Every builder ``build_xxx(out_dir, *, quick=False, progress=False) -> Item`` recomputes what
the caption and the surrounding text describe with the public API (``fs.simulate``,
``analytic.minor_axis``, ``states``), draws it (matplotlib, Agg) into
``out_dir`` and lists every number the paper prints for the item, published
(:mod:`flatspin_jax.analytic.published`) beside computed
(:class:`~flatspin_jax.reproduce.common.Number`). ``quick=True`` uses coarse grids
and fewer bisection steps (the whole paper in well under a minute, compile included).
Events along a run (separatrix crossing, w3 = 0, extrema of w1, u = u*) come from
:func:`flatspin_jax.recovery.events.find_event` on the solver's trajectory, and the motion
class from :mod:`flatspin_jax.recovery.classify`.

The library never changes JAX's precision: callers enable float64 first
(``jax.config.update("jax_enable_x64", True)``), as the ``flatspin`` command and the tests
do.

Conventions of the figures: u is the eccentric anomaly of the (w2, w3) ellipse of 000
eq. (13), u = atan2(w3/b, w2/a), unwrapped along the trajectory (so it is the turning angle
about x up to the factor k of eq. 14a); rates in rad/s, torques in N m, angles in deg. The
recovery runs of Figs. 6 and 10-15 use T1 = 16.2203 N m, the critical torque rounded up
(the paper does not print the torque of these runs; 001 sec. 4 quotes 16.2203 N m for the
same run, and T1* = 16.22022 N m itself lingers at the saddle for a time set by round-off,
ERRATA.md E-001-T1-Tstar).
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import flatspin_jax as fs

from ..analytic import minor_axis as ma
from ..analytic.published import (
    EQ24_000,
    TABLE1_000,
    TABLE1_000_COLUMNS,
    TABLE1_000_H0,
    TABLE1_000_LEVELS,
    TEXT_000,
    TEXT_001,
)
from ..app import plots
from ..app.studies import phase_state
from ..physics.states import NUTATION_CASES
from ..physics.torque import constant_torque
from ..physics.units import PAPER_INERTIA, PAPER_SPIN_RPM, rpm_to_rad_s
from ..recovery.classify import FAST_RECOVERY, MOTION_NAMES, NO_RECOVERY, motion_name
from ..recovery.events import metrics_from_trajectory, recovery_metrics
from .common import AGREES, Item, Number, builder, event_times, save_figure

__all__ = ["ITEMS"] + [
    "build_table1", "build_fig3", "build_fig4", "build_fig5", "build_fig6", "build_fig8",
    "build_fig10", "build_fig11", "build_fig12", "build_fig13", "build_fig14", "build_fig15",
    "build_figA1",
]

DEG = math.pi / 180.0
#: Torque [N m] of the recovery runs (Figs. 6, 10-12, 14, 15): T1* = 16.22022 rounded up,
#: the value 001 sec. 4 quotes for the same run.
T1_RUN = float(TEXT_001["T_star"])
#: Torque [N m] of the no-recovery run of Fig. 13 ("marginally too weak, T1 = 16.22").
T1_WEAK = float(TEXT_000["T1_weak"])
#: Torque [N m] of Figs. 8a-b: the text's "14.13" for cases 1C/1D (0.07 % above T1*).
T1_FIG8 = float(TEXT_000["T1_1C_text"])

W_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c")  # w1, w2, w3 as in plots.plot_recovery
W_NAMES = (r"ω₁ (minor axis x)", r"ω₂ (y)", r"ω₃ (major axis z)")
C_USTAR = "#2ca02c"  # the paper's green line u = u* (w1 touches 0)
C_USEP = "#1f77b4"  # the paper's blue line u = u_sep (separatrix crossing)
C_CRIT = "#d62728"  # the critical torque T1* (red, as T* in plots.plot_zone_map)
_RPM = f"{PAPER_SPIN_RPM:g} rpm"  # the papers' flat spin, for titles

#: Label and unit of each column of 000 Table 1 (analytic.published.TABLE1_000_COLUMNS).
_TABLE1_LABELS = {
    "w10": (r"ω₁₀", "rad/s"), "w20": (r"ω₂₀", "rad/s"), "w30": (r"ω₃₀", "rad/s"),
    "u0": (r"u₀", "deg"), "Oc2": (r"Ωc²(t₁*)", "rad^2/s^2"), "T1*": (r"T₁*", "N m"),
    "u*": (r"u(ω₁=0)", "deg"),
}
TABLE1_COLUMNS = tuple((c, *_TABLE1_LABELS[c]) for c in TABLE1_000_COLUMNS)
#: Table 1 entries beyond the printed precision and the ERRATA.md entry explaining each.
#: What the code does for each column of 000 Table 1 (common.KINDS): the initial rates and u0
#: are given (0, 90 deg) or closed forms of nu_MAX and H0 (eqs. 29-32, 16b); Omega_c^2, T1*
#: and u* are the roots of eqs. (25)-(27).
def _table1_kind(case, col, value):
    if col in ("w10", "w20", "w30", "u0"):
        return "input" if value == 0.0 or (col == "u0" and value == 90.0) else "derived"
    return "computed"


TABLE1_ERRATA = {
    ("1C", "w10"): "E-000-T1-w10", ("1D", "w10"): "E-000-T1-w10",
    ("1C", "Oc2"): "E-000-T1-CD", ("1D", "Oc2"): "E-000-T1-CD",
    ("1C", "u*"): "E-000-T1-CD", ("1D", "u*"): "E-000-T1-CD",
    ("2A", "Oc2"): "E-000-T1-CD",
    ("2C", "Oc2"): "E-000-T1-CD", ("2D", "Oc2"): "E-000-T1-CD",
    ("2C", "T1*"): "E-000-T1-CD", ("2D", "T1*"): "E-000-T1-CD",
    ("2C", "u*"): "E-000-T1-CD", ("2D", "u*"): "E-000-T1-CD",
}


# -- shared helpers ------------------------------------------------------------------------


def _craft():
    return fs.Spacecraft.paper()


def _omega0_rate():
    return rpm_to_rad_s(PAPER_SPIN_RPM)


def _H0(craft):
    return float(craft.C) * _omega0_rate()


def _state(craft, case):
    """Initial state of a Table 1 row: 'flat' or '1A' ... '2D'."""
    if case == "flat":
        return fs.flat_spin(spin_rpm=PAPER_SPIN_RPM)
    nu = list(TABLE1_000_LEVELS)[int(case[0]) - 1]  # nu_MAX of rows 1x, 2x [deg]
    return fs.nutation_case(craft, _H0(craft), nu, case[1])


def _f(x):
    return float(np.asarray(x))


def _published(key):
    """A number of 000's text (analytic.published.TEXT_000) as a float."""
    return float(TEXT_000[key])


@eqx.filter_jit
def _dense(traj, ts):
    return jax.vmap(traj.evaluate)(ts)


@eqx.filter_jit
def _eval1(traj, t):
    return traj.evaluate(t)


_metrics = eqx.filter_jit(metrics_from_trajectory)


def _n_samples(quick):
    return 3001 if quick else 12001


@functools.lru_cache(maxsize=32)
def _run_cached(case, T1, t_end, n):
    craft = _craft()
    w0 = _state(craft, case) if isinstance(case, str) else jnp.asarray(case, float)
    traj = fs.simulate(craft, w0, constant_torque((T1, 0.0)), t_end=float(t_end))
    m = _metrics(craft, traj)
    ts = np.linspace(0.0, float(t_end), n)
    ys = np.asarray(_dense(traj, jnp.asarray(ts)))
    run = {"ts": ts, "ys": ys, "ok": bool(traj.ok), "n_steps": int(traj.n_steps),
           "recovered": bool(m.recovered), "motion": motion_name(m),
           "t_sep": float(m.t_sep), "t_w3_zero": float(m.t_w3_zero),
           "t_first_min_w1": float(m.t_first_min_w1),
           "w0": np.asarray(w0), "T1": float(T1), "traj": traj}
    run["u"] = _u_of(craft, np.asarray(w0), ys)
    return run


def _run(case, T1, t_end, quick):
    """Simulate T = (T1, 0, 0) [N m] from a Table 1 state (or a tuple of rates) to t_end
    [s]; dense samples on a uniform grid, u(t) unwrapped, the recovery events and the
    motion class (recovery.events, recovery.classify)."""
    key = case if isinstance(case, str) else tuple(float(v) for v in case)
    return _run_cached(key, float(T1), float(t_end), _n_samples(quick))


def _u_of(craft, w0, ys):
    """Eccentric anomaly u(t) [rad] of eq. (13) along samples ``ys``, unwrapped and on the
    branch of ma.u0 at the first sample."""
    dE = ma.delta_E(craft, jnp.asarray(w0))
    a, b = (float(v) for v in ma.ellipse_axes(craft, dE))
    u = np.unwrap(np.arctan2(ys[:, 2] / b, ys[:, 1] / a))
    u0 = float(ma.u0(craft, jnp.asarray(w0)))
    return u + 2 * math.pi * round((u0 - u[0]) / (2 * math.pi))


def _agg():
    plt = plots.agg_pyplot()
    plt.rcParams.update({"axes.grid": True, "grid.alpha": 0.3, "font.size": 9.5,
                         "legend.fontsize": 8, "axes.titlesize": 10})
    return plt


def _craft_line(craft):
    return (f"A, B, C = {_f(craft.A):g}, {_f(craft.B):g}, {_f(craft.C):g} kg m²; "
            f"H₀ = C x {_RPM} = {_H0(craft):.2f} N m s")


def _deg(x):
    return float(np.degrees(float(x)))


def _crit(craft, w0):
    T1, us = ma.critical_torque(craft, jnp.asarray(w0))
    return float(T1), float(us)


def _bisect_threshold(craft, case, T1_star, iters, t_end=300.0):
    """Recovery threshold in T1 [N m] by simulation: bisection between no recovery and
    recovery (the separatrix crossed by t_end, recovery_metrics), bracket +-2 % around T1*."""
    w0 = _state(craft, case)
    lo, hi = 0.98 * T1_star, 1.02 * T1_star

    def recovers(T1):
        return bool(recovery_metrics(craft, w0, constant_torque((T1, 0.0)),
                                     t_end=t_end).recovered)

    assert recovers(hi) and not recovers(lo)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if recovers(mid):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


# -- Table 1 ---------------------------------------------------------------------------------


@builder
def build_table1(out_dir, *, quick=False, progress=False) -> Item:
    """000 Table 1: initial states, u0, Omega_c^2(t1*), T1*, u* of the flat spin and the
    nutated cases A-D (eqs. 17, 25-27 with the sign of E-000-25), with the thresholds of
    the flat spin, 1C and 2C checked by simulation, and T1* against the nutation phase."""
    craft = _craft()
    numbers = []
    rows = {}
    for case, printed in TABLE1_000.items():
        w0 = np.asarray(_state(craft, case))
        T1s, us = _crit(craft, w0)
        comp = {"w10": w0[0], "w20": w0[1], "w30": w0[2],
                "u0": _deg(ma.u0(craft, jnp.asarray(w0))),
                "Oc2": _f(ma.Omega_c2(craft, jnp.asarray(w0), T1s)), "T1*": T1s,
                "u*": _deg(us)}
        rows[case] = comp
        for (col, label, unit), pub in zip(TABLE1_COLUMNS, printed, strict=True):
            numbers.append(Number(
                f"{case}.{col}", f"{case} {label}", comp[col], unit, published=pub,
                errata=TABLE1_ERRATA.get((case, col)),
                kind=_table1_kind(case, col, round(float(comp[col]), 9))))
    numbers.insert(0, Number("H0", f"H0 = C x {_RPM} (column head)", _H0(craft), "N m s",
                             published=TABLE1_000_H0, kind="derived"))
    for nu, (E0_p, dE_p) in TABLE1_000_LEVELS.items():
        w0 = _state(craft, f"{1 if nu == 20 else 2}A")
        numbers.append(Number(f"nu{nu:g}.E0", f"E0 at nu_MAX = {nu:g} deg (eq. 30a)",
                              _f(fs.energy(craft, w0)), "N m", published=E0_p,
                              kind="derived"))
        numbers.append(Number(f"nu{nu:g}.dE", f"dE at nu_MAX = {nu:g} deg (eq. 10b)",
                              _f(ma.delta_E(craft, w0)), "N m", published=dE_p,
                              kind="derived"))
    # the text after the table
    numbers += [
        Number("text.1C_vs_flat", "text: 1C/1D T1* '14.13 versus 16.22'", rows["1C"]["T1*"],
               "N m", published=TEXT_000["T1_1C_text"], errata="E-000-text-14.13"),
        Number("text.flat_vs_1C", "text: flat-spin T1* '14.13 versus 16.22'",
               rows["flat"]["T1*"], "N m", published=TEXT_000["T1_flat_text"]),
        Number("text.2C", "text: 2C/2D T1* '3.7 versus 15.8'", rows["2C"]["T1*"], "N m",
               published=TEXT_000["T1_2C_text"]),
        Number("text.2A", "text: '3.7 versus 15.8' (15.8 is case 2A, not the flat spin)",
               rows["2A"]["T1*"], "N m", published=TEXT_000["T1_2A_text"]),
    ]
    # simulation check of the threshold (bisection in T1, fs.simulate)
    iters = 10 if quick else 26
    sim = {}
    for case in ("flat", "1C", "2C"):
        thr, half = _bisect_threshold(craft, case, rows[case]["T1*"], iters)
        sim[case] = (thr, half)
        numbers.append(Number(f"{case}.T1_sim", f"{case} recovery threshold by simulation "
                              f"(bisection, +-{half:.1e} N m)", thr, "N m",
                              note=f"analytic T1* = {rows[case]['T1*']:.6f} N m"))

    # -- figure: T1* over the nutation phase, and the table with each entry's status
    plt = _agg()
    from matplotlib.patches import Patch

    n_phase = 73 if quick else 361
    H0 = _H0(craft)
    crit = jax.jit(jax.vmap(lambda nu, p: ma.critical_torque(
        craft, phase_state(craft, H0, nu, p))))
    phases = np.linspace(0.0, 360.0, n_phase)
    fig = plt.figure(figsize=(14.5, 6.4))
    gs = fig.add_gridspec(1, 2, width_ratios=[1.0, 1.55])
    ax = fig.add_subplot(gs[0])
    styles = {20.0: "-", 60.0: "--"}
    for nu in (20.0, 60.0):
        T, _ = crit(jnp.full(n_phase, nu * DEG), jnp.asarray(np.radians(phases)))
        ax.plot(phases, np.asarray(T), styles[nu], color="k", lw=1.3,
                label=rf"T₁* eqs. (25)-(27), νₘₐₓ = {nu:g}°")
    ax.axhline(rows["flat"]["T1*"], color=C_CRIT, lw=1.0, ls=":",
               label=f"flat spin T₁* = {rows['flat']['T1*']:.2f} N m")
    for case in TABLE1_000:
        if case == "flat":
            continue
        p = NUTATION_CASES[case[1]]
        pub = float(TABLE1_000[case][5])
        ax.plot(p, pub, "o", mfc="none", mec=C_CRIT, ms=10, mew=1.4,
                label="Table 1 as printed" if case == "1A" else None)
        ax.plot(p, rows[case]["T1*"], "k.", ms=5)
        ax.annotate(case, (p, pub), xytext=(7, 4), textcoords="offset points", fontsize=8.5)
    for case in ("flat", "1C", "2C"):
        p = NUTATION_CASES.get(case[-1], 90.0) if case != "flat" else None
        if p is not None:
            ax.plot(p, sim[case][0], "^", color="#2ca02c", ms=7, mec="k", mew=0.5,
                    label="threshold by simulation (bisection)" if case == "1C" else None)
    ax.set_xlim(0, 360)
    ax.set_xticks(np.arange(0, 361, 45))
    ax.set_xlabel("nutation phase [deg]  (A = 0, C = 90, B = 180, D = 270)")
    ax.set_ylabel(r"critical torque T₁* [N m]")
    ax.set_ylim(0, None)
    ax.set_title(r"T₁* of a nutated flat spin against its phase (H₀ fixed)")
    ax.legend(loc="upper right", fontsize=7.5)

    axt = fig.add_subplot(gs[1])
    axt.axis("off")
    head = ["case"] + [f"{lab}\n[{unit.replace('^2', '²')}]" for _, lab, unit in TABLE1_COLUMNS]
    cells, colours = [], []
    by_key = {n.key: n for n in numbers}
    fill = {"ok": "#e8f5e9", "explained": "#fff3c4", "UNEXPLAINED": "#ffcdd2"}

    def shade(n):
        return "ok" if n.status in AGREES else n.status

    for case, printed in TABLE1_000.items():
        row, col_row = [case], ["white"]
        for (col, _, _), pub in zip(TABLE1_COLUMNS, printed, strict=True):
            n = by_key[f"{case}.{col}"]
            dec = len(pub.split(".")[1]) if "." in pub else 0
            dec = max(dec, 2) if col in ("u0", "u*") else dec
            dec = 4 if col in ("w10", "w20", "w30") else dec
            agrees = n.status in AGREES
            txt = f"{n.computed:.{dec + (0 if agrees else 1)}f}"
            if not agrees:
                txt += f"\n(printed {pub})"
            row.append(txt)
            col_row.append(fill[shade(n)])
        cells.append(row)
        colours.append(col_row)
    tab = axt.table(cellText=cells, colLabels=head, cellColours=colours, loc="center",
                    cellLoc="center")
    tab.auto_set_font_size(False)
    tab.set_fontsize(8)
    tab.scale(1.0, 2.35)
    axt.legend(handles=[Patch(fc=fill["ok"], ec="0.6", label="agrees to the printed digits"),
                        Patch(fc=fill["explained"], ec="0.6",
                              label="differs; ERRATA.md E-000-T1-w10 / E-000-T1-CD")],
               loc="lower center", bbox_to_anchor=(0.5, -0.06), ncol=2, fontsize=8,
               frameon=False)
    axt.set_title("000 Table 1 recomputed (T1* of eqs. 25-27 with the corrected sign, "
                  "E-000-25)")
    fig.suptitle(f"000 Table 1 - critical torque on the minor axis; {_craft_line(craft)}; "
                 r"νₘₐₓ = 20° (rows 1), 60° (rows 2)", fontsize=10.5)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_table1.png")
    return Item("000-table1", "Table 1 - summary of inputs and results", [path], numbers,
                caption="Initial rates of the flat spin and the nutated cases A-D (eqs. 29-32), "
                "u0 (eq. 16b), Omega_c^2 at T1* (eq. 17), T1* and u* (eqs. 25-27, sign of "
                "eq. 25 corrected); thresholds checked by bisection with fs.simulate. "
                "Figure: T1* against the nutation phase and the table with each entry's "
                "status.")


# -- Fig. 3 ---------------------------------------------------------------------------------


@builder
def build_fig3(out_dir, *, quick=False, progress=False) -> Item:
    """000 Fig. 3: a quantitative picture of Fig. 2b, torque-free nutation about the major
    axis z: in the (w2, w3) plane the rate runs on an arc of the first-integral ellipse
    (eqs. 11-13), u stays in a range symmetric about 90 deg, w3 never changes sign."""
    craft = _craft()
    plt = _agg()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.9),
                             gridspec_kw={"width_ratios": [1.15, 1.0, 1.0]})
    numbers = []
    colours = {20.0: "#7f3f98", 60.0: "#1f4e9c"}
    t_end = 90.0
    for nu in (20.0, 60.0):
        case = f"{1 if nu == 20 else 2}A"
        run = _run(case, 0.0, t_end, quick)
        ys, u, ts = run["ys"], run["u"], run["ts"]
        w0 = jnp.asarray(run["w0"])
        a, b = (float(v) for v in ma.ellipse_axes(craft, ma.delta_E(craft, w0)))
        s = np.linspace(0, 2 * math.pi, 400)
        col = colours[nu]
        axes[0].plot(a * np.cos(s), b * np.sin(s), ls=":", color=col, lw=1.0)
        axes[0].plot(ys[:, 1], ys[:, 2], color=col, lw=2.4,
                     label=rf"νₘₐₓ = {nu:g}°: arc traced, a = {a:.3f}, b = {b:.3f}")
        u_lo, u_hi = float(np.min(u)), float(np.max(u))
        for uu in (u_lo, u_hi):
            axes[0].plot([0, a * math.cos(uu)], [0, b * math.sin(uu)], color=col, lw=0.7,
                         ls="--")
        dy = 6 if nu == 20 else -14
        axes[0].annotate(f"u = {math.degrees(u_lo):.2f}°", (a * math.cos(u_lo),
                         b * math.sin(u_lo)), xytext=(6, dy), textcoords="offset points",
                         fontsize=8, color=col)
        axes[0].annotate(f"u = {math.degrees(u_hi):.2f}°", (a * math.cos(u_hi),
                         b * math.sin(u_hi)), xytext=(-6, dy), textcoords="offset points",
                         fontsize=8, color=col, ha="right")
        for j in range(3):
            axes[1].plot(ts, ys[:, j], color=W_COLORS[j], lw=1.3 if nu == 60 else 0.9,
                         ls="-" if nu == 60 else "--",
                         label=f"{W_NAMES[j]}, {nu:g}°" if True else None)
        axes[2].plot(ts, np.degrees(u), color=col, lw=1.4, label=rf"νₘₐₓ = {nu:g}°")
        # nutation period: successive maxima of u, where w1 turns from - to + (u' = -k w1)
        t_up = event_times(craft, run["traj"], "w1", "up", n=2)
        period = t_up[1] - t_up[0]
        numbers += [
            Number(f"nu{nu:g}.u_min", f"nu_MAX = {nu:g} deg: u_min of the arc", math.degrees(
                u_lo), "deg", note=f"= u0 of Table 1 case {case} (eq. 16b)"),
            Number(f"nu{nu:g}.u_max", f"nu_MAX = {nu:g} deg: u_max of the arc",
                   math.degrees(u_hi), "deg", note="= 180 deg - u_min (symmetric about z)"),
            Number(f"nu{nu:g}.period", f"nu_MAX = {nu:g} deg: nutation period", period, "s"),
            Number(f"nu{nu:g}.w3_min", f"nu_MAX = {nu:g} deg: min w3 (keeps its sign)",
                   float(np.min(ys[:, 2])), "rad/s"),
        ]
    axes[0].axhline(0, color="0.5", lw=0.6)
    axes[0].axvline(0, color="0.5", lw=0.6)
    axes[0].plot([], [], ":", color="0.4", label="ellipse of eq. (11) (const. dE)")
    axes[0].set_aspect("equal")
    axes[0].set_xlabel(r"ω₂ [rad/s]")
    axes[0].set_ylabel(r"ω₃ [rad/s]")
    axes[0].set_title("(a) projection on the y,z-plane: only an arc of the ellipse")
    axes[0].legend(loc="lower center", fontsize=7.5)
    axes[0].set_ylim(-0.62, 0.66)
    axes[0].set_xlim(-1.0, 1.0)
    axes[1].axhline(0, color="0.5", lw=0.6)
    axes[1].set_xlabel("time t [s]")
    axes[1].set_ylabel(r"body rates ωⱼ [rad/s]")
    axes[1].set_title(r"(b) rates (solid: νₘₐₓ = 60°, dashed: 20°)")
    axes[1].legend(loc="lower center", fontsize=6.8, ncol=2)
    axes[1].set_ylim(-1.02, 0.75)
    axes[2].axhline(90, color="0.5", lw=0.6)
    axes[2].set_xlabel("time t [s]")
    axes[2].set_ylabel("eccentric anomaly u [deg]")
    axes[2].set_title("(c) u oscillates symmetrically about 90° (the z axis)")
    axes[2].legend(loc="lower right")
    for ax in axes[1:]:
        ax.set_xlim(0, t_end)
    fig.suptitle("000 Fig. 3 - large torque-free nutation about the major axis z (case A "
                 f"states, T = 0); {_craft_line(craft)}", fontsize=10.5)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig03.png")
    return Item("000-fig3", "Fig. 3 - quantitative illustration of large nutation about z",
                [path], numbers,
                caption="Torque-free motion (fs.simulate with T = 0) from the case-A states of "
                "Table 1 (nu_MAX = 20 and 60 deg): the rate traces only an arc of the dE "
                "ellipse, u stays within [u0, 180 deg - u0], w3 keeps its sign. The paper "
                "prints no number for this figure.")


# -- Fig. 4 ---------------------------------------------------------------------------------


@builder
def build_fig4(out_dir, *, quick=False, progress=False) -> Item:
    """000 Fig. 4: w1^2(u) of eq. (18) from the pure flat spin for T1 = 13 (no recovery),
    T1* = 16.22 (touches zero at u* = 23.22 deg), 22.38 (horizontal tangent at 45 deg) and
    25 N m (no extrema), with the simulated (u, w1^2) on top."""
    craft = _craft()
    w0 = fs.flat_spin(spin_rpm=PAPER_SPIN_RPM)
    T1s, us = _crit(craft, w0)
    T_suff = _f(ma.sufficient_torque(craft, w0))
    u = np.radians(np.linspace(90.0, -90.0, 721 if quick else 1801))
    plt = _agg()
    fig, ax = plt.subplots(figsize=(9.5, 6.0))
    T_no, T_25 = _published("T1_fig4_no_recovery"), _published("T1_fig4_no_extrema")
    # (torque, line style, the class the text gives it; None: the critical torque itself)
    no, fast = MOTION_NAMES[NO_RECOVERY], MOTION_NAMES[FAST_RECOVERY]
    cases = [(T_no, "--", no), (T1s, "-", None), (T_suff, "-", fast), (T_25, "-.", fast)]
    numbers = []
    for T1, ls, expected in cases:
        run = _run("flat", T1, 150.0, quick)
        w2 = np.asarray(ma.omega1_squared(craft, w0, T1, jnp.asarray(u)))
        col = C_CRIT if expected is None else plots.MOTION_COLORS[run["motion"]]
        if expected is None:
            what = "critical torque T₁*: touches 0 at u*"
        else:
            assert run["motion"] == expected, (T1, run["motion"])
            what = run["motion"].replace("_", " ") + " (simulation)"
            if T1 == T_suff:
                what += "; horizontal tangent at 45°, eq. (22)"
            elif T1 == T_25:
                what += "; no extrema"
        ax.plot(np.degrees(u), w2, ls, color=col, lw=1.8,
                label=f"T₁ = {T1:.2f} N m: {what}")
        sel = (run["u"] >= u[-1]) & (run["u"] <= u[0])
        step = max(1, int(sel.sum() // 60))
        ax.plot(np.degrees(run["u"][sel])[::step], (run["ys"][sel, 0] ** 2)[::step], "o",
                ms=3.2, mfc="none", mec=col, mew=0.8)
        if T1 == T_no:
            numbers.append(Number("T13.u_min", f"T1 = {T1:g} N m: u_min (w1 = 0, simulated)",
                                  math.degrees(float(np.min(run["u"]))), "deg"))
    ax.plot([], [], "o", ms=3.2, mfc="none", mec="k", label="simulated (fs.simulate) "
            r"ω₁² at u(t)")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axhspan(-1.0, 0.0, color="0.85", alpha=0.6, lw=0)
    ax.text(88, -0.012, "ω₁² < 0: not reachable", fontsize=8, color="0.3", va="top")
    ax.plot(math.degrees(us), 0.0, "o", color=C_CRIT, mec="k", ms=7, zorder=5)
    ax.annotate(f"u* = {math.degrees(us):.2f}°", (math.degrees(us), 0.0), xytext=(-10, 16),
                textcoords="offset points", fontsize=9, color=C_CRIT, ha="center")
    ax.set_xlim(90, -90)
    ax.set_ylim(-0.06, 0.45)
    ax.set_xticks(np.arange(90, -91, -15))
    ax.set_xlabel(r"eccentric anomaly u [deg]  (u decreases as the body spins up, u̇ = −kω₁)")
    ax.set_ylabel(r"ω₁²(u) [rad²/s²]  (eq. 18)")
    ax.set_title(f"000 Fig. 4 - recovery options from a pure flat spin at {_RPM} about +z\n"
                 f"{_craft_line(craft)}; u₀ = 90°", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig04.png")
    E0 = _f(fs.energy(craft, w0))
    numbers = [
        Number("T_no", "dashed curve: no recovery torque", T_no, "N m",
               published=TEXT_000["T1_fig4_no_recovery"], kind="input",
               note="the paper's choice; simulation confirms no recovery"),
        Number("T1_star", "red curve: critical torque T1* (eqs. 26-27)", T1s, "N m",
               published=TEXT_000["T1_star"]),
        Number("u_star", "u* where w1 touches 0 (eq. 27)", math.degrees(us), "deg",
               published=TEXT_000["u_star"]),
        Number("T_max", "blue curve: largest critical torque (eq. 22)", T_suff, "N m",
               published=TEXT_000["T1_max"], kind="derived", note="A dE / I_ref"),
        Number("T_25", "purple curve: torque without extrema", T_25, "N m",
               published=TEXT_000["T1_fig4_no_extrema"], kind="input"),
        Number("H0", "eq. (24) H0", _H0(craft), "N m s", published=EQ24_000["H0"],
               kind="derived"),
        Number("E0", "eq. (24) E0", E0, "N m", published=EQ24_000["E0"], kind="derived"),
        Number("dE", "eq. (24) dE", _f(ma.delta_E(craft, w0)), "N m",
               published=EQ24_000["dE"], kind="derived"),
        Number("Oc2", "eq. (24) Omega_c^2 at T1*", _f(ma.Omega_c2(craft, w0, T1s)),
               "rad^2/s^2", published=EQ24_000["Oc2"]),
        Number("u0", "u0 (eq. 16b)", _deg(ma.u0(craft, w0)), "deg",
               published=TABLE1_000["flat"][3], kind="input"),
    ] + numbers
    return Item("000-fig4", "Fig. 4 - recovery options from pure flat spin at 5 rpm", [path],
                numbers,
                caption="w1^2(u) of eq. (18) for T1 = 13, T1* = 16.22, 22.38 and 25 N m from "
                f"the {_RPM} flat spin, with simulated samples (fs.simulate) on top; below "
                "zero is unreachable. Colours: motion class (plots.MOTION_COLORS), red the "
                "critical torque.")


# -- Fig. 5 ---------------------------------------------------------------------------------


@builder
def build_fig5(out_dir, *, quick=False, progress=False) -> Item:
    """000 Fig. 5: the torque T1 = A (dE/I_ref) sin 2u (eqs. 20, 26) for which w1^2 has an
    extremum at u; its branch u > 45 deg holds the first maximum of Fig. 4, u < 45 deg the
    first minimum; the zero-rate torque of eq. (25) touches it at (u*, T1*)."""
    craft = _craft()
    w0 = fs.flat_spin(spin_rpm=PAPER_SPIN_RPM)
    T1s, us = _crit(craft, w0)
    u = np.radians(np.linspace(90.0, 0.0, 361 if quick else 1801))
    ext = np.asarray(ma.tangent_torque(craft, w0, jnp.asarray(u)))
    zr = np.asarray(ma.zero_rate_torque(craft, w0, jnp.asarray(u[1:])))
    T_suff = _f(ma.sufficient_torque(craft, w0))
    u_max_branch = math.pi / 2 - us  # the maximum of w1^2 for T1*: sin 2u = sin 2u*
    plt = _agg()
    fig, ax = plt.subplots(figsize=(9.0, 5.6))
    d = np.degrees(u)
    ax.plot(d[d >= 45], ext[d >= 45], color="#1f4e9c", lw=2.0,
            label=r"eq. (26), u > 45°: the first maximum of ω₁²(u)")
    ax.plot(d[d <= 45], ext[d <= 45], color="#7f3f98", lw=2.0,
            label=r"eq. (26), u < 45°: the first minimum of ω₁²(u)")
    ax.plot(np.degrees(u[1:]), zr, "--", color="0.35", lw=1.2,
            label=r"eq. (25): torque with ω₁(u) = 0 (its maximum is T₁*)")
    ax.axhline(T1s, color=C_CRIT, lw=0.9, ls=":")
    ax.plot([math.degrees(us)], [T1s], "o", color=C_CRIT, mec="k", ms=8, zorder=5,
            label=f"critical torque T₁* = {T1s:.2f} N m at u* = {math.degrees(us):.2f}°")
    ax.plot([math.degrees(u_max_branch)], [T1s], "s", color=C_CRIT, mec="k", ms=6, zorder=5,
            label=rf"its maximum of ω₁² at u = {math.degrees(u_max_branch):.2f}°")
    ax.plot([45.0], [T_suff], "D", color="#1f4e9c", mec="k", ms=7, zorder=5,
            label=f"largest critical torque {T_suff:.2f} N m at u = 45° (eq. 22)")
    ax.set_xlim(90, 0)
    ax.set_ylim(0, 25)
    ax.set_xticks(np.arange(90, -1, -15))
    ax.set_xlabel("eccentric anomaly u of the extremum [deg]  (u runs from u₀ = 90° to "
                  "the right)")
    ax.set_ylabel(r"torque T₁ = A t₁ [N m]")
    ax.set_title("000 Fig. 5 - critical extreme values of the torque T₁ as a function of u\n"
                 f"pure flat spin {_RPM}; {_craft_line(craft)}", fontsize=10)
    ax.legend(loc="lower center", fontsize=8)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig05.png")
    numbers = [
        Number("T1_star", "critical torque indicated (eq. 26 at u*)", T1s, "N m",
               published=TEXT_000["T1_star"]),
        Number("u_star", "u* (eq. 27)", math.degrees(us), "deg",
               published=TEXT_000["u_star"]),
        Number("T_max", "maximum possible critical torque (eq. 22)", T_suff, "N m",
               published=TEXT_000["T1_max"], kind="derived", note="A dE / I_ref"),
        Number("u_T_max", "u of the maximum possible critical torque",
               float(d[np.argmax(ext)]), "deg", published=TEXT_000["u_T1_max"],
               kind="derived", note="the maximum of sin 2u"),
        Number("u_max_w1sq", "u of the first maximum of w1^2 at T1*",
               math.degrees(u_max_branch), "deg"),
        Number("max_eq25", "max over u of eq. (25) (= T1*)", float(np.max(zr)), "N m",
               note="grid maximum"),
    ]
    return Item("000-fig5", "Fig. 5 - critical extreme values of torques T1 as function of u",
                [path], numbers,
                caption="Eq. (26) (torque giving an extremum of w1^2 at u) over 0-90 deg; the "
                "u > 45 deg branch is the first maximum, u < 45 deg the first minimum of "
                "Fig. 4; eq. (25) (dashed) touches it at (u*, T1*).")


# -- Fig. 6 ---------------------------------------------------------------------------------


@builder
def build_fig6(out_dir, *, quick=False, progress=False) -> Item:
    """000 Fig. 6: the projected rate in the y,z-plane on the dE ellipse as u decreases from
    90 deg, the green line u = u* (w1 = 0), the hyperbola w2 w3 = t1/k1 of the stationary
    points (eq. 4a) through it, the blue line u = u_sep (eq. 28b)."""
    craft = _craft()
    w0 = fs.flat_spin(spin_rpm=PAPER_SPIN_RPM)
    T1s, us = _crit(craft, w0)
    T1 = T1_RUN
    run = _run("flat", T1, 140.0, quick)
    a, b = (float(v) for v in ma.ellipse_axes(craft, ma.delta_E(craft, w0)))
    t1 = T1 / _f(craft.A)
    k1 = _f(craft.k1)
    u_sep = _f(ma.u_sep(craft, _omega0_rate(), T1s))
    # separatrix crossing on the simulated run (recovery.events): u of the state there,
    # on the first quarter of the ellipse (0 < u < 90 deg), so atan2 needs no unwrapping
    y_sep = np.asarray(_eval1(run["traj"], jnp.asarray(run["t_sep"])))
    u_sep_sim = math.atan2(y_sep[2] / b, y_sep[1] / a)
    # intersections of the hyperbola with the ellipse: (ab/2) sin 2u = t1/k1 <=> eq. (20)
    s2 = 2 * t1 / (k1 * a * b)
    u_h = [0.5 * math.asin(s2), math.pi / 2 - 0.5 * math.asin(s2)]
    plt = _agg()
    fig, ax = plt.subplots(figsize=(9.5, 6.6))
    s = np.linspace(0, 2 * math.pi, 721)
    ax.plot(a * np.cos(s), b * np.sin(s), color="0.55", lw=1.0, ls=":",
            label=f"ellipse of eq. (11): a = {a:.4f}, b = {b:.4f} rad/s")
    seg = run["u"] >= u_sep_sim - 0.35
    ax.plot(run["ys"][seg, 1], run["ys"][seg, 2], color=plots.MOTION_COLORS[run["motion"]],
            lw=2.0, label=f"simulated (ω₂, ω₃), T₁ = {T1} N m, from u = 90°")
    x = np.linspace(0.02, 1.2, 600)
    ax.plot(x, (t1 / k1) / x, color="#e377c2", lw=1.3,
            label=r"hyperbola ω₂ω₃ = t₁/k₁ (stationary points, eq. 4a)")
    for uu, col, lab in ((us, C_USTAR, rf"u = u* = {math.degrees(us):.2f}°: ω₁ = 0"),
                         (u_sep, C_USEP, f"u = uₛₑₚ = {math.degrees(u_sep):.2f}°: "
                          "transition to motion about x (eq. 28b)")):
        ax.plot([0, 1.25 * a * math.cos(uu)], [0, 1.25 * b * math.sin(uu)], color=col, lw=1.5,
                label=lab)
        ax.plot(a * math.cos(uu), b * math.sin(uu), "o", color=col, mec="k", ms=6, zorder=5)
    uh2 = u_h[1]
    ax.plot(a * math.cos(uh2), b * math.sin(uh2), "s", color="#e377c2", mec="k", ms=6,
            zorder=5, label=f"other intersection u = {math.degrees(uh2):.2f}°: maximum of "
            r"ω₁²")
    ax.plot(0, b, "k^", ms=8, zorder=6, label=r"start: u = 90° (ω₃ = Ω₀)")
    ax.annotate("", xy=(a * math.cos(1.2), b * math.sin(1.2)),
                xytext=(a * math.cos(1.3), b * math.sin(1.3)),
                arrowprops=dict(arrowstyle="->", color=plots.MOTION_COLORS[run["motion"]],
                                lw=1.6))
    ax.axhline(0, color="0.5", lw=0.6)
    ax.axvline(0, color="0.5", lw=0.6)
    ax.set_aspect("equal")
    ax.set_xlim(-0.95, 0.95)
    ax.set_ylim(-0.58, 0.62)
    ax.set_xlabel(r"ω₂ [rad/s]")
    ax.set_ylabel(r"ω₃ [rad/s]")
    ax.set_title("000 Fig. 6 - projected ω vector in the y,z-plane as a function of u\n"
                 f"pure flat spin {_RPM}, T₁ = {T1} N m; the motion continues clockwise on "
                 "the ellipse", fontsize=10)
    ax.legend(loc="lower left", fontsize=7.5)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig06.png")
    numbers = [
        Number("u_star", "u of the green line (w1 = 0)", math.degrees(us), "deg",
               published=TEXT_000["u_star_fig6"]),
        Number("u_hyp", "hyperbola intersection nearest u* (T1 of the run)",
               math.degrees(u_h[0]), "deg", published=TEXT_000["u_star_fig6"],
               note="the point u* lies on the hyperbola (text)"),
        Number("u_sep", "u_sep (eq. 28b at T1*)", math.degrees(u_sep), "deg",
               published=TEXT_000["u_sep"]),
        Number("u_sep_sim", f"u at the simulated separatrix crossing (T1 = {T1})",
               math.degrees(u_sep_sim), "deg", published=TEXT_000["u_sep"]),
        Number("u_hyp_max", "other hyperbola intersection (max of w1^2)",
               math.degrees(u_h[1]), "deg"),
    ]
    return Item("000-fig6", "Fig. 6 - projected omega vector in the y,z-plane", [path],
                numbers,
                caption="Simulated (w2, w3) on the dE ellipse as u decreases from 90 deg "
                f"(T1 = {T1} N m); green: u* = 23.22 deg where w1 = 0, on the hyperbola "
                "w2 w3 = t1/k1 of stationary points; blue: u_sep = 10.93 deg (eq. 28b), where "
                "the simulated dE_sep changes sign.")


# -- Figs. 8a-b -------------------------------------------------------------------------------


@builder
def build_fig8(out_dir, *, quick=False, progress=False) -> Item:
    """000 Figs. 8a-b: w1(u) for the nutated cases 1C (w10 > 0: u decreases at once) and 1D
    (w10 < 0: u first rises to u_max = 96.1 deg, where w1 crosses zero with a nonzero
    slope of w1^2), from u0 = 90 deg; simulated and the two branches +-sqrt of eq. (18)."""
    craft = _craft()
    T1 = T1_FIG8
    plt = _agg()
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.6), sharey=True)
    numbers = []
    for ax, case, tag in zip(axes, ("1C", "1D"), ("a", "b"), strict=True):
        w0 = _state(craft, case)
        T1s, us = _crit(craft, w0)
        run = _run(case, T1, 120.0, quick)
        uu = np.radians(np.linspace(100.0, -60.0, 801 if quick else 3201))
        w1sq = np.asarray(ma.omega1_squared(craft, w0, T1, jnp.asarray(uu)))
        ok = w1sq >= 0
        r = np.where(ok, np.sqrt(np.where(ok, w1sq, 0.0)), np.nan)
        ax.plot(np.degrees(uu), r, color="0.6", lw=3.5, alpha=0.6,
                label=r"ω₁ = ±√ω₁²(u), eq. (18)")
        ax.plot(np.degrees(uu), -r, color="0.6", lw=3.5, alpha=0.6)
        sel = run["u"] >= uu[-1]
        ax.plot(np.degrees(run["u"][sel]), run["ys"][sel, 0],
                color=plots.MOTION_COLORS[run["motion"]], lw=1.3,
                label=f"simulated, T₁ = {T1} N m ({run['motion'].replace('_', ' ')})")
        ax.plot(90, float(w0[0]), "k^", ms=8, zorder=5,
                label=rf"start u₀ = 90°, ω₁₀ = {float(w0[0]):+.4f} rad/s")
        ax.axhline(0, color="k", lw=0.7)
        ax.plot(math.degrees(us), 0, "o", color=C_CRIT, mec="k", ms=7, zorder=5,
                label=f"u* = {math.degrees(us):.2f}° (T₁* = {T1s:.4f} N m)")
        assert run["recovered"]
        numbers += [
            Number(f"{case}.T1_star", f"{case}: T1*", T1s, "N m",
                   published=TABLE1_000[case][5]),
            Number(f"{case}.u_star", f"{case}: u(w1 = 0)", math.degrees(us), "deg",
                   published=TABLE1_000[case][6], errata="E-000-T1-CD"),
            Number(f"{case}.u0", f"{case}: starting point u0", _deg(ma.u0(craft, w0)), "deg",
                   published=TABLE1_000[case][3], kind="input"),
        ]
        if case == "1D":
            # u_max: the root of w1^2(u) = 0 above u0, at T1* (as ERRATA E-000-uD)
            from scipy.optimize import brentq

            def f(x, T=T1s, w0=w0):
                return float(ma.omega1_squared(craft, w0, T, x))

            u_max = brentq(f, math.pi / 2 + 1e-9, math.pi / 2 + 1.0, xtol=1e-14)
            # on the run: u where w1 first turns from - to + (recovery.events); it lies
            # in (90, 180) deg, where atan2 needs no unwrapping
            a, b = (float(v) for v in ma.ellipse_axes(craft, ma.delta_E(craft, w0)))
            (t_turn,) = event_times(craft, run["traj"], "w1", "up")
            y_turn = np.asarray(_eval1(run["traj"], jnp.asarray(t_turn)))
            u_max_sim = math.atan2(y_turn[2] / b, y_turn[1] / a)
            slope = (f(u_max + 1e-6) - f(u_max - 1e-6)) / 2e-6
            ax.plot(math.degrees(u_max_sim), 0, "s", color="#9467bd", mec="k", ms=7,
                    zorder=5, label=f"uₘₐₓ = {math.degrees(u_max_sim):.2f}°: "
                    r"ω₁ crosses 0, u turns back")
            numbers += [
                Number("1D.u_max", "1D: u_max where w1 crosses zero (eq. 18 at T1*)",
                       math.degrees(u_max), "deg", published=TEXT_000["u_max_1D"],
                       errata="E-000-uD"),
                Number("1D.u_max_sim", f"1D: u where the simulated w1 crosses 0 (T1 = {T1})",
                       math.degrees(u_max_sim), "deg"),
                Number("1D.slope", "1D: d(w1^2)/du at u_max (nonzero)", slope,
                       "rad/s^2 per rad"),
            ]
        ax.set_xlim(100, -60)
        ax.set_xticks(np.arange(90, -61, -15))
        ax.set_xlabel("eccentric anomaly u [deg]")
        ax.set_title(f"({tag}) case {case}: " + (r"ω₁₀ > 0, u decreases from the "
                     "start" if case == "1C" else r"ω₁₀ < 0, u first increases"))
        ax.legend(loc="center right", fontsize=7.8)
    axes[0].set_ylabel(r"ω₁ [rad/s]")
    axes[0].set_ylim(-0.3, 0.55)
    fig.suptitle(r"000 Figs. 8a-b - evolution of ω₁(u) for νₘₐₓ = 20° (cases "
                 f"1C, 1D of Table 1); {_craft_line(craft)}; T₁ = {T1} N m (the text's "
                 "value)", fontsize=10.5)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig08.png")
    return Item("000-fig8", "Figs. 8a-b - evolution of w1(u) for nu_MAX = 20 deg, cases 1C/1D",
                [path], numbers,
                caption=f"w1 against u, simulated (fs.simulate, T1 = {T1} N m) and the two "
                "branches of eq. (18); 1D rises to u_max = 96.1 deg before turning back.")


# -- Figs. 10a-b ----------------------------------------------------------------------------


@builder
def build_fig10(out_dir, *, quick=False, progress=False) -> Item:
    """000 Figs. 10a-b: flat-spin recovery from +z (w30 > 0) and -z (w30 < 0): the signs of
    w2, w3 are inverted, w1 is identical (the Euler equations with T = (T1, 0, 0) are
    invariant under (w2, w3) -> (-w2, -w3))."""
    craft = _craft()
    T1 = T1_RUN
    t_end = 140.0
    Om = _omega0_rate()
    plus = _run((0.0, 0.0, Om), T1, t_end, quick)
    minus = _run((0.0, 0.0, -Om), T1, t_end, quick)
    T1p, _ = _crit(craft, jnp.array([0.0, 0.0, Om]))
    T1m, usm = _crit(craft, jnp.array([0.0, 0.0, -Om]))
    plt = _agg()
    fig, axes = plt.subplots(2, 1, figsize=(10, 8.0), sharex=True)
    for ax, run, tag, sgn in ((axes[0], plus, "a", ">"), (axes[1], minus, "b", "<")):
        for j in range(3):
            ax.plot(run["ts"], run["ys"][:, j], color=W_COLORS[j], lw=0.9, label=W_NAMES[j])
        t_sep = run["t_sep"]
        ax.axvline(t_sep, color="#d62728", ls="--", lw=0.9,
                   label=f"separatrix crossing at {t_sep:.2f} s")
        ax.axhline(0, color="0.5", lw=0.6)
        ax.set_ylabel(r"ωⱼ [rad/s]")
        ax.set_title(f"({tag}) ω₃₀ {sgn} 0: flat spin about "
                     f"{'+' if sgn == '>' else '-'}z at {_RPM}", fontsize=10)
        ax.legend(loc="upper left", fontsize=8)
        ax.set_ylim(-1.0, 1.0)
    axes[1].set_xlabel("time t [s]")
    axes[1].set_xlim(0, t_end)
    fig.suptitle(f"000 Figs. 10a-b - flat-spin recovery, T₁ = {T1} N m; {_craft_line(craft)}"
                 f"\n(ω₁ rises beyond the frame: {float(plus['ys'][-1, 0]):.1f} rad/s at "
                 f"{t_end:g} s; ω₁ is the same in (a) and (b))", fontsize=10)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig10.png")
    d1 = float(np.max(np.abs(plus["ys"][:, 0] - minus["ys"][:, 0])))
    d23 = float(np.max(np.abs(plus["ys"][:, 1:] + minus["ys"][:, 1:])))
    numbers = [
        Number("T1_star_plus", "T1* for +z", T1p, "N m", published=TEXT_000["T1_star"],
               note="same critical torque for -z"),
        Number("T1_star_minus", "T1* for -z", T1m, "N m", published=TEXT_000["T1_star"]),
        Number("u_star_minus", "u* for -z (branch of u0 = -90 deg)", math.degrees(usm), "deg"),
        Number("max_dw1", "max |w1(+z) - w1(-z)|", d1, "rad/s"),
        Number("max_w23_sum", "max |w2,3(+z) + w2,3(-z)|", d23, "rad/s"),
        Number("w1_end", f"w1 at t = {t_end:g} s", float(plus["ys"][-1, 0]), "rad/s"),
    ]
    return Item("000-fig10", "Figs. 10a-b - flat-spin recovery for w30 > 0 and w30 < 0", [path],
                numbers,
                caption=f"w1, w2, w3 against time under T1 = {T1} N m from the {_RPM} flat spin "
                "about +z and about -z: w2, w3 change sign, w1 is the same.")


# -- Fig. 11 --------------------------------------------------------------------------------


def _recovery_run(quick):
    return _run("flat", T1_RUN, 140.0, quick)


def _t_u0(run):
    """First time [s] of u = 0: the first w3 = 0 of the flat-spin recovery (eq. 13: w3 =
    b sin u; w3 starts at +Omega0 and falls through zero with w2 > 0), the event t_w3_zero
    of recovery.events."""
    return run["t_w3_zero"]


def _u_level(craft, w0, level):
    """Parameters of the 'u_level' event of :func:`.common.next_event` for u = ``level``
    [rad]."""
    a, b = (float(v) for v in ma.ellipse_axes(craft, ma.delta_E(craft, jnp.asarray(w0))))
    return (math.sin(level) / a, math.cos(level) / b)


@builder
def build_fig11(out_dir, *, quick=False, progress=False) -> Item:
    """000 Fig. 11: u(t) for the recovery from the pure flat spin (eq. 33 integrated, here the
    Euler equations), with the green line u* = 23.22 deg and the blue line u_sep = 10.93 deg;
    u crosses zero at t_u0 (printed 55.66 s) and decreases ever faster afterwards."""
    craft = _craft()
    w0 = fs.flat_spin(spin_rpm=PAPER_SPIN_RPM)
    T1s, us = _crit(craft, w0)
    u_sep = _f(ma.u_sep(craft, _omega0_rate(), T1s))
    run = _recovery_run(quick)
    ts, u = run["ts"], run["u"]
    t_u0 = _t_u0(run)
    # u falls monotonically from 90 deg (w1 >= 0 until the transition, u' = -k w1)
    (t_star,) = event_times(craft, run["traj"], "u_level", "up", p=_u_level(craft, w0, us))
    (t_usep,) = event_times(craft, run["traj"], "u_level", "up", p=_u_level(craft, w0, u_sep))
    plt = _agg()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), gridspec_kw={"width_ratios": [1.0, 1.3]})
    for ax, (lo, hi), scale in zip(axes, ((0.0, 80.0), (0.0, 140.0)), (1 / DEG, 1.0),
                                   strict=True):
        sel = (ts >= lo) & (ts <= hi)
        ax.plot(ts[sel], scale * u[sel], color=plots.MOTION_COLORS[run["motion"]], lw=1.6,
                label=f"u(t), T₁ = {T1_RUN} N m")
        ax.axhline(scale * us, color=C_USTAR, lw=1.3,
                   label=f"u* = {math.degrees(us):.2f}°: ω₁ touches 0")
        ax.axhline(scale * u_sep, color=C_USEP, lw=1.3,
                   label=f"uₛₑₚ = {math.degrees(u_sep):.2f}°: transition to x")
        ax.axhline(0, color="k", lw=0.7)
        ax.plot(t_u0, 0, "o", color="k", ms=6, zorder=5,
                label=f"u = 0 at tᵤ₀ = {t_u0:.2f} s (paper: {TEXT_000['t_u0']} s)")
        ax.set_xlim(lo, hi)
        ax.set_xlabel("time t [s]")
    axes[0].set_ylabel("eccentric anomaly u [deg]")
    axes[1].set_ylabel("eccentric anomaly u [rad]")
    axes[0].set_ylim(-100, 100)
    axes[0].set_yticks(np.arange(-90, 91, 30))
    axes[0].set_title("(zoom) the slow passage near u* and the transition")
    axes[0].legend(loc="lower left", fontsize=8)
    axes[1].set_title("the full run: u decreases ever faster after the transition")
    fig.suptitle(f"000 Fig. 11 - function u(t) for the recovery from a perfect flat spin ({_RPM}); "
                 f"{_craft_line(craft)}", fontsize=10.5)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig11.png")
    numbers = [
        Number("u_star", "green line u* (eq. 27)", math.degrees(us), "deg",
               published=TEXT_000["u_star"]),
        Number("u_sep", "blue line u_sep (eq. 28b)", math.degrees(u_sep), "deg",
               published=TEXT_000["u_sep"]),
        Number("t_u0", f"t_u0: first u = 0 (w3 = 0), T1 = {T1_RUN} N m", t_u0, "s",
               published=TEXT_000["t_u0"], errata="E-000-F11",
               note="t_u0 moves by ~4 s per factor e in T1 - T1*; 55.66 s needs T1 = "
               "16.220297 N m; 001 Table 1 prints t(w3=0) = 55.527 s for 16.2203 N m"),
        Number("t_u_star", "time of closest approach u = u*", t_star, "s"),
        Number("t_u_sep", "time of u = u_sep", t_usep, "s"),
    ]
    return Item("000-fig11", "Fig. 11 - function u(t) for recovery from perfect flat spin",
                [path], numbers,
                caption=f"u(t) of the simulated recovery (T1 = {T1_RUN} N m) with the lines "
                "u* = 23.22 deg and u_sep = 10.93 deg; left a zoom on the first 80 s.")


# -- Fig. 12 --------------------------------------------------------------------------------


@builder
def build_fig12(out_dir, *, quick=False, progress=False) -> Item:
    """000 Fig. 12: w1, w2, w3 against time for the flat-spin recovery: w1 rises from zero to
    a local maximum after about 5.6 s, returns to (nearly) zero, and after the transition
    grows almost linearly with slope -> t1 = T1/A; w2, w3 stay on their ellipse."""
    craft = _craft()
    run = _recovery_run(quick)
    ts, ys = run["ts"], run["ys"]
    t1 = T1_RUN / _f(craft.A)
    # the first local maximum of w1 (w1' from + to -) and the following minimum, the
    # first minimum of recovery.events (w1' from - to +)
    (t_max,) = event_times(craft, run["traj"], "w1_rate", "down")
    w1_max = float(np.asarray(_eval1(run["traj"], jnp.asarray(t_max)))[0])
    t_min = run["t_first_min_w1"]
    w1_min = float(np.asarray(_eval1(run["traj"], jnp.asarray(t_min)))[0])
    late = ts >= ts[-1] - 40.0
    slope = float(np.polyfit(ts[late], ys[late, 0], 1)[0])
    t_sep = run["t_sep"]
    plt = _agg()
    fig, axes = plt.subplots(2, 1, figsize=(10, 8.2), gridspec_kw={"height_ratios": [1.0, 1.0]})
    for ax, hi in zip(axes, (80.0, 140.0), strict=True):
        sel = ts <= hi
        for j in range(3):
            ax.plot(ts[sel], ys[sel, j], color=W_COLORS[j], lw=1.0, label=W_NAMES[j])
        ax.axhline(0, color="0.5", lw=0.6)
        ax.axvline(t_sep, color="#d62728", ls="--", lw=0.9,
                   label=f"separatrix crossing {t_sep:.2f} s")
        ax.set_xlim(0, hi)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel(r"ωⱼ [rad/s]")
    axes[0].plot(t_max, w1_max, "v", color=W_COLORS[0], mec="k", ms=8, zorder=5,
                 label=f"local max of ω₁ at {t_max:.2f} s")
    axes[0].plot(t_min, w1_min, "^", color=W_COLORS[0], mec="k", ms=8, zorder=5,
                 label=f"then min ω₁ = {w1_min:.4f} rad/s at {t_min:.2f} s")
    axes[0].set_ylim(-0.7, 1.0)
    axes[0].set_title("first 80 s: the transition", fontsize=10)
    axes[0].legend(loc="upper left", fontsize=7.8, ncol=2)
    tt = ts[ts >= 60]
    axes[1].plot(tt, ys[-1, 0] + t1 * (tt - ts[-1]), "k:", lw=1.2,
                 label=f"slope t₁ = T₁/A = {t1:.4f} rad/s²")
    axes[1].set_title(f"0-140 s: ω₁ grows almost linearly (fitted slope over the last "
                      f"40 s: {slope:.4f} rad/s²)", fontsize=10)
    axes[1].legend(loc="upper left", fontsize=7.8, ncol=2)
    fig.suptitle(f"000 Fig. 12 - functions ωⱼ(t) for the flat-spin recovery, T₁ = "
                 f"{T1_RUN} N m\n{_craft_line(craft)}", fontsize=10.5)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig12.png")
    numbers = [
        Number("t_w1_max", "time of the local maximum of w1", t_max, "s",
               published=TEXT_000["t_w1_max"], tolerance=0.05,
               tolerance_reason="'after about 5.6 s': half a unit of the printed digit"),
        Number("w1_max", "local maximum of w1", w1_max, "rad/s"),
        Number("w1_min", "following minimum of w1 (near 0)", w1_min, "rad/s"),
        Number("slope", "late slope of w1 (last 40 s)", slope, "rad/s^2"),
        Number("t1", "t1 = T1/A, the limit of the slope", t1, "rad/s^2"),
        Number("t_sep", "separatrix crossing", t_sep, "s"),
    ]
    return Item("000-fig12", "Fig. 12 - functions w_j(t) for flat-spin recovery", [path], numbers,
                caption=f"Body rates of the simulated recovery (T1 = {T1_RUN} N m): local "
                "maximum of w1 at 5.56 s, the slow passage, then an almost linear spin-up "
                "with slope -> t1.")


# -- Figs. 13a-b ----------------------------------------------------------------------------


@builder
def build_fig13(out_dir, *, quick=False, progress=False) -> Item:
    """000 Figs. 13a-b: T1 = 16.22 N m, marginally below T1* = 16.22022 N m: no recovery;
    the rates and u(t) are periodic (elliptic-function-like), u oscillates in [u_min, 90]."""
    craft = _craft()
    w0 = fs.flat_spin(spin_rpm=PAPER_SPIN_RPM)
    T1s, us = _crit(craft, w0)
    t_end = 400.0
    run = _run("flat", T1_WEAK, t_end, quick)
    ts, ys, u = run["ts"], run["ys"], run["u"]
    assert run["motion"] == MOTION_NAMES[NO_RECOVERY]
    # period: successive returns to u0 = 90 deg, where w1 turns from - to + (eq. 18 gives
    # w1^2(u0) = w10^2 = 0; u turns back at u_min, where w1 falls through zero)
    t_ret = event_times(craft, run["traj"], "w1", "up", n=2)
    period = t_ret[1] - t_ret[0]
    u_min = float(np.min(u))
    plt = _agg()
    fig, axes = plt.subplots(2, 1, figsize=(10, 8.0), sharex=True)
    for j in range(3):
        axes[0].plot(ts, ys[:, j], color=W_COLORS[j], lw=1.0, label=W_NAMES[j])
    axes[0].axhline(0, color="0.5", lw=0.6)
    axes[0].set_ylabel(r"ωⱼ [rad/s]")
    axes[0].set_title(r"(a) body rates: periodic, ω₃ never reaches zero", fontsize=10)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[0].set_ylim(-0.35, 0.95)
    axes[1].plot(ts, np.degrees(u), color=plots.MOTION_COLORS[run["motion"]], lw=1.5,
                 label=f"u(t) ({run['motion'].replace('_', ' ')})")
    axes[1].axhline(math.degrees(us), color=C_USTAR, lw=1.1,
                    label=f"u* = {math.degrees(us):.2f}°")
    axes[1].axhline(math.degrees(u_min), color="k", lw=0.8, ls="--",
                    label=f"uₘᵢₙ = {math.degrees(u_min):.2f}° (ω₁ = 0)")
    axes[1].set_ylabel("eccentric anomaly u [deg]")
    axes[1].set_xlabel("time t [s]")
    axes[1].set_ylim(0, 100)
    axes[1].set_title(f"(b) u(t) oscillates in [uₘᵢₙ, 90°]; period {period:.1f} s",
                      fontsize=10)
    axes[1].legend(loc="lower right", fontsize=8)
    axes[1].set_xlim(0, t_end)
    fig.suptitle(f"000 Figs. 13a-b - no flat-spin recovery: T₁ = {T1_WEAK} N m < T₁* = "
                 f"{T1s:.5f} N m\n{_craft_line(craft)}", fontsize=10.5)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig13.png")
    numbers = [
        Number("T1", "torque 'marginally too weak'", T1_WEAK, "N m",
               published=TEXT_000["T1_weak"], kind="input",
               note=f"T1* = {T1s:.6f} N m"),
        Number("period", "period of the no-recovery motion", period, "s"),
        Number("u_min", "u_min of the oscillation", math.degrees(u_min), "deg"),
        Number("w3_min", "min w3 (stays > 0)", float(np.min(ys[:, 2])), "rad/s"),
        Number("dEsep_min", "min dE_sep over the run (> 0: about z)",
               float(jnp.min(fs.delta_E_sep(craft, jnp.asarray(ys)))), "N m"),
    ]
    return Item("000-fig13", "Figs. 13a-b - no flat-spin recovery case", [path], numbers,
                caption=f"T1 = {T1_WEAK} N m (just below T1*): rates and u(t) over {t_end:g} s, "
                "periodic; u stays in [u_min, 90 deg].")


# -- Figs. 14a-b ----------------------------------------------------------------------------


@builder
def build_fig14(out_dir, *, quick=False, progress=False) -> Item:
    """000 Figs. 14a-b: (a) D(u) restarted at u = 0 (eq. 36a) and its average (eq. 36b);
    (b) u(t) simulated and the approximate u(t) of eq. (38) (derived form, E-000-38) over
    60-140 s; their difference grows about linearly (printed: 0.02 rad per second)."""
    craft = _craft()
    Om = _omega0_rate()
    T1 = T1_RUN
    run = _recovery_run(quick)
    ts, u = run["ts"], run["u"]
    t_u0 = _t_u0(run)
    uu = np.linspace(0.0, -20.0, 801 if quick else 4001)
    D = np.asarray(ma.D_u_flat(craft, Om, T1, jnp.asarray(uu)))
    Dm = np.asarray(ma.D_u_averaged(craft, Om, T1, jnp.asarray(uu)))
    # the exact D along the run: u'^2 = k^2 w1^2
    k = _f(craft.k_x)
    after = ts >= t_u0
    ua = np.asarray(ma.u_approx(craft, Om, T1, jnp.asarray(ts), t_u0))
    win = (ts >= 60.0) & (ts <= 140.0)
    diff = ua[win] - u[win]
    rate_ends = (diff[-1] - diff[0]) / (ts[win][-1] - ts[win][0])
    rate_fit = float(np.polyfit(ts[win], diff, 1)[0])
    ua_p = np.asarray(ma.u_approx(craft, Om, T1, jnp.asarray(ts), _published("t_u0")))
    rate_p = float(np.polyfit(ts[win], ua_p[win] - u[win], 1)[0])
    plt = _agg()
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.4))
    ax = axes[0]
    ax.plot(uu, D, color="#1f4e9c", lw=1.4, label="D(u), eq. (36a)")
    ax.plot(uu, Dm, "--", color="#d62728", lw=1.6, label=r"⟨D(u)⟩, eq. (36b)")
    sel = after & (u >= uu[-1])
    step = max(1, int(sel.sum() // 80))
    ax.plot(u[sel][::step], ((k * run["ys"][sel, 0]) ** 2)[::step], "o", ms=3, mfc="none",
            mec="k", mew=0.7, label="simulated u̇² = k²ω₁²")
    ax.set_xlim(0, uu[-1])
    ax.set_xlabel("u [rad] (restarted: u = 0 at tᵤ₀)")
    ax.set_ylabel(r"D(u) [rad²/s²]")
    ax.set_title("(a) function D(u) and its average", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    ax = axes[1]
    sel = (ts >= 60.0) & (ts <= 140.0)
    ax.plot(ts[sel], u[sel], color="#1f4e9c", lw=1.6, label="numerical u(t) (Euler equations)")
    ax.plot(ts[sel], ua[sel], "--", color="#d62728", lw=1.6,
            label=f"approximate u(t), eq. (38) as derived (E-000-38), tᵤ₀ = {t_u0:.2f} s")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("u [rad]")
    ax.set_xlim(60, 140)
    ax.set_title("(b) numerical and approximate u(t), 60-140 s", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    ins = ax.inset_axes([0.08, 0.08, 0.42, 0.36])
    ins.plot(ts[sel], ua[sel] - u[sel], color="k", lw=1.0)
    ins.set_title(f"approx - numerical [rad]; slope {rate_fit:.4f} rad/s", fontsize=7.5)
    ins.tick_params(labelsize=7)
    ins.set_xlim(60, 140)
    fig.suptitle(f"000 Figs. 14a-b - D(u) and its average; approximate u(t) (flat spin {_RPM}, "
                 f"T₁ = {T1} N m); {_craft_line(craft)}", fontsize=10.5)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig14.png")
    numbers = [
        Number("t_u0", "t_u0 (u = 0) used to restart", t_u0, "s", published=TEXT_000["t_u0"],
               errata="E-000-F11"),
        Number("rate", "average growth rate of |u_approx - u| over 60-140 s (LSQ slope)",
               abs(rate_fit), "rad/s", published=TEXT_000["u_approx_rate"], errata="E-000-F14",
               note=f"end-point rate {abs(rate_ends):.4f}; with the paper's t_u0 = 55.66 s "
               f"{abs(rate_p):.4f} rad/s"),
        Number("diff_140", "u_approx - u at 140 s", float(diff[-1]), "rad"),
        Number("D_amp", "half range of D - <D> (k1 k2 Omega0^2 / 2)",
               float(0.5 * (np.max(D - Dm) - np.min(D - Dm))), "rad^2/s^2"),
    ]
    return Item("000-fig14", "Figs. 14a-b - D(u) and its average; numerical and approximate u(t)",
                [path], numbers,
                caption="(a) eqs. (36a,b) against u after the restart at u = 0, with the "
                "simulated u'^2; (b) simulated u(t) and the closed form of eq. (37a) "
                "(E-000-38) over 60-140 s; the difference grows ~linearly.")


# -- Fig. 15 --------------------------------------------------------------------------------


@builder
def build_fig15(out_dir, *, quick=False, progress=False) -> Item:
    """000 Fig. 15: nutation angle about x, actual (eq. 39 on the simulated rates) and
    averaged (eq. 44 at the simulated u), after the transition; the average smooths the
    fast oscillation while the y,z-frequency keeps increasing. Also nu at u = 0 (text
    before eq. 39, printed 70.68 deg)."""
    craft = _craft()
    w0 = fs.flat_spin(spin_rpm=PAPER_SPIN_RPM)
    Om = _omega0_rate()
    T1 = T1_RUN
    run = _recovery_run(quick)
    ts, ys, u = run["ts"], run["ys"], run["u"]
    nu = np.degrees(np.asarray(fs.nutation_angle_x(craft, jnp.asarray(ys))))
    nu_avg = np.degrees(np.asarray(ma.averaged_nutation(craft, w0, T1, jnp.asarray(u))))
    t_u0 = _t_u0(run)
    y_u0 = np.asarray(_eval1(run["traj"], jnp.asarray(t_u0)))
    nu_u0 = _deg(fs.nutation_angle_x(craft, jnp.asarray(y_u0)))
    w1u0 = math.sqrt(_f(ma.omega1_squared_at_u0(craft, Om, T1)))
    _, b = ma.ellipse_axes(craft, ma.delta_E(craft, w0))
    nu_paper_way = math.degrees(math.atan2(_f(craft.B) * _f(b), _f(craft.A) * w1u0))
    late = ts >= 100.0
    rms = float(np.sqrt(np.mean((nu[late] - nu_avg[late]) ** 2)))
    bias = float(np.mean(nu[late] - nu_avg[late]))
    plt = _agg()
    fig, axes = plt.subplots(2, 1, figsize=(10, 8.2))
    for ax, (lo, hi) in zip(axes, ((0.0, 140.0), (110.0, 140.0)), strict=True):
        sel = (ts >= lo) & (ts <= hi)
        ax.plot(ts[sel], nu[sel], color="#1f4e9c", lw=0.9, label=r"actual ν, eq. (39)")
        s2 = sel & (ts >= t_u0)
        ax.plot(ts[s2], nu_avg[s2], "--", color="#d62728", lw=1.8,
                label=r"average ⟨ν(u)⟩, eq. (44)")
        ax.set_xlim(lo, hi)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel(r"nutation angle about x, ν [deg]")
    axes[0].plot(t_u0, nu_u0, "o", color="k", ms=6, zorder=5,
                 label=f"u = 0 at {t_u0:.2f} s: ν = {nu_u0:.2f}° (paper 70.68°, E-000-39)")
    axes[0].axvline(t_u0, color="0.5", lw=0.7, ls=":")
    axes[0].set_ylim(0, 95)
    axes[0].set_title(r"the whole run: ν = 90° in the flat spin, then it decays", fontsize=10)
    axes[0].legend(loc="upper right", fontsize=8)
    sel = (ts >= 110.0) & (ts <= 140.0)
    lo_, hi_ = float(np.min(nu[sel])), float(np.max(nu[sel]))
    axes[1].set_ylim(lo_ - 0.3 * (hi_ - lo_), hi_ + 0.3 * (hi_ - lo_))
    axes[1].set_title(f"close-up 110-140 s: rms(actual - average) over t > 100 s = {rms:.2f}°",
                      fontsize=10)
    axes[1].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"000 Fig. 15 - actual and average nutation angle, flat-spin recovery T₁ = "
                 f"{T1} N m\n{_craft_line(craft)}", fontsize=10.5)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_fig15.png")
    numbers = [
        Number("nu_u0", "nutation angle at u = 0 (eq. 39 on the state at t_u0)", nu_u0, "deg",
               published=TEXT_000["nu_u0"], errata="E-000-39"),
        Number("nu_u0_paper_way", "arctan(B b / (A w1(u=0))), the paper's recipe", nu_paper_way,
               "deg", published=TEXT_000["nu_u0"], note="with the semi-axis b instead of a"),
        Number("nu_end", "actual nu at 140 s", float(nu[-1]), "deg"),
        Number("nu_avg_end", "average nu (eq. 44) at 140 s", float(nu_avg[-1]), "deg"),
        Number("rms", "rms(actual - average) for t > 100 s", rms, "deg"),
        Number("bias", "mean(actual - average) for t > 100 s", bias, "deg"),
    ]
    return Item("000-fig15", "Fig. 15 - close-up of actual and average nutation angle", [path],
                numbers,
                caption=f"Nutation about x from the simulated rates (eq. 39) and eq. (44) at "
                f"the simulated u, T1 = {T1} N m; top the whole run, bottom a close-up.")


# -- Fig. A.1 -------------------------------------------------------------------------------


def _triangle_grid(n):
    """A grid that fills the feasible triangle x = A/C in (0, 1), max(x, 1 - x) < y < 1
    exactly (curvilinear: y = lo(x) + v (1 - lo(x)), v in (0, 1))."""
    eps = 1e-3
    x = np.linspace(eps, 1 - eps, n)
    v = np.linspace(eps, 1 - eps, n)
    X, V = np.meshgrid(x, v)
    lo = np.maximum(X, 1 - X)
    return X, lo + V * (1 - lo)


@builder
def build_figA1(out_dir, *, quick=False, progress=False) -> Item:
    """000 Fig. A.1: curves of constant I_nor = I_ref/C (eq. A.1) over the feasible inertia
    triangle x = A/C, y = B/C, the loci I_ref = A (I_nor = x) and I_ref = B (I_nor = y), the
    band A < I_ref < C of the paper craft (0.5 < I_nor < 1); right, the flat-spin critical
    torque normalised by C Omega0^2 (scale-free)."""
    craft = _craft()
    Om = _omega0_rate()
    n = 81 if quick else 241
    X, Y = _triangle_grid(n)
    w0 = jnp.array([0.0, 0.0, Om])
    C = PAPER_INERTIA[2]  # the scale of the normalised torque; T1*/(C Omega0^2) is scale-free

    @jax.jit
    @jax.vmap
    def point(x, y):
        c = fs.Spacecraft(x * C, y * C, jnp.asarray(C))
        return ma.I_nor(c), ma.critical_torque(c, w0)[0] / (C * Om**2)

    inor, tn = (np.asarray(v).reshape(X.shape) for v in point(jnp.asarray(X.ravel()),
                                                            jnp.asarray(Y.ravel())))
    xl = np.linspace(1e-4, 1 - 1e-4, 1200)
    curve = jax.jit(ma.inor_curve)
    plt = _agg()
    from matplotlib.colors import LogNorm

    fig, axes = plt.subplots(1, 2, figsize=(14, 7.0))
    levels = (0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0)
    for ax in axes:
        ax.plot([0, 0.5, 1, 0], [1, 0.5, 1, 1], color="k", lw=2.2)
        ax.set_xlim(-0.02, 1.02)
        ax.set_ylim(0.48, 1.02)
        ax.set_xlabel("x = A/C [-]")
        ax.set_ylabel("y = B/C [-]")
    ax = axes[0]
    edge = np.maximum(xl, 1 - xl)
    y05, y1 = (np.asarray(curve(jnp.asarray(L), jnp.asarray(xl))) for L in (0.5, 1.0))
    lo_b = np.clip(y05, edge, 1.0)
    hi_b = np.clip(y1, edge, 1.0)
    ax.fill_between(xl, lo_b, hi_b, where=hi_b > lo_b, color="#cfe3f7", lw=0)
    for L in levels:
        y = np.asarray(curve(jnp.asarray(L), jnp.asarray(xl)))
        ok = (y > xl) & (y < 1.0) & (xl + y >= 1.0)
        yy = np.where(ok, y, np.nan)
        hl = L in (0.5, 1.0)
        ax.plot(xl, yy, color="#1f4e9c", lw=1.8 if hl else 1.0, ls="-" if hl else "--")
        idx = np.where(ok)[0]
        if idx.size:
            m = idx[0]  # label at the left end (on the edge y = 1 - x)
            ax.annotate(f"{L:g}", (xl[m], yy[m]), xytext=(-4, -2), textcoords="offset points",
                        fontsize=8, ha="right", va="top", color="#1f4e9c")
    ax.contour(X, Y, inor - X, levels=[0.0], colors="#2ca02c", linewidths=1.6)
    ax.contour(X, Y, inor - Y, levels=[0.0], colors="#d62728", linewidths=1.6)
    x_p, y_p = _f(craft.A / craft.C), _f(craft.B / craft.C)  # the paper craft (0.5, 0.75)
    ax.plot(x_p, y_p, "*", color="#ff7f0e", mec="k", ms=16, zorder=6)
    I_nor_p = _f(ma.I_nor(craft))
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    ax.legend(handles=[
        Line2D([], [], color="#1f4e9c", ls="--", label="constant I_nor = I_ref/C (eq. A.1), "
               "labelled"),
        Line2D([], [], color="#1f4e9c", lw=1.8, label="I_nor = 0.5 (= A/C of the paper craft) "
               "and I_nor = 1"),
        Patch(fc="#cfe3f7", label="0.5 < I_nor < 1: A < I_ref < C for A/C = 0.5"),
        Line2D([], [], color="#2ca02c", lw=1.6, label="I_ref = A (I_nor = x)"),
        Line2D([], [], color="#d62728", lw=1.6, label="I_ref = B (I_nor = y)"),
        Line2D([], [], color="k", lw=2.2, label="feasible triangle (A < B < C, A + B ≥ C)"),
        Line2D([], [], marker="*", ls="", color="#ff7f0e", mec="k", ms=12,
               label="paper craft ({:g}, {:g}, {:g}): ".format(*PAPER_INERTIA)
               + f"I_nor = {I_nor_p:.4f}"),
    ], loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=2, fontsize=7.6,
        frameon=False)
    ax.text(0.5, 0.985, "prolate edge y = 1: I_ref → ∞, T₁* → 0", ha="center", va="top",
            fontsize=8)
    ax.text(0.79, 0.74, "oblate edge y = x:\nI_ref = 0, T₁* → ∞", ha="left", fontsize=8,
            rotation=0)
    ax.set_title("(a) curves with constant I_ref (I_nor = I_ref/C)")
    ax = axes[1]
    lo, hi = 1e-3, 10.0
    cs = ax.contourf(X, Y, np.clip(tn, lo, hi), levels=np.geomspace(lo, hi, 25),
                     norm=LogNorm(lo, hi), cmap="magma")
    cb = fig.colorbar(cs, ax=ax)
    ticks = [1e-3, 1e-2, 0.1, 1.0, 10.0]
    cb.set_ticks(ticks)
    cb.set_ticklabels([f"{t:g}" for t in ticks])
    cb.set_label("T₁*/(C Ω₀²) of a pure flat spin [-] (log scale)")
    for L in (0.5, 1.0):
        y = np.asarray(curve(jnp.asarray(L), jnp.asarray(xl)))
        ok = (y > xl) & (y < 1.0) & (xl + y >= 1.0)
        ax.plot(xl, np.where(ok, y, np.nan), color="w", lw=1.0, ls="--")
    Tn_p = _crit(craft, w0)[0] / (_f(craft.C) * Om**2)
    ax.plot(x_p, y_p, "*", color="#ff7f0e", mec="k", ms=16, zorder=6,
            label=f"paper craft: T₁*/(C Ω₀²) = {Tn_p:.4f} (T₁* = {_crit(craft, w0)[0]:.2f} N m)")
    ax.plot([], [], "w--", label="I_nor = 0.5 and 1")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), fontsize=7.6, frameon=False)
    ax.set_title("(b) flat-spin critical torque over the triangle (eqs. 26-27)")
    fig.suptitle("000 Fig. A.1 - curves with constant I_ref values over the inertia triangle "
                 "x = A/C, y = B/C", fontsize=10.5)
    fig.tight_layout()
    path = save_figure(fig, out_dir, "000_figA1.png")
    resid = _f(ma.inor_curve_residual(x_p, y_p, I_nor_p))
    numbers = [
        Number("x_paper", "text: the curve I_nor = A/C of the paper craft",
               _f(craft.A / craft.C), "-", published=TEXT_000["I_nor_A_over_C"],
               kind="derived"),
        Number("I_nor_upper", "text: upper curve of the band A < I_ref < C (I_ref = C)",
               1.0, "-", published=TEXT_000["I_nor_C"], kind="input",
               note="I_nor = 1 is I_ref = C by eq. (A.2)"),
        Number("I_nor_paper", "I_nor = I_ref/C of the paper craft (eq. A.2)", I_nor_p, "-",
               note="> 1: the paper craft has I_ref > C"),
        Number("I_ref_paper", "I_ref of the paper craft (eq. 21)", _f(craft.I_ref), "kg m^2"),
        Number("T1n_paper", "T1*/(C Omega0^2) of the paper craft", Tn_p, "-"),
        Number("A1_resid", "eq. (A.1) residual at (0.5, 0.75, I_nor)", resid, "-"),
        Number("tn_min", "min T1*/(C Omega0^2) on the grid (near y = 1)",
               float(np.nanmin(tn)), "-"),
    ]
    return Item("000-figA1", "Fig. A.1 - curves with constant I_ref values", [path], numbers,
                caption="Curves of constant I_nor = I_ref/C (eq. A.1, ma.inor_curve) over the "
                "feasible triangle, the loci I_ref = A and I_ref = B, the band 0.5 < I_nor < 1; "
                "right the flat-spin T1*/(C Omega0^2) (ma.critical_torque on a grid that fills "
                "the triangle); the paper craft starred.")


ITEMS = {
    "000-table1": build_table1,
    "000-fig3": build_fig3,
    "000-fig4": build_fig4,
    "000-fig5": build_fig5,
    "000-fig6": build_fig6,
    "000-fig8": build_fig8,
    "000-fig10": build_fig10,
    "000-fig11": build_fig11,
    "000-fig12": build_fig12,
    "000-fig13": build_fig13,
    "000-fig14": build_fig14,
    "000-fig15": build_fig15,
    "000-figA1": build_figA1,
}

