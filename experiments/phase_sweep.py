"""000 Table 1 cases A-D generalized to every nutation phase: T1*(phase), threshold check,
and t_sep / dE_max(inf) under a fixed equatorial torque.

    python experiments/phase_sweep.py [--out DIR] [--json [FILE]] [--n-phase N] [--t-end S]

Paper craft A, B, C = 200, 300, 400 kg m^2, H0 = C x 5 rpm, nu_MAX = 20 and 60 deg; the
fixed torque is T = (10, -10, 0) N m. Writes DIR/phase_sweep.png and DIR/phase_sweep.json
(DIR defaults to docs/figures); ``--json`` alone also prints the JSON.
"""

from __future__ import annotations

import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)  # a script owns its process

import numpy as np  # noqa: E402

from flatspin_jax.app.plots import plot_phase_sweep  # noqa: E402
from flatspin_jax.app.studies import phase_sweep, study_parser, write_study  # noqa: E402
from flatspin_jax.physics.body import Spacecraft  # noqa: E402
from flatspin_jax.physics.units import PAPER_SPIN_RPM  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
CASES = {0.0: "A", 90.0: "C", 180.0: "B", 270.0: "D"}


def main(argv=None) -> int:
    ap = study_parser(__doc__.splitlines()[0], ROOT / "docs" / "figures")
    ap.add_argument("--n-phase", type=int, default=72, help="phases over [0, 360) deg")
    ap.add_argument("--t-end", type=float, default=200.0)
    args = ap.parse_args(argv)
    if args.n_phase % 4:
        ap.error("--n-phase must be a multiple of 4 (the cases A-D sit at 0/90/180/270 deg)")
    out = pathlib.Path(args.out)

    t0 = time.perf_counter()
    print(f"phase sweep: {args.n_phase} phases x nu_MAX 20, 60 deg ...", file=sys.stderr,
          flush=True)
    res = phase_sweep(Spacecraft.paper(), spin_rpm=PAPER_SPIN_RPM, nus_deg=(20.0, 60.0),
                      n_phase=args.n_phase, check_phases_deg=(0.0, 45.0, 90.0, 180.0, 270.0),
                      t_end=args.t_end)
    res["elapsed_s"] = time.perf_counter() - t0

    print(f"{'nu':>4s} {'case':>4s} {'phase':>6s} {'T1* ours':>9s} {'Table 1':>8s}")
    for nu in res["nu"]:
        for p, v in nu["table1"].items():
            print(f"{nu['nu_deg']:4g} {CASES[float(p)]:>4s} {float(p):6g} {v['T1_star']:9.4f} "
                  f"{v['paper']:8g}")
    print("threshold checks (T = f T1* x-axis):")
    for nu in res["nu"]:
        for c in nu["checks"]:
            flag = "ok" if c["recovered"] == c["expected"] else "FAIL"
            print(f"  nu {nu['nu_deg']:g} phase {c['phase_deg']:5g} f {c['factor']:.2f} "
                  f"T1 {c['T1']:8.4f} recovered {c['recovered']!s:5s} t_sep {c['t_sep']:8.2f} "
                  f"{flag}")
    ph = res["phase_deg"]
    T = res["torque"]
    print(f"fixed torque ({T[0]:g}, {T[1]:g}, {T[2]:g}) N m, every 45 deg:")
    sel = np.isin(ph, np.arange(0, 360, 45))
    for nu in res["nu"]:
        rows = zip(ph[sel], nu["fixed_t_sep"][sel], nu["fixed_dE_final"][sel], strict=True)
        for p, ts, dE in rows:
            print(f"  nu {nu['nu_deg']:g} phase {p:5g}: t_sep {ts:7.2f} s, "
                  f"dE_max(inf) {dE:8.3f} N m")
        print(f"  nu {nu['nu_deg']:g}: T1* range {np.min(nu['T1_star']):.3f}.."
              f"{np.max(nu['T1_star']):.3f} N m")
    print(f"elapsed {res['elapsed_s']:.1f} s")

    png, jpath = write_study(res, plot_phase_sweep, out, "phase_sweep", args.json, indent=1)
    print(f"wrote {png} and {jpath}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
