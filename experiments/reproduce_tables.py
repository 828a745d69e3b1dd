"""Reproduce 000 Table 1 and 001 Tables 1-2 with the public API; print published vs computed.

    python experiments/reproduce_tables.py [--json FILE]

Deviations beyond the printed precision are flagged with '!' and explained in ERRATA.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)  # a script owns its process

import jax.numpy as jnp  # noqa: E402

import flatspin_jax as fs  # noqa: E402
from flatspin_jax.analytic import minor_axis  # noqa: E402

CRAFT = fs.Spacecraft(200.0, 300.0, 400.0)
H0 = 209.44  # N m s, C * 5 rpm as printed in 000 Table 1

# 000 Table 1: case -> (u0 deg, Omega_c^2, T1* N m, u* deg)
TABLE_000_1 = {
    "flat": (90.0, 0.05832, 16.22, 23.22),
    "1A": (73.45, 0.06253, 18.98, 30.95),
    "1B": (106.55, 0.05032, 11.47, 16.12),
    "1C": (90.0, 0.05385, 14.12, 20.53),
    "1D": (90.0, 0.05385, 14.12, 20.53),
    "2A": (35.26, 0.05120, 15.83, 35.26),
    "2B": (144.74, 0.03458, 2.245, 3.843),
    "2C": (90.0, 0.03516, 3.701, 6.367),
    "2D": (90.0, 0.03516, 3.701, 6.367),
}

# 001 Table 1: torque -> event times [s] and dE_max final [N m]
TABLE_001_1 = {
    (16.2203, 0.0): dict(t_first_min_w1=32.874, t_sep=53.188, t_w3_zero=55.527,
                         t_w2_zero=61.291, t_s=49.136, dE_max_final=54.831),
    (10.0, -10.0): dict(t_first_min_w1=20.133, t_sep=35.6, t_w3_zero=43.242,
                        t_w2_zero=47.317, t_s=31.365, dE_max_final=4.875),
}

# 001 Table 2 (|T| = 16 N m): -alpha -> (T1, T2 as printed, t(w1 min), t_sep, t(w3=0), dE inf).
# The rows were simulated with T = 16 (cos a, sin a) except row 31.08, whose printed torque
# (13.71, -8.25) reproduces it (ERRATA.md E-001-T2-31).
TABLE_001_2 = {
    31.08: ((13.71, -8.25), 14.85, 17.55, 21.41, 18.0),
    40: ((12.26, -10.28), 16.61, 20.86, 25.71, 8.0),
    45: ((11.31, -11.31), 17.96, 24.28, 30.79, 3.5),
    50: ((10.28, -12.25), 19.14, 28.66, 39.56, 1.17),
    50.5: ((10.18, -12.35), 19.23, 29.10, 40.42, 1.135),
    51: ((10.07, -12.43), 19.31, 29.52, 41.06, 1.14),
    55: ((9.18, -13.01), 19.75, 32.81, 43.03, 2.0),
    60: ((8.0, -13.86), 19.75, 35.63, 45.60, 3.25),
    65: ((6.76, -14.5), 19.65, 39.91, 53.0, 2.2),
    70: ((5.47, -15.03), 19.56, 50.87, 180.0, 0.11),
}


def _decimals(x: float) -> int:
    s = repr(float(x))
    return len(s.split(".")[1].rstrip("0")) if "." in s else 0


def _row(name, published, computed, unit="", tol=None):
    tol = 0.5 * 10 ** (-_decimals(published)) if tol is None else tol
    dev = computed - published if computed is not None and math.isfinite(computed) else None
    flag = "" if dev is not None and abs(dev) <= tol + 1e-12 else "!"
    print(f"    {name:<16} published {published:>10.5g}  computed "
          f"{'--' if computed is None else f'{computed:>10.5f}'} {unit:<5} {flag}")
    return {"quantity": name, "published": published, "computed": computed,
            "deviation": dev, "within_printed_precision": flag == ""}


def table_000_1():
    print("000 Table 1 - critical torque on the minor axis (eqs. 17, 25-27)")
    out = {}
    for case, (u0_p, oc2_p, T1_p, us_p) in TABLE_000_1.items():
        w0 = fs.flat_spin(spin_rpm=5.0) if case == "flat" else fs.nutation_case(
            CRAFT, H0, {"1": 20.0, "2": 60.0}[case[0]], case[1])
        T1, us = minor_axis.critical_torque(CRAFT, w0)
        print(f"  {case}")
        out[case] = [
            _row("u0 [deg]", u0_p, float(jnp.degrees(minor_axis.u0(CRAFT, w0)))),
            _row("Omega_c^2", oc2_p, float(minor_axis.Omega_c2(CRAFT, w0, T1))),
            _row("T1* [N m]", T1_p, float(T1)),
            _row("u* [deg]", us_p, float(jnp.degrees(us))),
        ]
    return out


def _metrics(T):
    m = fs.recovery_metrics(CRAFT, fs.flat_spin(spin_rpm=5.0), jnp.asarray(T, dtype=float))
    return jax.tree_util.tree_map(float, m), fs.motion_name(m)


def table_001_1():
    print("001 Table 1 - recovery events")
    out = {}
    for (T1, T2), ref in TABLE_001_1.items():
        m, motion = _metrics([T1, T2, 0.0])
        print(f"  T = ({T1}, {T2}) N m: {motion}")
        rows = []
        for key, val in ref.items():
            tol = 0.01 if key != "dE_max_final" else 0.01 * val
            rows.append(_row(key, val, getattr(m, key), tol=tol))
        out[f"{T1},{T2}"] = rows
    return out


def table_001_2():
    print("001 Table 2 - |T| = 16 N m")
    out = {}
    for alpha, ((T1, T2), tmin, tsep, tw3, dE) in TABLE_001_2.items():
        t0 = time.perf_counter()
        if alpha != 31.08:
            T1, T2 = (float(x) for x in fs.polar_torque(16.0, math.radians(-alpha))[:2])
        m, motion = _metrics([T1, T2, 0.0])
        print(f"  -alpha = {alpha} deg, T = ({T1:.4f}, {T2:.4f}) N m: {motion} "
              f"({time.perf_counter() - t0:.2f} s)")
        out[str(alpha)] = [
            _row("t(w1 min) [s]", tmin, m.t_first_min_w1, tol=0.01),
            _row("t_sep [s]", tsep, m.t_sep, tol=0.01),
            _row("t(w3=0) [s]", tw3, m.t_w3_zero, tol=0.01 if tw3 < 100 else 1.0),
            _row("dE_max(inf)", dE, m.dE_max_final, "N m"),
        ]
        out[str(alpha)].append({"motion": motion})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", metavar="FILE", help="write every number as JSON")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    result = {"000_table_1": table_000_1(), "001_table_1": table_001_1(),
              "001_table_2": table_001_2(), "version": fs.__version__}
    print(f"done in {time.perf_counter() - t0:.1f} s; '!' = outside the printed precision, "
          "see ERRATA.md")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
