"""000 Fig. A.1: I_nor = I_ref/C and the flat-spin critical torque T1*/(C Omega0^2) over
the feasible inertia triangle x = A/C, y = B/C (x < y < 1, x + y >= 1).

    python experiments/inertia_triangle.py [--out DIR] [--json [FILE]] [--grid N]

Writes DIR/inertia_triangle.png and DIR/inertia_triangle.json (DIR defaults to
docs/figures); ``--json`` alone also prints the JSON. The paper craft (200, 300, 400 kg m^2,
5 rpm) is x = 0.5, y = 0.75.
"""

from __future__ import annotations

import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)  # a script owns its process

import numpy as np  # noqa: E402

from flatspin_jax.app.plots import plot_inertia_triangle  # noqa: E402
from flatspin_jax.app.studies import inertia_triangle, study_parser, write_study  # noqa: E402
from flatspin_jax.physics.units import PAPER_INERTIA, PAPER_SPIN_RPM  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = study_parser(__doc__.splitlines()[0], ROOT / "docs" / "figures")
    ap.add_argument("--grid", type=int, default=201, help="N x N grid over x, y")
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out)

    t0 = time.perf_counter()
    print(f"inertia triangle: {args.grid}^2 grid ...", file=sys.stderr, flush=True)
    res = inertia_triangle(n=args.grid, spin_rpm=PAPER_SPIN_RPM, C=PAPER_INERTIA[2])
    res["elapsed_s"] = time.perf_counter() - t0
    p = res["paper"]
    print(f"paper craft x = {p['x']}, y = {p['y']}: I_nor = {p['I_nor']:.6f}, "
          f"T1* = {p['T1_star']:.4f} N m, T1*/(C Omega0^2) = {p['T1_star_norm']:.6f}")
    inside = res["inside"]
    tn = res["T1_star_norm"][inside]
    inor = res["I_nor"][inside]
    print(f"cells inside: {int(inside.sum())}; I_nor {np.nanmin(inor):.3g}..{np.nanmax(inor):.3g}; "
          f"T1*/(C Omega0^2) {np.nanmin(tn):.3g}..{np.nanmax(tn):.3g}")
    print(f"{'x':>5s} {'y':>5s} {'I_nor':>8s} {'T1*/(C W0^2)':>13s}")
    for x, y in [(0.1, 0.95), (0.3, 0.8), (0.5, 0.75), (0.5, 0.6), (0.2, 0.99), (0.45, 0.56)]:
        i = int(np.argmin(np.abs(res["y"] - y)))
        j = int(np.argmin(np.abs(res["x"] - x)))
        print(f"{res['x'][j]:5.2f} {res['y'][i]:5.2f} {res['I_nor'][i, j]:8.4f} "
              f"{res['T1_star_norm'][i, j]:13.5f}")
    print(f"elapsed {res['elapsed_s']:.1f} s")

    png, jpath = write_study(res, plot_inertia_triangle, out, "inertia_triangle", args.json,
                             indent=None)
    print(f"wrote {png} and {jpath}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
