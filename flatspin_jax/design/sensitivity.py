"""Sensitivity analysis: Jacobians of the recovery metrics with respect to the inertias,
the spin rate and the torque, as a table of normalised elasticities.

Parameters (theta): the principal inertias A, B, C [kg m^2], the pure flat-spin rate
Omega0 [rad/s] (omega0 = (0, 0, Omega0)), the torque components T1, T2, T3 [N m] and the
polar torque angles of :func:`flatspin_jax.physics.torque.polar_torque`: magnitude |T| [N m],
alpha and elevation [deg].

Metrics (y):

* ``T1_star`` [N m] - critical torque on the x axis (000 eqs. 25-27, analytic; it does not
  depend on the torque, whose derivatives are 0);
* ``t_sep`` [s] - separatrix crossing (events.py);
* ``dE_max_final`` [N m] - dE_max(inf) (events.py estimator);
* ``fast_margin`` [rad/s^2] - least w1' between the first peak of w1' after the first w1
  minimum and t_sep; > 0 means a fast recovery (design.recovery_margins);
* ``w1_first_min`` [rad/s] - w1 at its first minimum; >= 0 is 001 sec. 3.3's sufficient
  recovery condition (design.recovery_margins).

Elasticities:

* inertias, Omega0, |T|: e = (dy/dx) x / y = d ln y / d ln x (a 1 % change of x changes
  y by e %);
* torque components T_i: e = (dy/dT_i) |T| / y, the relative change of y per unit
  relative change of |T| applied to that component alone (finite at T_i = 0, e.g. T3);
* angles alpha, elevation: e = (dy/d angle [deg]) / y, the relative change of y per
  degree.

An elasticity is NaN where y is 0 or NaN (a margin at its boundary is not a relative
quantity: read its derivative). Derivatives are forward mode (``jax.jacfwd`` with
``diffrax.ForwardMode()``): one solve with 7 tangents.

:func:`thruster_sensitivity_table` is the same table for a torque made by a
:class:`~flatspin_jax.physics.torque.Thruster` (T = r x F d(tilt)): parameters A, B, C, Omega0,
the force F, the two tilt angles and the lever-arm components r_x, r_y, r_z (one solve
with 10 tangents); :func:`top_sensitivities` picks the largest elasticities of either
table for a one-line summary.
"""

from __future__ import annotations

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..analytic.minor_axis import critical_torque
from ..physics.body import Spacecraft
from ..physics.torque import Thruster, thruster_torque, tilted_direction
from ..recovery.margins import recovery_margins
from ..recovery.simulate import SolverOptions

__all__ = ["METRICS", "PARAMETERS", "THRUSTER_METRICS", "THRUSTER_PARAMETERS",
           "sensitivity_table", "thruster_sensitivity_table", "format_sensitivity_table",
           "top_sensitivities", "critical_torque_of", "prefetch_thruster_sensitivity"]

METRICS = ("T1_star", "t_sep", "dE_max_final", "fast_margin", "w1_first_min")
PARAMETERS = ("A", "B", "C", "Omega0", "T1", "T2", "T3", "magnitude", "alpha", "elevation")
_UNITS = {"T1_star": "N m", "t_sep": "s", "dE_max_final": "N m", "fast_margin": "rad/s^2",
          "w1_first_min": "rad/s", "A": "kg m^2", "B": "kg m^2", "C": "kg m^2",
          "Omega0": "rad/s", "T1": "N m", "T2": "N m", "T3": "N m", "magnitude": "N m",
          "alpha": "deg", "elevation": "deg"}
_FORWARD = SolverOptions(adjoint=diffrax.ForwardMode())
_LEGEND = ("Elasticities: d ln y / d ln x for A, B, C, Omega0, |T|; (dy/dT_i) |T| / y for "
           "T1, T2, T3; (dy/d deg) / y for alpha, elevation.")

