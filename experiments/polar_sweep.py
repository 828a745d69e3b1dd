"""001 Table 2 / Figs. 9-10: numerical dE_max(inf) against the Fresnel asymptote (eq. 48).

    python experiments/polar_sweep.py [--out DIR] [--json [FILE]] [--n-alpha N] [--n-t2 N]
                                      [--t-end S]

Paper craft A, B, C = 200, 300, 400 kg m^2, pure flat spin 5 rpm. Writes
DIR/polar_sweep.png and DIR/polar_sweep.json (DIR defaults to docs/figures); ``--json``
alone also prints the JSON, ``--json FILE`` writes it to FILE instead.
"""

from __future__ import annotations

import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)  # a script owns its process

import numpy as np  # noqa: E402

from flatspin_jax.analytic.published import TABLE2_001  # noqa: E402
from flatspin_jax.app.plots import plot_polar_sweep  # noqa: E402
from flatspin_jax.app.studies import polar_sweep, study_parser, write_study  # noqa: E402
from flatspin_jax.physics.body import Spacecraft  # noqa: E402
from flatspin_jax.physics.units import PAPER_SPIN_RPM  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = study_parser(__doc__.splitlines()[0], ROOT / "docs" / "figures")
    ap.add_argument("--n-alpha", type=int, default=71, help="points over alpha in [-70, 0] deg")
    ap.add_argument("--n-t2", type=int, default=51, help="points over T2 in [-50, 0] N m")
    ap.add_argument("--t-end", type=float, default=200.0)
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out)

    t0 = time.perf_counter()
    print(f"polar sweep: {args.n_alpha} alphas x 2 magnitudes + {args.n_t2} T2 x 2 T1, "
          f"t_end = {args.t_end:g} s ...", file=sys.stderr, flush=True)
    res = polar_sweep(Spacecraft.paper(), spin_rpm=PAPER_SPIN_RPM,
                      alphas_deg=np.linspace(-70.0, 0.0, args.n_alpha),
                      t2_values=np.linspace(-50.0, 0.0, args.n_t2), t_end=args.t_end)
    res["elapsed_s"] = time.perf_counter() - t0

    print(f"{'curve':8s} {'pts':>4s} {'fast':>4s} {'slow':>4s} {'none':>4s} "
          f"{'MAD all':>8s} {'MAD fast':>8s} {'paper':>6s}")
    for c in res["curves"]:
        p = res["paper_mean_abs_diff"].get(c["label"], float("nan"))
        print(f"{c['label']:8s} {c['n_points']:4d} {c['n_fast']:4d} {c['n_slow']:4d} "
              f"{c['n_no_recovery']:4d} {c['mean_abs_diff_all']:8.2f} "
              f"{c['mean_abs_diff_fast']:8.2f} {p:6.1f}")
    for c in res["curves"]:
        if c["label"] == "|T|=16":
            row = 50.5  # 001 Table 2, the row of the text's least dE_max(inf)
            j = int(np.argmin(np.abs(c["x"] + row)))
            if abs(c["x"][j] + row) < 1e-9:
                print(f"|T| = 16 N m, alpha = -{row:g} deg: dE_max(inf) = {c['dE_num'][j]:.4f} "
                      f"N m (001 Table 2: {TABLE2_001[row][4]}; long run 1.1303, ERRATA.md "
                      "E-001-T2-dE)")
    print(f"elapsed {res['elapsed_s']:.1f} s")

    png, jpath = write_study(res, plot_polar_sweep, out, "polar_sweep", args.json, indent=1)
    print(f"wrote {png} and {jpath}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
