"""Matplotlib figures. Colours of the motion classes are shared by every figure."""

from __future__ import annotations

import math

import numpy as np

from ..physics.units import PAPER_INERTIA, PAPER_SPIN_RPM, rad_s_to_rpm
from ..recovery.classify import FAST_RECOVERY, MOTION_NAMES, NO_RECOVERY, SLOW_RECOVERY

__all__ = ["MOTION_COLORS", "agg_pyplot", "plot_recovery", "plot_zone_map", "plot_residual_map"]

_NO, _FAST, _SLOW = (MOTION_NAMES[c] for c in (NO_RECOVERY, FAST_RECOVERY, SLOW_RECOVERY))

#: One colour per motion class (its recovery.classify name), used consistently across
#: figures.
MOTION_COLORS = {
    _NO: "#e6862e",
    _FAST: "#1f4e9c",
    _SLOW: "#7fb3e6",
}

_EVENTS = [
    ("t_first_min_w1", "first min $\\omega_1$", "#2ca02c"),
    ("t_sep", "$\\Delta E_{sep}=0$", "#d62728"),
    ("t_w3_zero", "$\\omega_3=0$", "#9467bd"),
    ("t_w2_zero", "$\\omega_2=0$", "#8c564b"),
]


def agg_pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed) unless a backend was
    chosen already; every figure of the package draws through it."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _map_craft_and_state(m, label):
    """The craft ("A, B, C = ... kg m^2", empty when the map's settings do not name the
    inertias) and the initial state (``label``, or the flat spin in rpm) of a zone or
    residual map, for its title."""
    inertia = m.settings.get("inertia")
    body = ("A, B, C = {:g}, {:g}, {:g} kg m$^2$".format(*inertia) if inertia else "")
    return body, label or f"flat spin {rad_s_to_rpm(float(m.Omega0)):g} rpm"


def _finish(fig, path, *, dpi=120, close=False):
    """Lay out ``fig`` and save it as a PNG when ``path`` is given (then close it if
    ``close``: the studies' figures are written, not shown); returns it."""
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=dpi)
        if close:
            agg_pyplot().close(fig)
    return fig


def plot_recovery(times, omegas, dE_max, events: dict, *, title: str = "", path=None,
                  dE_max_final=None, t_s=None, m1=None):
    """w1, w2, w3 [rad/s] and dE_max [N m] against time [s] with the events marked
    (as 001 Figs. 7-8). ``events`` maps metric names (t_sep, ...) to times or None.
    Returns the figure; saves a PNG when ``path`` is given.
    """
    plt = agg_pyplot()
    times = np.asarray(times)
    omegas = np.asarray(omegas)
    found = {k: events.get(k) for k, _, _ in _EVENTS}
    found = {k: t for k, t in found.items() if t is not None and math.isfinite(t)}
    # The events cluster early; a zoom on them keeps the full-horizon spin-up readable.
    t_zoom = min(times[-1], 1.4 * max(found.values())) if found else None
    nrows = 3 if t_zoom is not None and t_zoom < 0.8 * times[-1] else 2
    ratios = [3, 2, 2] if nrows == 3 else [3, 2]
    fig, axes = plt.subplots(nrows, 1, figsize=(9, 3.0 * nrows + 1),
                             gridspec_kw={"height_ratios": ratios})
    rate_axes = [axes[0]] + ([axes[1]] if nrows == 3 else [])
    ax2 = axes[-1]
    names = ("$\\omega_1$", "$\\omega_2$", "$\\omega_3$")
    cols = ("#1f77b4", "#ff7f0e", "#2ca02c")
    for ax in rate_axes:
        sel = slice(None) if ax is axes[0] else times <= t_zoom
        for j in range(3):
            ax.plot(times[sel], omegas[sel, j], color=cols[j], lw=0.8, label=names[j])
        if t_s is not None and m1 is not None and math.isfinite(t_s):
            tt = times[sel][times[sel] >= t_s]
            ax.plot(tt, m1 * (tt - t_s), "k--", lw=0.8,
                    label=f"$m_1(t-t_s)$, $t_s$ = {t_s:.2f} s")
        ax.axhline(0.0, color="0.6", lw=0.5)
        ax.set_ylabel("body rates $\\omega_j$ [rad/s]")
        ax.grid(alpha=0.3)
    if nrows == 3:
        axes[1].set_title("zoom on the recovery events", fontsize=9)
    ax2.plot(times, dE_max, color="#1f4e9c", lw=0.8, label="$\\Delta E_{max}(t)$")
    if dE_max_final is not None and math.isfinite(dE_max_final):
        ax2.axhline(dE_max_final, color="k", ls=":", lw=1.0,
                    label=f"$\\Delta E_{{max}}(\\infty)$ = {dE_max_final:.4g} N m")
    ax2.set_ylabel("$\\Delta E_{max} = H^2/2A - E$ [N m]")
    # dE_max >= 0; from 0 up so that a constant dE_max (T1 alone) shows as a flat line,
    # not as magnified interpolation noise.
    ax2.set_ylim(0.0, 1.1 * float(np.nanmax(dE_max)) + 1e-12)
    ax2.ticklabel_format(axis="y", useOffset=False)
    ax2.set_xlabel("time $t$ [s]")
    for ax in axes:
        for key, label, col in _EVENTS:
            if key in found:
                ax.axvline(found[key], color=col, ls="--", lw=0.9,
                           label=f"{label} at {found[key]:.2f} s" if ax is rate_axes[-1] else None)
    for ax in rate_axes:
        ax.legend(loc="upper left", fontsize=7, ncol=2)
    ax2.legend(loc="upper right", fontsize=7)
    ax2.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return _finish(fig, path)


#: Zone colours beyond MOTION_COLORS: the periodic solutions on the torque axes (a line, red
#: as in 001 Fig. 2) and cells without a crossing even by the cap t_cap where 001 sec. 3.4
#: promises a later recovery.
ZONE_EXTRA_COLORS = {"no_recovery_periodic": "#d62728", "unresolved": "#b9b9b9",
                     "unfinished": "#000000"}