THRUSTER_METRICS = ("t_sep", "dE_max_final", "fast_margin", "w1_first_min")
THRUSTER_PARAMETERS = ("A", "B", "C", "Omega0", "F", "tilt_a", "tilt_b", "r_x", "r_y", "r_z")
_THRUSTER_UNITS = {**{k: _UNITS[k] for k in THRUSTER_METRICS + PARAMETERS[:7]}, "F": "N",
                   "tilt_a": "deg", "tilt_b": "deg", "r_x": "m", "r_y": "m", "r_z": "m"}
_THRUSTER_LEGEND = ("Elasticities: d ln y / d ln x for A, B, C, Omega0, F; (dy/dr_i) |r| / y "
                    "for r_x, r_y, r_z; (dy/d deg) / y for tilt_a, tilt_b.")


def _entry(derivative: float, scale: float, value: float) -> dict:
    """One table cell: the derivative and the elasticity derivative * scale / value (NaN
    where the value is 0 or not finite: not a relative quantity there)."""
    ok = math.isfinite(value) and value != 0.0 and math.isfinite(derivative)
    return {"derivative": derivative,
            "elasticity": derivative * scale / value if ok else math.nan}


def _elasticity_table(derivatives: dict, scales: dict, values: dict) -> dict:
    """``{metric: {parameter: _entry(dy/dx, scale of x, y)}}`` from ``derivatives``
    ``{metric: {parameter: dy/dx}}``, the parameters' ``scales`` and the metrics' ``values``
    (plain floats)."""
    return {name: {p: _entry(float(dv), scales[p], float(values[name])) for p, dv in d.items()}
            for name, d in derivatives.items()}


def critical_torque_of(theta):
    """T1* [N m] as a function of theta = (A, B, C, Omega0) (000 eqs. 25-27)."""
    craft = Spacecraft(theta[0], theta[1], theta[2])
    w0 = jnp.stack([jnp.zeros_like(theta[3]), jnp.zeros_like(theta[3]), theta[3]])
    return critical_torque(craft, w0)[0]


def _metrics_of(theta, t_end):
    """(t_sep, dE_max_final, fast_margin, w1_first_min) for theta = (A, B, C, Omega0,
    T1, T2, T3)."""
    craft = Spacecraft(theta[0], theta[1], theta[2])
    w0 = jnp.stack([jnp.zeros_like(theta[3]), jnp.zeros_like(theta[3]), theta[3]])
    r = recovery_margins(craft, w0, theta[4:7], t_end=t_end, options=_FORWARD)
    return jnp.stack([r.metrics.t_sep, r.metrics.dE_max_final, r.fast_margin,
                      r.w1_first_min])


def _jacobians(theta, t_end):
    ts_val = critical_torque_of(theta[:4])
    ts_jac = jax.jacfwd(critical_torque_of)(theta[:4])
    y = _metrics_of(theta, t_end)
    jac = jax.jacfwd(_metrics_of)(theta, t_end)
    return ts_val, ts_jac, y, jac


def _float(x) -> float:
    return float(np.asarray(x))


