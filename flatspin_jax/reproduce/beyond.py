"""Pictures beyond the papers: the recovery on the angular-momentum sphere (000 Fig. 1
style, with the trajectory), the spin axis and H in inertial space
(000 Fig. 9, computed from the attitude quaternion), and a frame sequence (GIF) of the
recovery on the sphere. Example: 001 Table 1's T = (10, -10, 0) N m on the paper craft.
"""

from __future__ import annotations

import os

import numpy as np

from ..analytic.published import TEXT_001
from ..physics.torque import constant_torque
from ..physics.units import PAPER_INERTIA, PAPER_SPIN_RPM
from .common import Item, Number, timed

__all__ = ["ITEMS"]

_GREEN = tuple(float(v) for v in TEXT_001["green_T"])  # 001 sec. 4, Table 1, Fig. 7b
_LABEL = (f"T = ({_GREEN[0]:g}, {_GREEN[1]:g}, 0) N m, paper craft, {PAPER_SPIN_RPM:g} rpm "
          "flat spin")


def _run(t_end, n):
    import flatspin_jax as fs
    from flatspin_jax.recovery.attitude import simulate_attitude

    craft = fs.Spacecraft.paper()
    w0 = fs.flat_spin(spin_rpm=PAPER_SPIN_RPM)
    T = constant_torque(_GREEN)
    m = fs.recovery_metrics(craft, w0, T)
    att = simulate_attitude(craft, w0, T, t_end=t_end, n=n)
    return craft, m, att


@timed
def build_sphere(out_dir, *, quick=False, progress=False):
    """The recovery trajectory h(t) = H/|H| (body frame) crossing the separatrix on the
    momentum sphere with its constant-energy curves."""
    import matplotlib.pyplot as plt

    from flatspin_jax.app import plots

    craft, m, att = _run(100.0, 1500 if quick else 4000)
    path = os.path.join(out_dir, "beyond_momentum_sphere.png")
    t_sep = float(m.t_sep)
    plt.close(plots.plot_momentum_sphere(
        PAPER_INERTIA, np.asarray(att.omegas), times=np.asarray(att.ts), t_sep=t_sep,
        path=path, title=f"Recovery on the angular-momentum sphere\n({_LABEL})"))
    # Where the trajectory meets the separatrix: dE_sep = 0 at t_sep (events.py), checked
    # on the rates the attitude run samples.
    import flatspin_jax as fs

    i = int(np.argmax(np.asarray(fs.delta_E_sep(craft, np.asarray(att.omegas))) < 0))
    return Item("beyond-sphere", "Recovery on the angular-momentum sphere", [path], [
        Number("t_sep", "separatrix crossing t_sep (events.py)", t_sep, "s"),
        Number("t_sep_samples", "first sample past the separatrix (attitude run)",
               float(att.ts[i]), "s", note="agrees with t_sep to the sample spacing")],
        caption="Body-frame direction of H on the unit sphere with the torque-free "
                "constant-energy curves (grey: about z; blue: about x) and the separatrices "
                "E = H^2/2B (red). The trajectory starts at the flat spin (+z), winds about "
                "z, crosses the separatrix at t_sep and spirals into x.")


@timed
def build_inertial(out_dir, *, quick=False, progress=False):
    """Spin axis and angular momentum in inertial space (000 Fig. 9, computed)."""
    import matplotlib.pyplot as plt

    from flatspin_jax.app import plots

    craft, m, att = _run(100.0, 1500 if quick else 4000)
    path = os.path.join(out_dir, "beyond_inertial_attitude.png")
    plt.close(plots.plot_inertial_attitude(att, t_sep=float(m.t_sep), path=path,
                                           title=f"Recovery seen from inertial space ({_LABEL})"))
    x, H = np.asarray(att.x_axis), np.asarray(att.H_inertial)
    h = H / np.linalg.norm(H, axis=1, keepdims=True)
    nut = np.degrees(np.arccos(np.clip((x * h).sum(1), -1, 1)))
    turn = np.degrees(np.arccos(np.clip(h[-1] @ h[0], -1, 1)))
    return Item("beyond-inertial", "Spin axis and H in inertial space", [path], [
        Number("nutation_end", "angle between x and H at t = 100 s", nut[-1], "deg"),
        Number("H_turn", "angle between H(100 s) and H(0)", turn, "deg")],
        caption="Attitude quaternion integrated beside the rates (attitude.py). The body x "
                "axis starts perpendicular to H (flat spin) and ends close to it; the body-"
                "fixed torque also turns H itself in inertial space.")


@timed
def build_frames(out_dir, *, quick=False, progress=False):
    """A frame sequence (animated GIF) of the recovery on the momentum sphere."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import PillowWriter

    from flatspin_jax.app import plots

    craft, m, att = _run(80.0, 800 if quick else 1600)
    n_frames = 6 if quick else 24
    path = os.path.join(out_dir, "beyond_recovery.gif")
    w, ts = np.asarray(att.omegas), np.asarray(att.ts)
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    writer = PillowWriter(fps=4)
    with writer.saving(fig, path, dpi=70):
        for k in np.linspace(2, len(ts), n_frames).astype(int):
            ax.cla()
            plots.plot_momentum_sphere(PAPER_INERTIA, w, times=ts,
                                       t_sep=float(m.t_sep), upto=k, ax=ax, n_levels=7,
                                       title=f"t = {ts[k - 1]:.0f} s")
            writer.grab_frame()
    plt.close(fig)
    return Item("beyond-frames", "Recovery animation on the momentum sphere", [path], [],
                caption=f"{n_frames} frames, 0-80 s.")


ITEMS = {"beyond-sphere": build_sphere, "beyond-inertial": build_inertial,
         "beyond-frames": build_frames}