def plot_zone_map(zmap, *, title: str | None = None, path=None, circles=(10.0, 16.0, 20.0, 30.0),
                  green=(10.0, -10.0), label: str | None = None):
    """The zones of motion in the (T1, T2) plane [N m] (001 Fig. 2, with the circles of
    constant |T| and the green dot of 001 Fig. 6).

    ``zmap`` is a :class:`flatspin_jax.batch.zonemap.ZoneMap`. Drawn: the zone of every cell
    (fast / slow recovery and divergent no-recovery in :data:`MOTION_COLORS`, cells of the
    fourth quadrant without a crossing even by the cap t_cap in grey), the periodic
    solutions on the axes as a red line (T2 = 0 with 0 < T1 < T*, and T1 = 0: 001 sec.
    3.2), the T* point (red dot), circles |T| = ``circles`` [N m], the green dot ``green``
    [N m] (001 sec. 4); the secondary axes give mu_1 = T1 / (A Omega0^2) on top and
    mu_2 = T2 / (B Omega0^2) on the right (001 sec. 3.1). ``label`` describes the initial
    state in the title.
    Returns the figure; saves a PNG when ``path`` is given.
    """
    plt = agg_pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from ..batch.zonemap import ZONE_NAMES, ZONE_ORDER

    colors = {**{"no_recovery_divergent": MOTION_COLORS[_NO]}, **MOTION_COLORS,
              **ZONE_EXTRA_COLORS}
    t1, t2 = np.asarray(zmap.t1), np.asarray(zmap.t2)
    Z = zmap.grid()
    A, B, _ = zmap.settings.get("inertia", [None, None, None])
    om2 = float(zmap.Omega0) ** 2
    T_star = float(zmap.T_star)

    def edges(c):
        mid = 0.5 * (c[1:] + c[:-1])
        return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])

    codes = sorted(ZONE_NAMES)
    cmap = ListedColormap([colors[ZONE_NAMES[c]] for c in codes])
    norm = BoundaryNorm(np.arange(len(codes) + 1) - 0.5, cmap.N)
    fig, ax = plt.subplots(figsize=(7.6, 10.2))
    e1, e2 = edges(t1), edges(t2)
    # Colour index of each zone code (the codes need not be 0..n-1: unfinished is -1).
    ax.pcolormesh(e1, e2, np.searchsorted(codes, Z).T, cmap=cmap, norm=norm, shading="flat",
                  rasterized=True)
    x_lo, x_hi = min(0.0, e1[0]), e1[-1]
    y_lo, y_hi = e2[0], e2[-1]
    # Periodic solutions on the axes (001 sec. 3.2): T1 = 0 (any T2), T2 = 0 below T*.
    per = colors["no_recovery_periodic"]
    if y_lo <= 0 <= y_hi:
        ax.plot([max(x_lo, 0.0), min(T_star, x_hi)], [0, 0], color=per, lw=3.0,
                solid_capstyle="butt", zorder=4)
        ax.plot([min(T_star, x_hi), x_hi], [0, 0], color="k", lw=0.6, zorder=4)
    if x_lo <= 0:
        ax.plot([0, 0], [y_lo, y_hi], color=per, lw=3.0, solid_capstyle="butt", zorder=4)
    # Circles of constant |T| (001 Fig. 6), labelled where they leave the top of the frame
    # or, if inside it, at 60 deg.
    th = np.linspace(-np.pi / 2, np.pi / 2, 721)
    for r in circles:
        ax.plot(r * np.cos(th), r * np.sin(th), color="k", lw=0.8, ls=(0, (4, 3)), zorder=3)
        ang = math.radians(62)
        ax.text(r * math.cos(ang), r * math.sin(ang), f"{r:g}", fontsize=8, ha="center",
                va="center", zorder=5,
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85))
    # The T* point and the green dot.
    ax.plot([T_star], [0.0], "o", ms=8, color="#d62728", mec="k", mew=0.8, zorder=6)
    ax.annotate(f"$T^*$ = {T_star:.2f} N m", (T_star, 0.0), xytext=(10, -16),
                textcoords="offset points", fontsize=9, zorder=7,
                bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="#d62728", alpha=0.9))
    if green is not None:
        g1, g2 = (float(v) for v in green)
        ax.plot([g1], [g2], "o", ms=8, color="#2ca02c", mec="k", mew=0.8, zorder=6)
        ax.annotate(f"T = ({g1:g}, {g2:g}) N m\n|T| = {math.hypot(g1, g2):.2f} N m",
                    (g1, g2), xytext=(10, -22), textcoords="offset points", fontsize=8,
                    zorder=7, bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="#2ca02c",
                                        alpha=0.9))
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    ax.set_aspect("equal")
    ax.set_xlabel("$T_1$ (minor axis x) [N m]")
    ax.set_ylabel("$T_2$ (intermediate axis y) [N m]")
    if A is not None and om2 > 0:
        sx = ax.secondary_xaxis("top", functions=(lambda x: x / (A * om2),
                                                  lambda m: m * (A * om2)))
        sx.set_xlabel("$\\mu_1 = T_1 / (A\\,\\Omega_0^2)$")
        sy = ax.secondary_yaxis("right", functions=(lambda y: y / (B * om2),
                                                    lambda m: m * (B * om2)))
        sy.set_ylabel("$\\mu_2 = T_2 / (B\\,\\Omega_0^2)$")
    # Legend: one entry per zone with its share of the cells, then the markers.
    counts = zmap.counts()
    total = max(1, sum(counts.values()))
    explain = {
        _FAST: "fast recovery (crossing in the 1st nutation revolution)",
        _SLOW: "slow recovery (crossing after the 2nd min of $\\omega_1$)",
        "no_recovery_divergent": "no recovery, divergent (spin-up about z, 001 Fig. 3)",
        "no_recovery_periodic": "no recovery, periodic (single-axis torque, 001 §3.2)",
        "unresolved": "unresolved: no crossing by t = {:g} s (recovers later, 001 §3.4)".format(
            zmap.t_end if getattr(zmap, "t_cap", None) is None else zmap.t_cap),
        "unfinished": "unfinished (step budget spent before t_end: no class)",
    }
    handles = []
    for code in ZONE_ORDER:
        name = ZONE_NAMES[code]
        n = counts.get(name, 0)
        share = f"{n} cells, {100.0 * n / total:.1f} %"
        if name == "no_recovery_periodic":  # a line: only on-axis grid cells count
            handles.append(Line2D([], [], color=colors[name], lw=3.0, label=(
                f"{explain[name]}: T1 = 0, or T2 = 0 with T1 < $T^*$"
                + (f"; {share}" if n else ""))))
        elif n or name not in ("unresolved", "unfinished"):
            handles.append(Patch(fc=colors[name], ec="none", label=f"{explain[name]}: {share}"))
    handles.append(Line2D([], [], marker="o", ls="", color="#d62728", mec="k",
                          label=f"$T^*$ = {T_star:.2f} N m (critical torque on x, 001 eq. 24)"))
    if green is not None:
        handles.append(Line2D([], [], marker="o", ls="", color="#2ca02c", mec="k",
                              label="T = (10, -10) N m, fast with |T| < $T^*$ (001 §4)"
                              if tuple(green) == (10.0, -10.0) else f"T = {tuple(green)} N m"))
    handles.append(Line2D([], [], color="k", lw=0.8, ls=(0, (4, 3)),
                          label="|T| = " + ", ".join(f"{r:g}" for r in circles) + " N m"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=1,
              fontsize=8, frameon=False)
    if title is None:
        body, state = _map_craft_and_state(zmap, label)
        title = (f"Zones of motion under an equatorial torque (001 Fig. 2)\n{body}; {state}; "
                 f"t$_{{end}}$ = {zmap.t_end:g} s; {Z.shape[0]} x {Z.shape[1]} cells")
    ax.set_title(title, fontsize=10, pad=34)
    ax.grid(alpha=0.25, lw=0.5)
    return _finish(fig, path, dpi=130)


def _cell_edges(c):
    """Cell edges of the cell centres ``c`` (n,): midpoints, the ends mirrored."""
    c = np.asarray(c, dtype=float)
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def plot_residual_map(rmap, *, title: str | None = None, path=None, label: str | None = None):
    """The residual map: dE_max(inf) [N m] (left) and t_sep [s] (right) over the (T1, T2)
    plane [N m] with the circles |T| = const of 001 Fig. 6 and the least dE_max(inf) with
    a fast recovery on each of them (001 Table 2, Fig. 10).

    ``rmap`` is a :class:`flatspin_jax.batch.zonemap.ResidualMap`. Left: dE_max(inf) of
    the fast recoveries on a log colour scale (the quantity the design searches minimise;
    cells whose error bound missed its tolerance dotted); the other cells in flat colours:
    slow recoveries light blue and hatched (their residual is lower but the recovery comes
    late, 001 sec. 3.4), no recovery grey, no class (unresolved, unfinished) darker grey.
    Right: t_sep of every recovery (fast and slow, hatched; the fourth-quadrant cells that
    ran on to t_cap included) on a log scale, no recovery grey. Both: the periodic
    solutions on the axes (red line), T* (red dot), the circles (dashed) and each circle's
    optimum (star, with -alpha and dE_max(inf) in the legend). ``label`` describes the
    initial state in the title. Returns the figure; saves a PNG when ``path`` is given.
    """
    plt = agg_pyplot()
    from matplotlib.colors import ListedColormap, LogNorm
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from ..batch.zonemap import NO_RECOVERY_DIVERGENT, NO_RECOVERY_PERIODIC, UNFINISHED, UNRESOLVED

    t1, t2 = np.asarray(rmap.t1), np.asarray(rmap.t2)
    e1, e2 = _cell_edges(t1), _cell_edges(t2)
    zone = rmap.grid()
    fast = zone == FAST_RECOVERY
    slow = zone == SLOW_RECOVERY
    dE = np.where(fast, rmap.grid(rmap.dE_max_final), np.nan)
    ts = np.where(fast | slow, rmap.grid(rmap.t_sep), np.nan)
    loose = fast & ~rmap.grid(rmap.converged)
    T_star = float(rmap.T_star)
    # Flat colours of the cells without a value: 1 slow, 2 no recovery, 3 no class.
    flat = np.full(zone.shape, np.nan)
    flat[slow] = 1
    flat[(zone == NO_RECOVERY_DIVERGENT) | (zone == NO_RECOVERY_PERIODIC)] = 2
    flat[(zone == UNRESOLVED) | (zone == UNFINISHED)] = 3
    c_slow, c_none, c_unk = MOTION_COLORS[_SLOW], "#d4d4d4", "#8c8c8c"
    flat_cmap = ListedColormap([c_slow, c_none, c_unk])

    fig, axes = plt.subplots(1, 2, figsize=(10.6, 11.2), sharey=True)
    x_lo, x_hi, y_lo, y_hi = min(0.0, e1[0]), e1[-1], e2[0], e2[-1]
    X, Y = np.meshgrid(t1, t2, indexing="ij")
    panels = (
        (axes[0], dE, "viridis", "$\\Delta E_{max}(\\infty)$ of the fast recoveries [N m]",
         "residual nutation energy $\\Delta E_{max}(\\infty) = H^2/2A - E$"),
        (axes[1], ts, "plasma", "separatrix crossing $t_{sep}$ [s]",
         "time to recover $t_{sep}$ (fast and slow)"),
    )
    circles = tuple(getattr(rmap, "circles", ()))
    optima = [o for o in getattr(rmap, "optima", []) if math.isfinite(o.dE_max_final)]
    star_colors = ("#ff4d4d", "#ff9f1c", "#ffffff", "#e040fb", "#00e5ff", "#76ff03")
    for ax, values, cmap, cbar_label, panel_title in panels:
        finite = values[np.isfinite(values)]
        flat_here = flat.copy()
        if ax is axes[1]:
            flat_here[slow] = np.nan  # t_sep is drawn for the slow cells too
        ax.pcolormesh(e1, e2, flat_here.T, cmap=flat_cmap, vmin=0.5, vmax=3.5,
                      shading="flat", rasterized=True)
        if finite.size:
            lo, hi = float(finite.min()), float(finite.max())
            norm = LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 1.01)
            mesh = ax.pcolormesh(e1, e2, values.T, cmap=cmap, norm=norm, shading="flat",
                                 rasterized=True)
            # Under the panel, as wide as it (axes coordinates follow the equal aspect).
            cax = ax.inset_axes([0.0, -0.115, 1.0, 0.018])
            cb = fig.colorbar(mesh, cax=cax, orientation="horizontal")
            cb.set_label(cbar_label)
        if slow.any():
            # Hatching over the slow cells (a contour of the mask at the cell centres).
            ax.contourf(X, Y, slow.astype(float), levels=[0.5, 1.5], colors="none",
                        hatches=["////"], zorder=2)
            ax.contour(X, Y, slow.astype(float), levels=[0.5], colors="#3d6fa8",
                       linewidths=0.6, zorder=2)
        if ax is axes[0] and loose.any():
            ax.plot(X[loose], Y[loose], ".", ms=2.5, color="k", zorder=3)
        per = ZONE_EXTRA_COLORS["no_recovery_periodic"]
        if y_lo <= 0 <= y_hi:
            ax.plot([max(x_lo, 0.0), min(T_star, x_hi)], [0, 0], color=per, lw=3.0,
                    solid_capstyle="butt", zorder=4)
        th = np.linspace(-np.pi / 2, np.pi / 2, 721)
        for r in circles:
            ax.plot(r * np.cos(th), r * np.sin(th), color="k", lw=0.8, ls=(0, (4, 3)),
                    zorder=4)
            ang = math.radians(62)
            ax.text(r * math.cos(ang), r * math.sin(ang), f"{r:g}", fontsize=8, ha="center",
                    va="center", zorder=5,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85))
        for i, o in enumerate(optima):
            ax.plot([o.torque[0]], [o.torque[1]], "*", ms=15,
                    color=star_colors[i % len(star_colors)], mec="k", mew=0.9,
                    zorder=7)
        ax.plot([T_star], [0.0], "o", ms=8, color="#d62728", mec="k", mew=0.8, zorder=6)
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(y_lo, y_hi)
        ax.set_aspect("equal")
        ax.set_xlabel("$T_1$ (minor axis x) [N m]")
        ax.set_title(panel_title, fontsize=10)
        ax.grid(alpha=0.25, lw=0.5)
    axes[0].set_ylabel("$T_2$ (intermediate axis y) [N m]")
    counts = rmap.counts()
    total = max(1, sum(counts.values()))

    def share(*names):
        n = sum(counts.get(k, 0) for k in names)
        return f"{n} cells, {100.0 * n / total:.1f} %"

    handles = [
        Patch(fc=c_slow, ec="#3d6fa8", hatch="////",
              label="slow recovery (crossing after the 2nd min of $\\omega_1$; "
                    f"no $\\Delta E_{{max}}$ shown): {share(_SLOW)}"),
        Patch(fc=c_none, ec="none", label="no recovery (divergent, 001 Fig. 3, or periodic): "
                                          + share("no_recovery_divergent",
                                                  "no_recovery_periodic")),
    ]
    if counts.get("unresolved", 0) or counts.get("unfinished", 0):
        handles.append(Patch(fc=c_unk, ec="none", label="no class (unresolved or unfinished): "
                                                        + share("unresolved", "unfinished")))
    if loose.any():
        handles.append(Line2D([], [], marker=".", ls="", color="k",
                              label=f"{int(loose.sum())} fast cells whose bound missed its "
                                    "tolerance by the cap"))
    handles.append(Line2D([], [], color=ZONE_EXTRA_COLORS["no_recovery_periodic"], lw=3.0,
                          label="periodic solutions: T2 = 0 with T1 < $T^*$ (001 §3.2)"))
    handles.append(Line2D([], [], marker="o", ls="", color="#d62728", mec="k",
                          label=f"$T^*$ = {T_star:.2f} N m (critical torque on x, 001 eq. 24)"))
    if circles:
        handles.append(Line2D([], [], color="k", lw=0.8, ls=(0, (4, 3)),
                              label="|T| = " + ", ".join(f"{r:g}" for r in circles) + " N m"))
    for i, o in enumerate(optima):
        handles.append(Line2D([], [], marker="*", ms=12, ls="",
                              color=star_colors[i % len(star_colors)], mec="k",
                              label=f"least $\\Delta E_{{max}}(\\infty)$, fast, at |T| = "
                                    f"{o.magnitude:g} N m: $-\\alpha$ = {-o.alpha_deg:.2f}°, "
                                    f"{o.dE_max_final:.4g} N m (±{o.dE_max_final_bound:.1g}),"
                                    f" $t_{{sep}}$ = {o.t_sep:.1f} s"))
    for o in getattr(rmap, "optima", []):
        if not math.isfinite(o.dE_max_final):
            handles.append(Line2D([], [], ls="", label=f"|T| = {o.magnitude:g} N m: no fast "
                                                       f"recovery among {o.n_samples} directions"))
    fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=8, frameon=False,
               bbox_to_anchor=(0.51, 0.0), handlelength=1.6, columnspacing=1.2)
    if title is None:
        body, state = _map_craft_and_state(rmap, label)
        title = (f"Residual map: converged $\\Delta E_{{max}}(\\infty)$ and $t_{{sep}}$ over "
                 f"the equatorial torques\n{body}; {state}; classes at t$_{{end}}$ = "
                 f"{rmap.t_end:g} s, residual horizons up to {rmap.residual_cap:g} s; "
                 f"{zone.shape[0]} x {zone.shape[1]} cells")
    fig.suptitle(title, fontsize=11)
    n_rows = -(-len(handles) // 2)
    fig.tight_layout(rect=(0, 0.017 * n_rows + 0.06, 1, 0.965))
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


# -- studies (flatspin_jax.app.studies) -------------------------------------------------------


def _motion_scatter(ax, x, y, motion_names, *, size=22, zorder=3, labelled=None):
    """Points coloured by motion class; one legend entry per class (``labelled`` tracks them)."""
    labelled = set() if labelled is None else labelled
    x, y = np.asarray(x, float), np.asarray(y, float)
    for name, colour in MOTION_COLORS.items():
        sel = np.array([m == name for m in motion_names])
        if not np.any(sel & np.isfinite(y)):
            continue
        label = name.replace("_", " ") if name not in labelled else None
        labelled.add(name)
        ax.scatter(x[sel], y[sel], s=size, color=colour, edgecolor="k", linewidth=0.4,
                   zorder=zorder, label=label)
    return labelled


def plot_polar_sweep(result: dict, *, path=None):
    """001 Figs. 9-10: numerical dE_max(inf) (points coloured by motion class) and the
    Fresnel asymptote eq. 48 (dashed) on each torque line of :func:`studies.polar_sweep`."""
    plt = agg_pyplot()
    curves = result["curves"]
    n = len(curves)
    ncol = 2
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(11, 4.2 * nrow), squeeze=False)
    paper = result.get("paper_mean_abs_diff", {})
    fig_names = {"|T|=30": "001 Fig. 10a", "|T|=16": "001 Fig. 10b", "T1=20": "001 Fig. 9a",
                 "T1=30": "001 Fig. 9b"}
    for ax, c in zip(axes.ravel(), curves, strict=False):
        x = np.asarray(c["x"], float)
        num = np.asarray(c["dE_num"], float)
        fres = np.asarray(c["dE_fresnel"], float)
        names = c["motion_name"]
        ax.plot(x, num, color="0.55", lw=1.0, zorder=2)
        labelled = _motion_scatter(ax, x, num, names)
        ax.plot(x, fres, "--", color="#d62728", lw=1.6, label="Fresnel eq. (48)", zorder=2)
        bad = ~np.asarray(c["eq48_applies"], bool)
        if np.any(bad & np.isfinite(fres)):
            ax.scatter(x[bad], fres[bad], marker="x", color="#d62728", s=28, zorder=4,
                       label="eq. (48) not applicable (slow / no recovery)")
        nor = np.array([m == _NO for m in names])
        if np.any(nor):
            ax.scatter(x[nor], np.zeros(int(nor.sum())), marker="v", s=30,
                       color=MOTION_COLORS[_NO], edgecolor="k", linewidth=0.4,
                       zorder=4, label="no recovery (no dE_max(inf); drawn at 0)"
                       if _NO not in labelled else None)
        if c["kind"] == "polar":
            ax.set_xlabel(r"torque angle $\alpha$ [deg]")
            head = f"|T| = {c['fixed']:g} N m"
        else:
            ax.set_xlabel(r"$T_2$ [N m]")
            head = f"$T_1$ = {c['fixed']:g} N m"
        ax.set_ylabel(r"$\Delta E_{max}(\infty)$ [N m]")
        p = paper.get(c["label"])
        ptxt = f" (paper {p:g})" if p is not None else ""
        ax.set_title(f"{fig_names.get(c['label'], '')}: {head}\n"
                     f"mean |num - eq.48| = {c['mean_abs_diff_all']:.2f} N m{ptxt}; "
                     f"fast only {c['mean_abs_diff_fast']:.2f}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="best")
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    rpm = result.get("spin_rpm", PAPER_SPIN_RPM)
    A, B, C = result["inertia"]
    fig.suptitle(f"dE_max(inf): numerical (t_end = {result['t_end']:g} s) vs Fresnel asymptote; "
                 f"A, B, C = {A:g}, {B:g}, {C:g} kg m$^2$, flat spin {rpm:g} rpm", fontsize=11)
    return _finish(fig, path, dpi=120, close=True)


def plot_phase_sweep(result: dict, *, path=None):
    """Critical torque T1* against nutation phase (000 Table 1 cases marked), and t_sep,
    dE_max(inf) under the fixed equatorial torque, from :func:`studies.phase_sweep`."""
    plt = agg_pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8.5, 10.5), sharex=True)
    ph = np.asarray(result["phase_deg"], float)
    styles = ["-", "--", ":", "-."]
    case_of = {0.0: "A", 90.0: "C", 180.0: "B", 270.0: "D"}
    labelled = set()
    for k, nu in enumerate(result["nu"]):
        ls = styles[k % len(styles)]
        lab = rf"$\nu_{{MAX}}$ = {nu['nu_deg']:g} deg"
        axes[0].plot(ph, nu["T1_star"], ls, color="k", lw=1.4, label=f"T1* analytic, {lab}")
        for p, v in nu["table1"].items():
            pf = float(p)
            axes[0].plot(pf, v["paper"], "o", mfc="none", mec="#d62728", ms=9,
                         label="000 Table 1" if k == 0 and pf == 0.0 else None)
            axes[0].annotate(f"{case_of.get(pf, '')}{k + 1}", (pf, v["paper"]),
                             textcoords="offset points", xytext=(6, 4), fontsize=8)
        for c in nu["checks"]:
            if c["factor"] > 1:
                axes[0].plot(c["phase_deg"], c["T1"], "^" if c["recovered"] else "x",
                             color="#2ca02c", ms=6,
                             label="sim 1.01 T1*: recovered" if k == 0 and c["phase_deg"] == 0
                             else None)
            else:
                axes[0].plot(c["phase_deg"], c["T1"], "v" if not c["recovered"] else "x",
                             color="#9467bd", ms=6,
                             label="sim 0.99 T1*: no recovery" if k == 0 and c["phase_deg"] == 0
                             else None)
        names = [MOTION_NAMES[int(m)] for m in nu["fixed_motion"]]
        axes[1].plot(ph, nu["fixed_t_sep"], ls, color="0.5", lw=1)
        labelled = _motion_scatter(axes[1], ph, nu["fixed_t_sep"], names, size=14,
                                   labelled=labelled)
        axes[2].plot(ph, nu["fixed_dE_final"], ls, color="0.5", lw=1, label=lab)
        _motion_scatter(axes[2], ph, nu["fixed_dE_final"], names, size=14, labelled=labelled)
    T = result["torque"]
    axes[0].set_ylabel(r"critical torque $T_1^*$ [N m]")
    axes[0].set_title(f"H0 = C x {result['spin_rpm']:g} rpm = {result['H0']:.2f} N m s; "
                      "T1* symmetric in phase p <-> 360 - p", fontsize=10)
    axes[1].set_ylabel(r"$t_{sep}$ [s]")
    axes[1].set_title(f"fixed torque T = ({T[0]:g}, {T[1]:g}, {T[2]:g}) N m "
                      "(solid: 20 deg, dashed: 60 deg)", fontsize=10)
    axes[2].set_ylabel(r"$\Delta E_{max}(\infty)$ [N m]")
    axes[2].set_xlabel("nutation phase [deg] (A = 0, C = 90, B = 180, D = 270)")
    axes[2].set_xticks(np.arange(0, 361, 45))
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="best")
    return _finish(fig, path, dpi=120, close=True)