def sensitivity_table(craft: Spacecraft, Omega0, torque, *, t_end: float = 200.0) -> dict:
    """Derivatives and elasticities of the metrics w.r.t. the parameters (module docstring)
    for a pure flat spin Omega0 [rad/s] about +z under ``torque`` [N m] (2 or 3
    components).

    Returns ``{metric: {parameter: {"derivative": float, "elasticity": float}}}`` plus
    ``"_values"`` (metric and parameter values) and ``"_units"``; plain Python floats
    (NaN where undefined: ``json.dumps`` writes it as NaN).
    """
    T = np.asarray(torque, dtype=np.float64).ravel()
    if T.shape == (2,):
        T = np.concatenate([T, [0.0]])
    if T.shape != (3,) or not np.all(np.isfinite(T)):
        raise ValueError(f"torque needs 2 or 3 finite components [N m], got {torque!r}")
    if not (math.isfinite(float(Omega0)) and float(Omega0) > 0):
        raise ValueError(f"Omega0 must be a positive spin rate [rad/s], got {Omega0!r}")
    theta = np.array([float(craft.A), float(craft.B), float(craft.C), float(Omega0), *T])
    # compiled through flatspin_jax.programs (jit, or a program a command keeps on disk)
    ts_val, ts_jac, y, jac = programs.call("jacobians", _jacobians,
                                           programs.device_array(theta),
                                           programs.device_array(float(t_end)))
    ts_jac, y, jac = np.asarray(ts_jac), np.asarray(y), np.asarray(jac)

    mag = float(np.linalg.norm(T))
    alpha = math.atan2(T[1], T[0])
    elev = math.atan2(T[2], math.hypot(T[0], T[1]))
    # d T / d(|T|, alpha [rad], elevation [rad]) of polar_torque
    ca, sa, ce, se = math.cos(alpha), math.sin(alpha), math.cos(elev), math.sin(elev)
    dT_dpolar = np.array([[ce * ca, -mag * ce * sa, -mag * se * ca],
                          [ce * sa, mag * ce * ca, -mag * se * sa],
                          [se, 0.0, mag * ce]])
    deg = math.pi / 180.0

    values = {"T1_star": _float(ts_val), "t_sep": y[0], "dE_max_final": y[1],
              "fast_margin": y[2], "w1_first_min": y[3]}
    params = {"A": theta[0], "B": theta[1], "C": theta[2], "Omega0": theta[3],
              "T1": T[0], "T2": T[1], "T3": T[2], "magnitude": mag,
              "alpha": math.degrees(alpha), "elevation": math.degrees(elev)}

    def row(grad7):
        """grad7 = dy/d(A, B, C, Omega0, T1, T2, T3) -> derivative per parameter."""
        polar = grad7[4:7] @ dT_dpolar
        d = dict(zip(PARAMETERS[:7], grad7, strict=True))
        d["magnitude"] = polar[0]
        d["alpha"] = polar[1] * deg  # per degree
        d["elevation"] = polar[2] * deg
        return d

    # The scales of _LEGEND: (dy/d deg) / y for the angles (row() gives per-degree
    # derivatives), |T| for each T_i, so that a zero component still gets a finite value.
    scales = {p: 1.0 if p in ("alpha", "elevation") else mag if p in ("T1", "T2", "T3")
              else float(params[p]) for p in PARAMETERS}
    derivatives = {name: row(np.concatenate([ts_jac, np.zeros(3)]) if name == "T1_star"
                             else jac[j - 1]) for j, name in enumerate(METRICS)}
    table = _elasticity_table(derivatives, scales, values)
    table["_values"] = {**{k: float(v) for k, v in values.items()},
                        **{k: float(v) for k, v in params.items()}}
    table["_units"] = dict(_UNITS)
    return table


def format_sensitivity_table(table: dict) -> str:
    """A readable text table: one block per metric, parameters sorted by |elasticity|
    (NaN last)."""
    vals, units = table.get("_values", {}), table.get("_units", _UNITS)
    lines = [table.get("_legend", _LEGEND)]
    for name in METRICS:
        if name not in table:
            continue
        rows = table[name]
        lines.append("")
        lines.append(f"{name} = {vals.get(name, math.nan):.6g} {units.get(name, '')}")
        lines.append(f"  {'parameter':<10} {'value':>12} {'derivative':>14} {'elasticity':>11}")

        def key(item):
            e = item[1]["elasticity"]
            return (not math.isfinite(e), -abs(e) if math.isfinite(e) else 0.0)

        for p, d in sorted(rows.items(), key=key):
            u = units.get(p, "")
            lines.append(f"  {p:<10} {vals.get(p, math.nan):>12.6g} {d['derivative']:>14.6g} "
                         f"{d['elasticity']:>11.4g}   [{units.get(name, '')}/{u}]")
    return "\n".join(lines)


# -- thruster parameters -------------------------------------------------------------------


