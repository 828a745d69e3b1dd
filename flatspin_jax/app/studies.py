"""Parameter studies behind the papers' figures and tables.

* :func:`polar_sweep` - numerical dE_max(inf) against the Fresnel asymptote (001 eq. 48)
  along the torque lines of 001 Figs. 9-10 (|T| fixed, alpha varying; T1 fixed, T2
  varying), with the motion class of every point (001 Table 2);
* :func:`phase_sweep` - the flat-spin critical torque T1* (000 eqs. 25-27) of a nutated
  initial state over every nutation phase, generalizing 000 Table 1's cases A-D (phases
  0/180/90/270 deg), with a simulation check of the threshold and, under one fixed
  equatorial torque, t_sep and dE_max(inf) against phase;
* :func:`inertia_triangle` - the normalized reference inertia I_nor = I_ref/C and the
  normalized flat-spin critical torque T1*/(C Omega0^2) over the feasible inertia triangle
  x = A/C, y = B/C (000 Appendix A, Fig. A.1).

Each returns a dict of numpy arrays and floats; :func:`to_jsonable` makes it
JSON-serializable (NaN -> None). The library never flips ``jax_enable_x64``: callers (the
``experiments/`` scripts, the tests) enable float64 themselves.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..analytic.equatorial import delta_E_max_asymptotic
from ..analytic.minor_axis import I_nor, critical_torque, inor_curve
from ..analytic.published import MEAN_ABS_DIFF_001, TABLE1_000, TABLE1_000_LEVELS
from ..physics.body import Spacecraft
from ..physics.states import NUTATION_CASES, nutated_state
from ..physics.torque import constant_torque, polar_torque
from ..physics.units import PAPER_INERTIA, PAPER_SPIN_RPM, rpm_to_rad_s
from ..recovery.classify import MOTION_NAMES, NO_RECOVERY, SLOW_RECOVERY
from ..recovery.evaluate import Evaluation, evaluate

__all__ = [
    "study_parser",
    "write_study",
    "to_jsonable",
    "polar_sweep",
    "phase_sweep",
    "inertia_triangle",
    "inor_level_curve",
    "fresnel_curve",
    "phase_state",
    "PAPER_MEAN_ABS_DIFF",
    "TABLE1_T1_STAR",
]

#: 001 sec. 5.5: average absolute differences [N m] between numerical and eq. 48, by torque
#: line (analytic.published.MEAN_ABS_DIFF_001 as numbers).
PAPER_MEAN_ABS_DIFF = {k: float(v) for k, v in MEAN_ABS_DIFF_001.items()}

#: 000 Table 1 T1* [N m] as printed, by nu_MAX [deg] and nutation phase [deg] (cases A 0,
#: C 90, B 180, D 270: physics.states.NUTATION_CASES). 2C/2D print 3.701; the critical
#: torque of eqs. (25)-(27) is 3.6924 (ERRATA E-000-T1-CD).
TABLE1_T1_STAR = {
    nu: {float(NUTATION_CASES[case]): float(TABLE1_000[f"{level}{case}"][5]) for case in "ACBD"}
    for level, nu in zip("12", TABLE1_000_LEVELS, strict=True)  # rows 1x, 2x: nu_MAX [deg]
}


def to_jsonable(obj):
    """numpy / jax arrays and scalars -> lists and floats, NaN/inf -> None (recursively)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (jax.Array, np.ndarray)):
        return to_jsonable(np.asarray(obj).tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def study_parser(description: str, default_out):
    """The command line the experiment scripts share: ``--out DIR`` (default
    ``default_out``) and ``--json [FILE]`` (see :func:`write_study`); a script adds its own
    options to the returned :class:`argparse.ArgumentParser`."""
    import argparse

    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--out", default=str(default_out), help="folder for the PNG and JSON")
    ap.add_argument("--json", nargs="?", const="-", default=None, metavar="FILE",
                    help="write the JSON to FILE; without FILE, also print it")
    return ap


def write_study(result: dict, plot, out_dir, name: str, json_arg=None, *, indent=1):
    """Save a study the way the experiment scripts do: ``out_dir/name.png`` drawn by
    ``plot(result, path=...)`` and the JSON of ``result`` in ``out_dir/name.json``, or in
    ``json_arg`` when it is a file name; ``json_arg == "-"`` also prints the JSON.
    Makes ``out_dir``. Returns (png path, json path)."""
    import json
    import pathlib

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = out / f"{name}.png"
    plot(result, path=png)
    payload = json.dumps(to_jsonable(result), indent=indent)
    jpath = out / f"{name}.json" if json_arg in (None, "-") else pathlib.Path(json_arg)
    jpath.write_text(payload)
    if json_arg == "-":
        print(payload)
    return png, jpath


def _f64(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def fresnel_curve(craft: Spacecraft, Omega0, ev: Evaluation, x, *, label: str, kind: str,
                  fixed: float, spread_tol: float = 0.05) -> dict:
    """One torque line of 001 Figs. 9-10: the numerical dE_max(inf) [N m], with its tail
    spread [N m], t_sep [s] and the motion class of each torque [N m] of the evaluation
    ``ev`` (:func:`~flatspin_jax.recovery.evaluate.evaluate`, shape (n,)), against the
    Fresnel asymptote (001 eq. 48) from a flat spin at ``Omega0`` [rad/s]; ``x`` the abscissa.

    Eq. 48 assumes w1 ~ m1 t from t = 0: a fast recovery (001 sec. 5.4). The mean absolute
    difference is over all recovered points (as the paper, sec. 5.5) and over the fast ones
    only; a numerical value whose tail spread exceeds ``spread_tol`` of itself is not yet
    asymptotic (``converged`` False).
    """
    torques = _f64(ev.torque)
    fres = np.asarray(jax.vmap(lambda T: delta_E_max_asymptotic(craft, Omega0, T))(torques))
    num = np.asarray(ev.dE_max_final, float)
    spread = np.asarray(ev.metrics.dE_max_final_spread, float)
    motion = np.asarray(ev.code, int)
    fast = np.asarray(ev.fast, bool)
    converged = np.isfinite(num) & (spread <= spread_tol * np.abs(num) + 1e-3)
    both = np.isfinite(num) & np.isfinite(fres)
    diff = np.abs(num - fres)

    def mad(mask):
        return float(np.mean(diff[mask])) if np.any(mask) else float("nan")

    return {
        "label": label,
        "kind": kind,
        "fixed": fixed,
        "x": np.asarray(x, dtype=float),
        "torque": np.asarray(torques),
        "dE_num": num,
        "dE_spread": spread,
        "dE_fresnel": fres,
        "t_sep": np.asarray(ev.t_sep, float),
        "motion": motion,
        "motion_name": [MOTION_NAMES[int(c)] for c in motion],
        "eq48_applies": fast & both,
        "converged": converged,
        "mean_abs_diff_all": mad(both),
        "mean_abs_diff_fast": mad(both & fast),
        "n_points": int(len(x)),
        "n_fast": int(np.sum(fast)),
        "n_slow": int(np.sum(motion == SLOW_RECOVERY)),
        "n_no_recovery": int(np.sum(motion == NO_RECOVERY)),
    }


def polar_sweep(
    craft: Spacecraft | None = None,
    *,
    spin_rpm: float = PAPER_SPIN_RPM,
    magnitudes=(30.0, 16.0),
    alphas_deg=None,
    t1_values=(20.0, 30.0),
    t2_values=None,
    t_end: float = 200.0,
    spread_tol: float = 0.05,
) -> dict:
    """dE_max(inf) [N m], numerical (the batch evaluator,
    :func:`~flatspin_jax.recovery.evaluate.evaluate`) against the Fresnel asymptote (001
    eq. 48), from a pure flat spin at ``spin_rpm``.

    Curves: for each |T| in ``magnitudes`` over ``alphas_deg`` (default -70..0 deg, 71
    points; 001 Fig. 10a |T| = 30, 10b |T| = 16 N m) and for each T1 in ``t1_values`` over
    ``t2_values`` (default -50..0 N m, 51 points; 001 Fig. 9a T1 = 20, 9b T1 = 30 N m).
    Each curve reports the motion class per point, where eq. 48 applies (fast recovery),
    and the mean absolute difference over all recovered points (as the paper) and over the
    fast ones only.
    """
    craft = Spacecraft.paper() if craft is None else craft
    Omega0 = rpm_to_rad_s(spin_rpm)
    omega0 = jnp.array([0.0, 0.0, Omega0])
    alphas = np.linspace(-70.0, 0.0, 71) if alphas_deg is None else np.asarray(alphas_deg, float)
    t2s = np.linspace(-50.0, 0.0, 51) if t2_values is None else np.asarray(t2_values, float)
    lines = [(jax.vmap(lambda a, m=mag: polar_torque(_f64(m), a))(_f64(np.radians(alphas))),
              alphas, f"|T|={mag:g}", "polar", mag) for mag in magnitudes]
    lines += [(jax.vmap(constant_torque)(_f64(np.stack([np.full_like(t2s, t1), t2s], axis=1))),
               t2s, f"T1={t1:g}", "T2", t1) for t1 in t1_values]
    curves = [fresnel_curve(craft, Omega0, evaluate(craft, omega0, T, t_end=t_end), x,
                            label=label, kind=kind, fixed=float(fixed), spread_tol=spread_tol)
              for T, x, label, kind, fixed in lines]
    return {
        "inertia": np.asarray(craft.inertia),
        "spin_rpm": float(spin_rpm),
        "t_end": float(t_end),
        "curves": curves,
        "paper_mean_abs_diff": dict(PAPER_MEAN_ABS_DIFF),
    }


def phase_state(craft, H0, nu, phase):
    """:func:`nutated_state` [rad/s] for H0 [N m s], nutation ``nu`` and ``phase`` [rad],
    with the exact zeros of 000 eqs. 29/32 at multiples of 90 deg (sin pi ~ 1e-16 would
    move T1* off its w10 = 0 endpoint branch)."""
    w = nutated_state(craft, H0, nu, phase)
    w1 = jnp.where(jnp.abs(jnp.sin(phase)) < 1e-12, 0.0, w[0])
    w2 = jnp.where(jnp.abs(jnp.cos(phase)) < 1e-12, 0.0, w[1])
    return jnp.stack([w1, w2, w[2]])


def phase_sweep(
    craft: Spacecraft | None = None,
    *,
    spin_rpm: float = PAPER_SPIN_RPM,
    nus_deg=(20.0, 60.0),
    n_phase: int = 72,
    check_phases_deg=(0.0, 90.0, 180.0, 270.0),
    check_factors=(0.99, 1.01),
    torque=(10.0, -10.0, 0.0),
    t_end: float = 200.0,
    check_t_end: float = 300.0,
) -> dict:
    """Critical torque T1* [N m] (000 eqs. 25-27, :func:`critical_torque`) against the
    nutation phase [deg] for H0 = C Omega0 and each nu_MAX in ``nus_deg``.

    Phases 0/90/180/270 deg are 000 Table 1's cases A/C/B/D. ``checks``: simulations with
    T = (f T1*, 0, 0) for f in ``check_factors`` at ``check_phases_deg`` (recovered should
    be f > 1). Under the fixed ``torque`` [N m]: t_sep [s], dE_max(inf) [N m] and the
    motion class per phase.
    """
    craft = Spacecraft.paper() if craft is None else craft
    Omega0 = rpm_to_rad_s(spin_rpm)
    H0 = craft.C * Omega0
    phases = np.arange(n_phase) * (360.0 / n_phase)
    out = {"inertia": np.asarray(craft.inertia), "spin_rpm": float(spin_rpm), "H0": float(H0),
           "phase_deg": phases, "torque": np.asarray(torque, float), "t_end": float(t_end),
           "nu": []}
    crit = jax.jit(jax.vmap(lambda nu, p: critical_torque(craft, phase_state(craft, H0, nu, p))))
    states = jax.jit(jax.vmap(lambda nu, p: phase_state(craft, H0, nu, p)))
    for nu in nus_deg:
        nu_r = _f64(np.full(n_phase, math.radians(nu)))
        ph_r = _f64(np.radians(phases))
        w0 = states(nu_r, ph_r)
        T1s, us = crit(nu_r, ph_r)
        T1s = np.asarray(T1s)
        # simulation check of the threshold
        cp = np.asarray(check_phases_deg, float)
        cn = _f64(np.full(len(cp), math.radians(nu)))
        cw = states(cn, _f64(np.radians(cp)))
        cT, _ = crit(cn, _f64(np.radians(cp)))
        rows_w, rows_T, rows_meta = [], [], []
        for i, p in enumerate(cp):
            for f in check_factors:
                rows_w.append(np.asarray(cw[i]))
                rows_T.append([f * float(cT[i]), 0.0, 0.0])
                rows_meta.append((float(p), float(f)))
        chk = evaluate(craft, np.array(rows_w), np.array(rows_T), t_end=check_t_end)
        checks = [
            {"phase_deg": p, "factor": f, "T1": rows_T[j][0],
             "recovered": bool(chk.metrics.recovered[j]), "expected": bool(f > 1.0),
             "t_sep": float(chk.t_sep[j])}
            for j, (p, f) in enumerate(rows_meta)
        ]
        # fixed equatorial torque
        fx = evaluate(craft, np.asarray(w0), np.asarray(torque, float), t_end=t_end)
        table = {}
        for p, paper in TABLE1_T1_STAR.get(float(nu), {}).items():
            j = int(np.argmin(np.abs(phases - p)))
            if abs(phases[j] - p) < 1e-9:
                table[f"{p:g}"] = {"T1_star": float(T1s[j]), "paper": paper}
        out["nu"].append({
            "nu_deg": float(nu),
            "omega0": np.asarray(w0),
            "T1_star": T1s,
            "u_star_deg": np.degrees(np.asarray(us)),
            "table1": table,
            "checks": checks,
            "checks_pass": all(c["recovered"] == c["expected"] for c in checks),
            "fixed_t_sep": fx.t_sep,
            "fixed_dE_final": fx.dE_max_final,
            "fixed_dE_spread": fx.metrics.dE_max_final_spread,
            "fixed_motion": fx.code,
        })
    return out


def inertia_triangle(
    *, n: int = 201, spin_rpm: float = PAPER_SPIN_RPM, C: float = PAPER_INERTIA[2],
    margin: float = 1e-3
) -> dict:
    """I_nor = I_ref/C and T1*/(C Omega0^2) [-] of a pure flat spin over the inertia
    triangle x = A/C, y = B/C, x < y < 1, x + y >= 1 (000 Fig. A.1).

    An ``n`` x ``n`` grid over x in [0, 1], y in [0.5, 1]; points outside the triangle (or
    within ``margin`` of its degenerate edges y = x, where I_ref = 0 and T1* -> inf, and
    y = 1, where I_ref -> inf and T1* -> 0) are NaN. The normalized torque is scale-free
    (C and Omega0 only set the units). Also returns the paper craft's values.
    """
    Omega0 = rpm_to_rad_s(spin_rpm)
    xs = np.linspace(0.0, 1.0, n)
    ys = np.linspace(0.5, 1.0, n)
    X, Y = np.meshgrid(xs, ys)
    inside = (X < Y - margin) & (Y < 1.0 - margin) & (X + Y >= 1.0) & (X > 0)
    safe_x = np.where(inside, X, 0.5)
    safe_y = np.where(inside, Y, 0.75)
    omega0 = _f64(jnp.array([0.0, 0.0, Omega0]))

    @jax.jit
    @jax.vmap
    def point(x, y):
        craft = Spacecraft(x * C, y * C, _f64(C))
        T1, _ = critical_torque(craft, omega0)
        return I_nor(craft), T1 / (C * Omega0**2)

    inor, tn = point(_f64(safe_x.ravel()), _f64(safe_y.ravel()))
    inor = np.where(inside, np.asarray(inor).reshape(X.shape), np.nan)
    tn = np.where(inside, np.asarray(tn).reshape(X.shape), np.nan)
    paper = Spacecraft.paper()
    T1p, _ = critical_torque(paper, _f64(jnp.array([0.0, 0.0, Omega0])))
    return {
        "x": xs, "y": ys, "inside": inside, "I_nor": inor, "T1_star_norm": tn,
        "spin_rpm": float(spin_rpm), "C": float(C),
        "paper": {"x": float(paper.A / paper.C), "y": float(paper.B / paper.C),
                  "I_nor": float(I_nor(paper)),
                  "T1_star": float(T1p),
                  "T1_star_norm": float(T1p) / (float(paper.C) * Omega0**2)},
    }


def inor_level_curve(level: float, x) -> np.ndarray:
    """y(x) on the curve I_nor = ``level`` (000 eq. A.1), NaN outside the triangle."""
    x = np.asarray(x, float)
    y = np.asarray(inor_curve(_f64(level), _f64(x)))
    ok = (y > x) & (y < 1.0) & (x + y >= 1.0)
    return np.where(ok, y, np.nan)
