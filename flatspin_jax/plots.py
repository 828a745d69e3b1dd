"""Matplotlib figures. Colours of the motion classes are shared by every figure."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MOTION_COLORS", "plot_recovery"]

#: One colour per motion class, used consistently across figures.
MOTION_COLORS = {
    "no_recovery": "#e6862e",
    "fast_recovery": "#1f4e9c",
    "slow_recovery": "#7fb3e6",
}

_EVENTS = [
    ("t_first_min_w1", "first min $\\omega_1$", "#2ca02c"),
    ("t_sep", "$\\Delta E_{sep}=0$", "#d62728"),
    ("t_w3_zero", "$\\omega_3=0$", "#9467bd"),
    ("t_w2_zero", "$\\omega_2=0$", "#8c564b"),
]


def _agg():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_recovery(times, omegas, dE_max, events: dict, *, title: str = "", path=None,
                  dE_max_final=None, t_s=None, m1=None):
    """w1, w2, w3 [rad/s] and dE_max [N m] against time [s] with the events marked
    (as 001 Figs. 7-8). ``events`` maps metric names (t_sep, ...) to times or None.
    Returns the figure; saves a PNG when ``path`` is given.
    """
    plt = _agg()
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
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