def _thruster_metrics_of(theta, nominal, t_end):
    """(t_sep, dE_max_final, fast_margin, w1_first_min) for theta = (A, B, C, Omega0, F,
    tilt_a, tilt_b [rad], r_x, r_y, r_z); the torque r x F d(tilt) is built inside so that
    the tangents of F, tilt and r reach the solve through it."""
    T = thruster_torque(theta[7:10], theta[4], tilted_direction(nominal, theta[5:7]))
    y = _metrics_of(jnp.concatenate([theta[:4], T]), t_end)
    return y, (y, T)


def _thruster_jacobians(theta, nominal, t_end):
    # has_aux hands back the primal values of the same (forward-mode) solve: one solve.
    jac, (y, T) = jax.jacfwd(_thruster_metrics_of, has_aux=True)(theta, nominal, t_end)
    return y, T, jac


def thruster_sensitivity_table(craft: Spacecraft, Omega0, thruster: Thruster,
                               tilt=(0.0, 0.0), *, t_end: float = 200.0) -> dict:
    """Derivatives and elasticities of the recovery metrics w.r.t. the inertias, the spin
    and the thruster, for a pure flat spin Omega0 [rad/s] about +z under the torque
    ``thruster.torque(tilt)`` = r x F d(tilt) [N m], ``tilt`` = (a, b) [rad] from the
    nominal direction (:func:`flatspin_jax.physics.torque.tilted_direction`).

    Parameters (``THRUSTER_PARAMETERS``) and their elasticities:

    * A, B, C [kg m^2], Omega0 [rad/s], F [N]: d ln y / d ln x. Since T is linear in F,
      the F elasticity equals the |T| ("magnitude") elasticity of :func:`sensitivity_table`
      at the same torque;
    * tilt_a, tilt_b [deg]: (dy/d deg) / y, the relative change per degree of tilt along
      e1 (in the plane of the nominal direction and z x n) and e2 (of
      :func:`~flatspin_jax.physics.torque.cone_basis`), as for alpha;
    * r_x, r_y, r_z [m]: (dy/dr_i) |r| / y, the relative change per unit relative change of
      the lever arm |r| applied to that component alone (finite at r_i = 0).

    Metrics (``THRUSTER_METRICS``): t_sep, dE_max_final, fast_margin, w1_first_min (module
    docstring). T1_star is left out: it depends on A, B, C, Omega0 only, and those rows
    are in :func:`sensitivity_table`.

    Forward mode: one solve with the 10 tangents (the torque map is differentiated inside
    the same ``jacfwd``). The nominal direction, the mounting cone and Isp are not
    parameters (they do not enter the torque at a given tilt, or enter only through it).

    Returns the structure of :func:`sensitivity_table` (``format_sensitivity_table`` and
    ``json.dumps`` work on it) with ``"_values"`` holding the metric and parameter values
    (tilt in deg) and the torque T1, T2, T3 [N m] at this tilt, ``"_units"``, ``"_legend"``
    and ``"_thruster"`` (position, nominal direction, tilt [rad], torque as lists).
    """
    if not isinstance(thruster, Thruster):
        raise TypeError(f"thruster must be a flatspin_jax.Thruster, got {thruster!r}")
    tilt = np.asarray(tilt, dtype=np.float64).ravel()
    if tilt.shape != (2,) or not np.all(np.isfinite(tilt)):
        raise ValueError(f"tilt needs 2 finite angles (a, b) [rad], got {tilt!r}")
    if not (math.isfinite(float(Omega0)) and float(Omega0) > 0):
        raise ValueError(f"Omega0 must be a positive spin rate [rad/s], got {Omega0!r}")
    r = np.asarray(thruster.position, dtype=np.float64)
    F = float(thruster.force)
    args = _thruster_args(craft, Omega0, thruster, tilt, t_end)
    theta, nominal = np.asarray(args[0]), args[1]
    y, T, jac = programs.call("thruster_jacobians", _thruster_jacobians, *args)
    y, T, jac = np.asarray(y), np.asarray(T), np.asarray(jac)

    deg = math.pi / 180.0
    r_norm = float(np.linalg.norm(r))
    values = dict(zip(THRUSTER_METRICS, (float(v) for v in y), strict=True))
    params = {"A": theta[0], "B": theta[1], "C": theta[2], "Omega0": theta[3], "F": F,
              "tilt_a": math.degrees(tilt[0]), "tilt_b": math.degrees(tilt[1]),
              "r_x": r[0], "r_y": r[1], "r_z": r[2]}

    # The scales of _THRUSTER_LEGEND: (dy/d deg) / y for the tilts (jac is per radian), |r|
    # for each r_i, so that a zero component still gets a finite value.
    scales = {p: 1.0 if p in ("tilt_a", "tilt_b") else r_norm if p in ("r_x", "r_y", "r_z")
              else float(params[p]) for p in THRUSTER_PARAMETERS}
    derivatives = {name: {p: float(jac[j, k]) * (deg if p in ("tilt_a", "tilt_b") else 1.0)
                          for k, p in enumerate(THRUSTER_PARAMETERS)}
                   for j, name in enumerate(THRUSTER_METRICS)}
    table = _elasticity_table(derivatives, scales, values)
    table["_values"] = {**values, **{k: float(v) for k, v in params.items()},
                        "T1": float(T[0]), "T2": float(T[1]), "T3": float(T[2])}
    table["_units"] = dict(_THRUSTER_UNITS)
    table["_legend"] = _THRUSTER_LEGEND
    table["_thruster"] = {"position": r.tolist(),
                          "nominal_direction": np.asarray(nominal).tolist(),
                          "tilt_rad": tilt.tolist(), "torque": T.tolist()}
    return table