def plot_inertia_triangle(result: dict, *, path=None, levels=(0.25, 0.5, 0.75, 1.0, 2.0)):
    """000 Fig. A.1: I_nor = I_ref/C and T1*/(C Omega0^2) over the inertia triangle
    x = A/C, y = B/C, with curves of constant I_nor (eq. A.1), the loci I_ref = A and
    I_ref = B, the triangle border and the paper craft, from :func:`studies.inertia_triangle`."""
    plt = agg_pyplot()
    from matplotlib.colors import LogNorm

    from .studies import inor_level_curve

    x, y = np.asarray(result["x"]), np.asarray(result["y"])
    X, Y = np.meshgrid(x, y)
    inor = np.asarray(result["I_nor"], float)
    tn = np.asarray(result["T1_star_norm"], float)
    xl = np.linspace(1e-4, 1 - 1e-4, 800)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.6))
    panels = [(inor, r"$I_{nor} = I_{ref}/C$", "viridis", (0.02, 20.0)),
              (tn, r"$T_1^*/(C\,\Omega_0^2)$ (flat spin)", "magma", (1e-3, 10.0))]
    for ax, (Z, title, cmap, (lo, hi)) in zip(axes, panels, strict=True):
        Zc = np.clip(Z, lo, hi)
        lev = np.geomspace(lo, hi, 25)
        cs = ax.contourf(X, Y, Zc, levels=lev, norm=LogNorm(lo, hi), cmap=cmap, extend="both")
        cb = fig.colorbar(cs, ax=ax)
        ticks = [t for t in (1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0, 3.0, 10.0) if lo <= t <= hi]
        cb.set_ticks(ticks)
        cb.set_ticklabels([f"{t:g}" for t in ticks])
        cb.set_label(title + " [-] (log scale)")
        for L in levels:
            yy = inor_level_curve(L, xl)
            ax.plot(xl, yy, color="w", lw=1.1, ls="--")
            j = np.where(np.isfinite(yy))[0]
            if j.size:
                m = j[len(j) // 2]
                ax.annotate(f"{L:g}", (xl[m], yy[m]), color="w", fontsize=8,
                            xytext=(2, 2), textcoords="offset points")
        # loci I_ref = A (I_nor = x) and I_ref = B (I_nor = y)
        ax.contour(X, Y, inor - X, levels=[0.0], colors="#00e5ff", linewidths=1.6)
        ax.contour(X, Y, inor - Y, levels=[0.0], colors="#ff4fd8", linewidths=1.6)
        ax.plot([], [], color="0.6", ls="--", label="constant $I_{nor}$ (eq. A.1), labelled")
        ax.plot([], [], color="#00e5ff", label=r"$I_{nor} = A/C$ ($I_{ref} = A$)")
        ax.plot([], [], color="#ff4fd8", label=r"$I_{nor} = B/C$ ($I_{ref} = B$)")
        ax.plot([0, 0.5, 1, 0], [1, 0.5, 1, 1], color="k", lw=2, label="feasible triangle")
        p = result["paper"]
        ax.plot(p["x"], p["y"], "*", color="#d62728", ms=14, mec="k",
                label="paper craft ({:g}, {:g}, {:g}): ".format(*PAPER_INERTIA)
                      + f"$I_{{nor}}$ = {p['I_nor']:.4f}, "
                      f"$T_1^*$ = {p['T1_star']:.4f} N m")
        ax.set_xlim(0, 1)
        ax.set_ylim(0.5, 1.0)
        ax.set_xlabel("x = A/C")
        ax.set_ylabel("y = B/C")
        ax.set_title(title, fontsize=11)
        ax.legend(fontsize=7, loc="lower left", framealpha=0.9)
    fig.suptitle(f"Inertia triangle (000 Fig. A.1); T1* normalized by C Omega0^2, "
                 f"any C, Omega0 (here {result['spin_rpm']:g} rpm)", fontsize=11)
    return _finish(fig, path, dpi=120, close=True)

__all__ += ["plot_polar_sweep", "plot_phase_sweep", "plot_inertia_triangle"]


def plot_design_trajectory(times, omegas, dE_max, nu_coast_deg, events: dict, *, t_off=None,
                           nu_max_deg=None, dE_max_final=None, path=None, title=None):
    """The recommended recovery (``flatspin design``): body rates [rad/s], dE_max [N m] and
    the nutation the free motion would keep if the thruster were cut at t [deg], against
    time [s], with the events, the cut-off t_off and the bound nu_max. The thruster is on
    until t_off and off after it (flat lines of dE_max and nu)."""
    plt = agg_pyplot()
    times, omegas = np.asarray(times), np.asarray(omegas)
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True,
                             gridspec_kw={"height_ratios": [3, 2, 2]})
    names = ("$\\omega_1$ (minor axis x)", "$\\omega_2$", "$\\omega_3$ (major axis z)")
    for j, col in enumerate(("#1f77b4", "#ff7f0e", "#2ca02c")):
        axes[0].plot(times, omegas[:, j], color=col, lw=0.8, label=names[j])
    axes[0].axhline(0.0, color="0.6", lw=0.5)
    axes[0].set_ylabel("body rates [rad/s]")
    axes[1].plot(times, dE_max, color="#1f4e9c", lw=0.8, label="$\\Delta E_{max}(t)$")
    if dE_max_final is not None and math.isfinite(dE_max_final):
        axes[1].axhline(dE_max_final, color="k", ls=":", lw=1.0,
                        label=f"$\\Delta E_{{max}}(\\infty)$ = {dE_max_final:.4g} N m "
                              "(thruster kept on)")
    axes[1].set_ylabel("$\\Delta E_{max} = H^2/2A - E$ [N m]")
    axes[1].set_ylim(bottom=0.0)
    axes[2].plot(times, nu_coast_deg, color="#7f3f98", lw=0.9,
                 label="final nutation if cut off at $t$")
    if nu_max_deg is not None:
        axes[2].axhline(nu_max_deg, color="#d62728", ls=":", lw=1.0,
                        label=f"bound $\\nu_{{max}}$ = {nu_max_deg:g} deg")
    axes[2].set_ylabel("nutation about x [deg]")
    axes[2].set_yscale("log")
    axes[2].set_xlabel("time $t$ [s]")
    marks = [(events.get("t_sep"), "separatrix crossing", "#d62728", "--")]
    if t_off is not None:
        marks.append((t_off, "thruster cut-off $t_{off}$", "k", "-"))
    for ax in axes:
        for t, label, col, ls in marks:
            if t is not None and math.isfinite(t):
                ax.axvline(t, color=col, ls=ls, lw=0.9,
                           label=f"{label} at {t:.2f} s" if ax is axes[0] else None)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(title or "Recommended recovery: thruster on until $t_{off}$, free motion after")
    return _finish(fig, path)


def _energy_curves(inertia, levels, n=181):
    """Curves of constant normalised energy e = sum h_i^2 / (2 I_i) on the unit momentum
    sphere |h| = 1, as lists of (m, 3) arrays, one list per level."""
    plt = agg_pyplot()
    th = np.linspace(0.0, np.pi, n)
    ph = np.linspace(-np.pi, np.pi, 2 * n)
    TH, PH = np.meshgrid(th, ph, indexing="ij")
    hx, hy, hz = np.sin(TH) * np.cos(PH), np.sin(TH) * np.sin(PH), np.cos(TH)
    A, B, C = inertia
    e = hx**2 / (2 * A) + hy**2 / (2 * B) + hz**2 / (2 * C)
    fig = plt.figure()
    cs = plt.contour(PH, TH, e, levels=sorted(levels))
    out = []
    for segs in cs.allsegs:
        curves = []
        for seg in segs:
            if len(seg) < 2:
                continue
            p, t = seg[:, 0], seg[:, 1]
            curves.append(np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], 1))
        out.append(curves)
    plt.close(fig)
    return out


def _sphere_axes(ax, title=None):
    u, v = np.mgrid[0:2 * np.pi:60j, 0:np.pi:30j]
    ax.plot_surface(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.92",
                    alpha=0.25, linewidth=0, zorder=0)
    for k, name in enumerate(("x (minor)", "y", "z (major)")):
        e = np.zeros(3)
        e[k] = 1.25
        ax.plot(*np.stack([-e, e], axis=1), color="0.5", lw=0.6)
        ax.text(*(1.32 * e / 1.25), name, fontsize=8)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_zlim(-1.1, 1.1)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=10)