def _thruster_args(craft, Omega0, thruster, tilt, t_end):
    """The arrays of the thruster Jacobians' program: theta (A, B, C, Omega0, F, tilt_a,
    tilt_b, r_x, r_y, r_z), the nominal direction, t_end."""
    theta = np.array([float(craft.A), float(craft.B), float(craft.C), float(Omega0),
                      float(thruster.force), *np.asarray(tilt, np.float64).ravel(),
                      *np.asarray(thruster.position, np.float64)])
    return (programs.device_array(theta),
            programs.device_array(thruster.nominal_direction, jnp.float64),
            programs.device_array(float(t_end)))


def prefetch_thruster_sensitivity(craft: Spacecraft, Omega0, thruster: Thruster, *,
                                  t_end: float = 200.0):
    """Load or compile the program of a later :func:`thruster_sensitivity_table` (any
    tilt) in a background thread, where a command keeps its programs
    (:func:`flatspin_jax.programs.prefetch`; otherwise nothing happens). Returns the
    thread or None."""
    if not programs.keeping():
        return None
    return programs.prefetch("thruster_jacobians", _thruster_jacobians,
                             *_thruster_args(craft, Omega0, thruster, (0.0, 0.0), t_end))


def top_sensitivities(table: dict, n: int = 5) -> list[dict]:
    """The ``n`` entries of a sensitivity table (:func:`sensitivity_table` or
    :func:`thruster_sensitivity_table`) with the largest |elasticity|, largest first.

    Each is ``{"metric", "parameter", "elasticity", "derivative", "units", "text"}`` with
    ``units`` those of the derivative ("N m/deg") and ``text`` one line for a report.
    NaN elasticities (a metric at 0 or undefined) are skipped; ties keep table order.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    units = table.get("_units", _UNITS)
    entries = []
    for metric, rows in table.items():
        if metric.startswith("_"):
            continue
        for p, d in rows.items():
            e = float(d["elasticity"])
            if not math.isfinite(e):
                continue
            u = f"{units.get(metric, '')}/{units.get(p, '')}"
            entries.append({"metric": metric, "parameter": p, "elasticity": e,
                            "derivative": float(d["derivative"]), "units": u,
                            "text": f"{metric} w.r.t. {p}: elasticity {e:+.3g} "
                                    f"(d/d{p} = {float(d['derivative']):.4g} {u})"})
    entries.sort(key=lambda x: -abs(x["elasticity"]))  # stable: ties keep table order
    return entries[:n]