def plot_momentum_sphere(inertia, omegas=None, *, times=None, t_sep=None, n_levels=9,
                         path=None, title=None, view=(22.0, 35.0), upto=None, ax=None):
    """The angular-momentum sphere (000 Fig. 1): the body-frame direction h = H/|H| on the
    unit sphere, curves of constant normalised energy e = sum h_i^2/(2 I_i) (polhodes of
    the torque-free motion; grey about z, blue about x), the separatrices e = 1/(2B)
    (red, through +-y), and, when ``omegas`` (n, 3) [rad/s] is given, the recovery
    trajectory h(t) (purple before the separatrix crossing ``t_sep`` [s], blue after),
    drawn up to sample ``upto``. ``inertia`` = (A, B, C) [kg m^2]."""
    plt = agg_pyplot()
    A, B, C = (float(v) for v in inertia)
    e_lo, e_sep, e_hi = 1 / (2 * C), 1 / (2 * B), 1 / (2 * A)
    about_z = list(np.linspace(e_lo, e_sep, n_levels // 2 + 2)[1:-1])
    about_x = list(np.linspace(e_sep, e_hi, n_levels // 2 + 2)[1:-1])
    own = ax is None
    if own:
        fig = plt.figure(figsize=(7, 7))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure
    _sphere_axes(ax, title)
    for levels, col, lw in ((about_z, "0.55", 0.7), (about_x, MOTION_COLORS[_SLOW],
                                                      0.8), ([e_sep], "#d62728", 1.4)):
        for curves in _energy_curves((A, B, C), levels):
            for c in curves:
                ax.plot(c[:, 0], c[:, 1], c[:, 2], color=col, lw=lw)
    ax.plot([], [], color="0.55", lw=0.7, label="constant energy, motion about z")
    ax.plot([], [], color=MOTION_COLORS[_SLOW], lw=0.8,
            label="constant energy, motion about x")
    ax.plot([], [], color="#d62728", lw=1.4, label="separatrix $E = H^2/2B$")
    if omegas is not None:
        w = np.asarray(omegas)
        h = w * np.array([A, B, C])
        h = h / np.linalg.norm(h, axis=1, keepdims=True)
        k = len(h) if upto is None else int(upto)
        t = np.arange(len(h)) if times is None else np.asarray(times)
        before = t <= (t_sep if t_sep is not None and math.isfinite(t_sep) else np.inf)
        sel_b = np.arange(len(h)) < k
        hb = h[before & sel_b]
        ha = h[~before & sel_b]
        if len(hb):
            ax.plot(hb[:, 0], hb[:, 1], hb[:, 2], color="#7f3f98", lw=1.2,
                    label="recovery, before the crossing")
        if len(ha):
            ax.plot(ha[:, 0], ha[:, 1], ha[:, 2], color=MOTION_COLORS[_FAST],
                    lw=1.2, label="recovery, after the crossing")
        ax.scatter(*h[0], color="k", s=25, label="start (flat spin)")
        if k > 0:
            ax.scatter(*h[k - 1], color="#d62728" if k < len(h) else "#1f4e9c", s=20)
    ax.view_init(*view)
    if own:
        ax.legend(loc="lower left", fontsize=7)
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=120)
    return fig


def plot_inertial_attitude(att, *, t_sep=None, t_off=None, path=None, title=None):
    """Spin axis and angular momentum in inertial space during a recovery (000 Fig. 9,
    computed): on the inertial unit sphere, the tip of the body x axis (minor, the
    intended spin axis) and H/|H|; beside it, the angle
    between x and H (nutation about x) and between z and H (about z) [deg] against time
    [s]. ``att`` is an :class:`~flatspin_jax.recovery.attitude.AttitudeTrajectory`. The z-axis
    tip is left out of the sphere (it mirrors the x axis) but its angle to H is plotted."""
    plt = agg_pyplot()
    ts = np.asarray(att.ts)
    x, z, H = np.asarray(att.x_axis), np.asarray(att.z_axis), np.asarray(att.H_inertial)
    h = H / np.linalg.norm(H, axis=1, keepdims=True)
    fig = plt.figure(figsize=(12, 5.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    _sphere_axes(ax, "inertial frame (its axes = the body axes at t = 0)")
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    # The x-axis tip coloured by time: from circling the equator (x perpendicular to H in
    # the flat spin) to spiralling in toward H (spin about x).
    seg = np.stack([x[:-1], x[1:]], axis=1)
    lc = Line3DCollection(seg, cmap="viridis", linewidths=0.8)
    lc.set_array(ts[:-1])
    ax.add_collection(lc)
    ax.plot(*h.T, color="#d62728", lw=2.0, label="$H/|H|$ (inertial momentum direction)")
    ax.plot([], [], color="#3b528b", lw=0.8, label="tip of the body x axis (colour: time)")
    ax.scatter(*h[0], color="#d62728", s=20)
    ax.view_init(20, 40)
    ax.legend(loc="lower left", fontsize=7)
    cb = fig.colorbar(lc, ax=ax, shrink=0.6, pad=0.02)
    cb.set_label("time $t$ [s]")
    ax2 = fig.add_subplot(1, 2, 2)
    ang_x = np.degrees(np.arccos(np.clip(np.sum(x * h, 1), -1, 1)))
    ang_z = np.degrees(np.arccos(np.clip(np.sum(z * h, 1), -1, 1)))
    drift = np.degrees(np.arccos(np.clip(h @ h[0], -1, 1)))
    ax2.plot(ts, ang_x, color=MOTION_COLORS[_FAST], lw=0.9,
             label="angle (x, H): nutation about x")
    ax2.plot(ts, ang_z, color="#2ca02c", lw=0.9, label="angle (z, H): nutation about z")
    ax2.plot(ts, drift, color="k", lw=1.2, ls="--", label="angle (H(t), H(0)): H turns")
    for t, lab, col in ((t_sep, "separatrix crossing", "#d62728"),
                        (t_off, "thruster cut-off", "k")):
        if t is not None and math.isfinite(t):
            ax2.axvline(t, color=col, lw=0.9, ls=":", label=f"{lab} at {t:.1f} s")
    ax2.set_xlabel("time $t$ [s]")
    ax2.set_ylabel("angle [deg]")
    ax2.set_ylim(0, 180)
    ax2.set_yticks(range(0, 181, 30))
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, loc="center right")
    fig.suptitle(title or "Recovery seen from inertial space")
    return _finish(fig, path)


def plot_cone_landscape(landscape: dict, *, optimum_tilt_deg=None, path=None, title=None):
    """dE_max(inf) [N m] over the thruster's mounting cone (tilts a, b [deg]) from
    :func:`flatspin_jax.design.thruster.cone_landscape`: cells coloured on a log scale (with
    contour lines) on the fast recoveries, the slow and no-recovery cells in
    :data:`MOTION_COLORS`, the
    cone boundary, the nominal direction and (``optimum_tilt_deg``) the optimum marked.
    Returns the figure; saves a PNG when ``path`` is given.
    """
    plt = agg_pyplot()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    a = np.asarray(landscape["tilt_a_deg"], float)
    b = np.asarray(landscape["tilt_b_deg"], float)
    dE = np.asarray(landscape["dE_max_final"], float)
    code = np.asarray(landscape["motion"])
    c = float(landscape["cone_half_angle_deg"])
    fast = code == FAST_RECOVERY
    fig, ax = plt.subplots(figsize=(7.4, 6.2))
    # Arrays are indexed [a, b]: transpose so that a runs along x.
    dE_fast = np.where(fast, dE, np.nan)
    if np.any(np.isfinite(dE_fast)):
        from matplotlib.colors import LogNorm

        # Cells, not filled contours: contourf leaves blank half-cells along the fast/slow
        # boundary; a log scale shows the valley of the optimum.
        pos = dE_fast[np.isfinite(dE_fast) & (dE_fast > 0)]
        norm = LogNorm(vmin=max(float(pos.min()), 1e-3), vmax=float(pos.max()))
        pm = ax.pcolormesh(a, b, dE_fast.T, cmap="viridis_r", norm=norm, shading="nearest",
                           rasterized=True)
        levels = np.geomspace(norm.vmin, norm.vmax, 8)[1:-1]
        ct = ax.contour(a, b, dE_fast.T, levels=levels, colors="0.25", linewidths=0.6)
        ax.clabel(ct, fmt="%.3g", fontsize=7)
        fig.colorbar(pm, ax=ax, label=r"$\Delta E_{max}(\infty)$ [N m] (fast recoveries)")
    for name, k in ((_SLOW, SLOW_RECOVERY), (_NO, NO_RECOVERY)):
        mask = np.where(code == k, 1.0, np.nan)
        if np.any(np.isfinite(mask)):
            ax.pcolormesh(a, b, mask.T, cmap=ListedColormap([MOTION_COLORS[name]]),
                          shading="nearest", alpha=0.85, rasterized=True)
    th = np.linspace(0, 2 * np.pi, 361)
    ax.plot(c * np.cos(th), c * np.sin(th), "k-", lw=1.2)
    ax.plot(0, 0, "k+", ms=12, mew=1.5, label="nominal direction")
    if optimum_tilt_deg is not None:
        oa, ob = (float(v) for v in optimum_tilt_deg)
        ax.plot(oa, ob, marker="*", color="#d62728", ms=16, mec="k", ls="none",
                label=f"optimum ({oa:.2f}, {ob:.2f}) deg")
    handles, _ = ax.get_legend_handles_labels()
    handles += [Patch(color=MOTION_COLORS[n], label=n.replace("_", " "))
                for n, k in ((_SLOW, SLOW_RECOVERY), (_NO, NO_RECOVERY)) if np.any(code == k)]
    ax.legend(handles=handles, fontsize=8, loc="upper right")
    ax.set_xlabel("in-plane tilt $a$ [deg] (along $e_1$)")
    ax.set_ylabel("out-of-plane tilt $b$ [deg] (along $e_2$)")
    ax.set_aspect("equal")
    ax.set_xlim(a[0], a[-1])
    ax.set_ylim(b[0], b[-1])
    T0 = np.asarray(landscape.get("torque_nominal", [np.nan] * 3), float)
    ax.set_title(title or f"thruster cone {c:g} deg, nominal T = ({T0[0]:.2f}, {T0[1]:.2f}, "
                 f"{T0[2]:.2f}) N m, t_end = {landscape.get('t_end', float('nan')):g} s",
                 fontsize=10)
    ax.grid(alpha=0.3)
    return _finish(fig, path, dpi=130)


# -- design fronts and robust designs (flatspin_jax.design.pareto / .robust) --------------


def _field(result, name):
    """A field of a result NamedTuple or of its ``to_json()`` dict."""
    return result[name] if isinstance(result, dict) else getattr(result, name)


def _floats(v):
    return np.asarray([np.nan if x is None else x for x in np.ravel(v)], float).reshape(
        np.shape(v))


def plot_pareto(result, *, path=None, mark=None):
    """Trade-offs of :func:`design.pareto.pareto_front`: |T| [N m] against dE_max(inf)
    [N m] (left, log scale) and against t_sep [s] (right).

    Per panel: the fast grid directions as faint dots (the design space), each magnitude's
    optimum of that panel's objective (faint when dominated), the non-dominated front
    highlighted and labelled with its alpha [deg]. ``mark`` (a front dict, or any dict with
    magnitude, dE_max_final, t_sep) adds a star for a chosen design in both panels.
    ``result`` is a ParetoResult or its ``to_json()``. Saves a PNG when ``path`` is given.
    """
    plt = agg_pyplot()
    mags = _floats(_field(result, "magnitudes"))
    g_alpha = _floats(_field(result, "grid_alpha_deg"))
    g_code = np.asarray(_field(result, "grid_motion"), int)
    fast = g_code == FAST_RECOVERY
    colour = MOTION_COLORS[_FAST]
    panels = [
        ("dE_max_final", "alpha_dE_deg", "on_front_dE", "grid_dE",
         "$\\Delta E_{max}(\\infty)$ [N m]", "least residual $\\Delta E_{max}(\\infty)$"),
        ("t_sep", "alpha_t_deg", "on_front_t", "grid_t_sep",
         "separatrix crossing $t_{sep}$ [s]", "earliest crossing $t_{sep}$"),
    ]
    fig, axes = plt.subplots(1, 2, figsize=(12.5, 5.2))
    for ax, (key, akey, fkey, gkey, ylabel, head) in zip(axes, panels, strict=True):
        vals = _floats(_field(result, key))
        alph = _floats(_field(result, akey))
        on = np.asarray(_field(result, fkey), bool)
        grid_v = _floats(_field(result, gkey))
        M = np.broadcast_to(mags[:, None], grid_v.shape)
        ax.scatter(M[fast], grid_v[fast], s=6, color="0.75", lw=0, zorder=1,
                   label=f"fast grid directions ({len(g_alpha)} per |T|)")
        off = ~on & np.isfinite(vals)
        ax.scatter(mags[off], vals[off], s=36, color=colour, alpha=0.3, edgecolor="none",
                   zorder=2, label="optimum per |T|, dominated")
        ax.plot(mags[on], vals[on], "-", color=colour, lw=1.4, zorder=3)
        ax.scatter(mags[on], vals[on], s=44, color=colour, edgecolor="k", lw=0.6, zorder=4,
                   label="non-dominated front (fast recovery)")
        for m, v, a in zip(mags[on], vals[on], alph[on], strict=True):
            ax.annotate(f"{a:.1f}°", (m, v), xytext=(4, 5), textcoords="offset points",
                        fontsize=7, color="0.25")
        bad = ~np.isfinite(vals)
        for m in mags[bad]:
            ax.axvline(m, color=MOTION_COLORS[_NO], ls=":", lw=1.0)
        if np.any(bad):
            ax.plot([], [], ":", color=MOTION_COLORS[_NO],
                    label="|T| without a fast direction")
        if mark is not None:
            ax.scatter([mark["magnitude"]], [mark[key]], marker="*", s=220, color="#d62728",
                       edgecolor="k", lw=0.7, zorder=5,
                       label=f"chosen: |T| = {mark['magnitude']:.2f} N m"
                             + (f", $\\alpha$ = {mark['alpha_deg']:.2f}°"
                                if "alpha_deg" in mark else ""))
        if key == "dE_max_final":
            ax.set_yscale("log")
        ax.set_xlabel("torque magnitude |T| [N m]")
        ax.set_ylabel(ylabel)
        ax.set_title(f"{head} over $\\alpha$, fast recovery only\n(labels: optimal "
                     "$\\alpha$, T = |T|(cos $\\alpha$, sin $\\alpha$, 0))", fontsize=10)
        ax.grid(alpha=0.3, which="both", lw=0.5)
        ax.legend(fontsize=7.5, loc="upper right")
    s = _field(result, "settings")
    A, B, C = s["inertia"]
    w = s["omega0"]
    rpm = rad_s_to_rpm(math.sqrt(sum(x * x for x in w)))
    fig.suptitle(f"Pareto fronts of the equatorial recovery torque; A, B, C = {A:g}, {B:g}, "
                 f"{C:g} kg m$^2$, |$\\omega_0$| = {rpm:.3g} rpm, t$_{{end}}$ = "
                 f"{s['t_end']:g} s", fontsize=11)
    return _finish(fig, path, dpi=120, close=True)


def plot_robust(result, *, path=None):
    """:func:`design.robust.robust_search`: dE_max(inf) [N m] against alpha [deg] for the
    nominal craft, the sample mean and the sample max (each sample faint), the directions
    outside the robust feasible set shaded, both optima marked (top); and the two designs
    judged under nominal / expected / worst conditions with the cross-losses (bottom).
    Saves a PNG when ``path`` is given."""
    plt = agg_pyplot()
    c = _field(result, "curves")
    a = _floats(c["alpha_deg"])
    feas = np.asarray(c["robust_fast"], bool)
    nom_d, rob_d = _field(result, "nominal"), _field(result, "robust")
    get = (lambda d, k: d[k]) if isinstance(nom_d, dict) else getattr
    mode = _field(result, "mode")
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(9.5, 9.0), gridspec_kw={"height_ratios": [3, 2]})
    for i, row in enumerate(_floats(c["samples_dE"])):
        ax.plot(a, row, color="0.7", lw=0.7, label="each sample" if i == 0 else None)
    styles = {"nominal": ("#1f4e9c", "-", "nominal craft, flat spin"),
              "expected": ("#2ca02c", "-", "expected (sample mean)"),
              "worst": ("#d62728", "-", "worst case (sample max)")}
    for key, (col, ls, lab) in styles.items():
        y = _floats(c[key])
        ax.plot(a, np.where(feas | (key == "nominal"), y, np.nan), ls, color=col, lw=1.8,
                label=lab)
        if key != "nominal":
            ax.plot(a, np.where(feas, np.nan, y), ":", color=col, lw=1.0)
    # shade the alpha ranges outside the robust feasible set
    edges = np.concatenate([[a[0]], 0.5 * (a[1:] + a[:-1]), [a[-1]]])
    for i in np.flatnonzero(~feas):
        ax.axvspan(edges[i], edges[i + 1], color="0.9", lw=0, zorder=0)
    ax.axvspan(0, 0, color="0.9", label="not fast in every sample / nominally")
    own = "dE_expected" if mode == "expected" else "dE_worst"
    for d, mk, lab in ((nom_d, "o", "nominal optimum"), (rob_d, "*", f"robust optimum ({mode})")):
        al = get(d, "alpha_deg")
        ax.axvline(al, color="k", lw=0.7, ls="--")
        ax.scatter([al], [get(d, "dE_nominal")], marker=mk, s=140 if mk == "*" else 60,
                   color=styles["nominal"][0], edgecolor="k", zorder=5)
        ax.scatter([al], [get(d, own)], marker=mk, s=140 if mk == "*" else 60,
                   color=styles[mode][0], edgecolor="k", zorder=5,
                   label=f"{lab}: $\\alpha$ = {al:.2f}° (on the nominal and {mode} "
                         "curves)")
    ax.set_yscale("log")
    ax.set_xlabel("torque angle $\\alpha$ [deg] (T = |T| (cos $\\alpha$, sin $\\alpha$, 0))")
    ax.set_ylabel("$\\Delta E_{max}(\\infty)$ [N m]")
    s = _field(result, "samples")
    ax.set_title(f"|T| = {_field(result, 'magnitude'):g} N m; {s['n']} samples: inertias "
                 f"$\\pm${100 * s['spread']:g} %, nutation $\\nu$ = {s['nutation_deg']:g}° "
                 f"at random phase (seed {s['seed']})", fontsize=10)
    ax.grid(alpha=0.3, which="both", lw=0.5)
    ax.legend(fontsize=7.5, loc="lower left", ncol=2)
    # bottom: the two designs under the three conditions
    conds = [("dE_nominal", "nominal"), ("dE_expected", "expected"), ("dE_worst", "worst")]
    x = np.arange(len(conds))
    for j, (d, lab, col) in enumerate(((nom_d, "nominal optimum", "#9ecae1"),
                                       (rob_d, f"robust optimum ({mode})", "#08519c"))):
        v = [get(d, k) for k, _ in conds]
        bars = bx.bar(x + (j - 0.5) * 0.38, v, 0.38, color=col, edgecolor="k", lw=0.5,
                      label=f"{lab}, $\\alpha$ = {get(d, 'alpha_deg'):.2f}°, fast in "
                            f"{100 * get(d, 'fast_fraction'):.0f} % of samples")
        for b, val in zip(bars, v, strict=True):
            bx.annotate(f"{val:.3g}", (b.get_x() + b.get_width() / 2, val), ha="center",
                        va="bottom", fontsize=8)
    bx.set_xticks(x, [f"{n} conditions" for _, n in conds])
    bx.set_ylabel("$\\Delta E_{max}(\\infty)$ [N m]")
    cl = _field(result, "cross_loss")
    bx.set_title("cross-losses: nominal design under uncertainty "
                 f"+{cl['nominal_design_expected']:.3g} (expected), "
                 f"+{cl['nominal_design_worst']:.3g} (worst) N m; robust design at nominal "
                 f"+{cl['robust_design_nominal']:.3g} N m", fontsize=9)
    bx.grid(alpha=0.3, axis="y")
    bx.legend(fontsize=8, loc="upper left")
    return _finish(fig, path, dpi=120, close=True)


__all__ += ["plot_pareto", "plot_robust"]


_PLAN_COLORS = {"constant": "#1f77b4", "duty": "#ff7f0e", "synchronous": "#2ca02c"}


def plot_plan(plans, curves, recommended, ids, candidates, front, nu_max_deg, *, path=None):
    """A recovery plan for the craft's own thrusters (``flatspin plan``): the recommended
    plan's firing timeline (one row per thruster) and its body rates [rad/s]; dE_sep and
    dE_max [N m] and the coast nutation about x [deg] of every plan against time [s] (each
    plan's firings end at its dot, the motion is free after it); and the propellant-time
    plane of every candidate evaluated with the Pareto front. ``curves`` = one dict per plan
    (t, w, dE_sep, dE_max, nu, t_stop, kind)."""
    plt = agg_pyplot()
    fig = plt.figure(figsize=(13, 10))
    gs = fig.add_gridspec(4, 2, width_ratios=[2.2, 1], height_ratios=[1.3, 2, 2, 2])
    p, c = plans[recommended], curves[recommended]
    ax = fig.add_subplot(gs[0, 0])
    rows = {tid: r for r, tid in enumerate(ids)}
    used = sorted({f["thruster"] for f in p.firings}, key=lambda t: rows[t])
    for r, tid in enumerate(used):
        spans = [(f["t_on"], f["t_off"] - f["t_on"]) for f in p.firings if f["thruster"] == tid]
        ax.broken_barh(spans, (r - 0.4, 0.8), color=_PLAN_COLORS[p.kind])
    ax.set_yticks(range(len(used)), used)
    ax.set_xlim(0, c["t"][-1])
    ax.set_title(f"recommended: {p.kind} firing, {p.propellant_kg:.3f} kg, firings end at "
                 f"{p.t_end:.1f} s", fontsize=10)
    ax.grid(alpha=0.3, axis="x")
    ax1 = fig.add_subplot(gs[1, 0], sharex=ax)
    for j, (col, name) in enumerate(zip(("#1f77b4", "#ff7f0e", "#2ca02c"),
                                        ("$\\omega_1$ (x)", "$\\omega_2$", "$\\omega_3$ (z)"),
                                        strict=True)):
        ax1.plot(c["t"], c["w"][:, j], color=col, lw=0.8, label=name)
    ax1.set_ylabel("body rates [rad/s]\n(recommended plan)")
    ax1.legend(loc="upper right", fontsize=7)
    # Every plan's energies and nutation over its own firing time and a coast after it.
    ax2 = fig.add_subplot(gs[2, 0])
    ax3 = fig.add_subplot(gs[3, 0], sharex=ax2)
    ax2.set_xlim(0, max(cv["t"][-1] for cv in curves))
    for q, cv in zip(plans, curves, strict=True):
        col = _PLAN_COLORS[q.kind]
        ax2.plot(cv["t"], cv["dE_sep"], color=col, lw=0.8, label=f"{q.kind}: $\\Delta E_{{sep}}$")
        ax2.plot(cv["t"], cv["dE_max"], color=col, lw=0.8, ls="--",
                 label=f"{q.kind}: $\\Delta E_{{max}}$")
        ax3.plot(cv["t"], np.where(np.isfinite(cv["nu"]), cv["nu"], 90.0), color=col, lw=0.9,
                 label=q.kind)
        ax3.plot([q.t_end], [q.nu_final_deg], "o", color=col, ms=5)
    ax2.axhline(0.0, color="0.5", lw=0.6)
    ax2.set_ylabel("energy distance [N m]\n($\\Delta E_{sep} < 0$: recovered)")
    ax2.legend(loc="upper right", fontsize=7, ncol=2)
    ax3.axhline(nu_max_deg, color="#d62728", ls=":", lw=1.0,
                label=f"$\\nu_{{max}}$ = {nu_max_deg:g} deg")
    ax3.set_yscale("log")
    ax3.set_ylabel("coast nutation about x [deg]\n(90: not recovered)")
    ax3.set_xlabel("time $t$ [s]")
    ax3.legend(loc="upper right", fontsize=7)
    for a in (ax1, ax2, ax3):
        a.grid(alpha=0.3)
    axp = fig.add_subplot(gs[:, 1])
    for kind, col in _PLAN_COLORS.items():
        pts = np.array([(x[2], x[1]) for x in candidates if x[0].split()[0] == kind
                        and np.isfinite(x[1]) and np.isfinite(x[2])]).reshape(-1, 2)
        if len(pts):
            axp.scatter(pts[:, 0], pts[:, 1], s=12, color=col, alpha=0.5,
                        label=f"{kind} candidates")
    fr = np.array([(candidates[i][2], candidates[i][1]) for i in front]).reshape(-1, 2)
    if len(fr):
        o = np.argsort(fr[:, 0])
        axp.step(fr[o, 0], fr[o, 1], where="post", color="k", lw=1.0, label="Pareto front")
    for q in plans:
        axp.plot([q.t_end], [q.propellant_kg], "*", ms=13, color=_PLAN_COLORS[q.kind],
                 mec="k", label=f"{q.kind} plan")
    axp.set_xlabel("time to $\\nu \\leq \\nu_{max}$ [s]")
    axp.set_ylabel("propellant [kg]")
    axp.set_yscale("log")
    axp.grid(alpha=0.3)
    axp.legend(fontsize=7)
    axp.set_title("propellant against time", fontsize=10)
    fig.suptitle("Flat-spin recovery plan: which thrusters to fire, when, for how long")
    fig.tight_layout()
    return _finish(fig, path)


__all__ += ["plot_plan"]
