"""A craft's own reaction-control thrusters and the craft file that describes them.

A craft already in a flat spin has fixed thrusters, each on or off: thruster i sits at the
body position r_i [m] and pushes with the force F_i [N] along the body-fixed unit direction
d_i, with a specific impulse Isp_i [s] and a minimum on-time [s]. Its torque on the body is

    T_i = r_i x F_i d_i  [N m]

(the reaction on the spacecraft, body frame, as :func:`~.torque.thruster_torque`), and it
burns propellant at the rate F_i / (Isp_i g0) [kg/s] while on.

The craft file (JSON) holds the inertias, the thrusters and the measured body rates::

    {"name": "...", "inertia": [A, B, C], "omega0": [w1, w2, w3],
     "thrusters": [{"id": "X+a", "position": [x, y, z], "direction": [dx, dy, dz],
                    "thrust_n": F, "isp_s": Isp, "min_on_s": t_min}, ...]}

(kg m^2, rad/s, m, N, s). :func:`load_craft` rejects unknown keys and names the file and
the field of every error.

Two example craft:

* :func:`paper_rcs_craft` - the papers' craft A, B, C = 200, 300, 400 kg m^2 (000 eq. 23)
  in the pure 5 rpm flat spin about +z, with a typical 12-thruster reaction-control set:
  for each body axis and sign a couple of two 10 N thrusters (opposite forces on opposite
  sides, no net force) with 0.8 m lever arms, so each couple gives 16 N m about its axis.
  One x couple alone is just below the critical minor-axis torque of this state,
  T1* = 16.22 N m (000 eqs. 26-27), so a constant x couple does not recover; the x and -y
  couples together, T = (16, -16, 0) N m, lie in the fast-recovery zone of 001 Fig. 2.
* ``experiments/crafts/small_sat.json`` - a small craft, A, B, C = 12, 15, 20 kg m^2, in a
  3 rpm flat spin about +z with a little nutation (w1 = 0.004, w2 = 0.006 rad/s), with an
  8-thruster set of 1 N cold-gas thrusters (Isp 65 s, minimum on-time 0.2 s, i.e. two
  control periods of 0.1 s): couples about +-x and +-y on 0.07 m lever arms, 0.14 N m
  each, and no z couple. No constant firing of these couples recovers fast: the largest
  torque they make together, |T| = 0.14 sqrt(2) = 0.198 N m, lies below this state's
  least fast-recovery torque, 0.241 N m (equatorial, at alpha = -36 deg or +145 deg, by
  :func:`~flatspin_jax.design.min_torque.min_torque_search` over each quadrant, t_end
  400 s), and the x couple alone below its critical minor-axis torque T1* = 0.340 N m
  (000 eqs. 26-27). That least torque is I Omega^2-sized, 1/50 of the paper craft's
  12.4 N m. Firing synchronously with the nutation recovers it (measured with
  ``flatspin_jax.recovery.schedule.synchronous_schedule``, 0.1 s control period):
  ``SyncLaw(switch_margin=0.3, lead_s=0.5)`` crosses the separatrix at 76.8 s and damps
  the nutation to 4.9 deg by 200.5 s with 0.627 kg of propellant.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .body import Spacecraft
from .units import G0, PAPER_INERTIA, PAPER_SPIN_RPM, rpm_to_rad_s

__all__ = ["ThrusterSet", "CraftFile", "craft_from_dict", "craft_to_dict", "load_craft",
           "save_craft", "paper_rcs_craft", "energy_rates", "THRUSTER_KEYS", "CRAFT_KEYS"]

#: The keys of one thruster in a craft file (all required).
THRUSTER_KEYS = ("id", "position", "direction", "thrust_n", "isp_s", "min_on_s")
#: The keys of a craft file (all required).
CRAFT_KEYS = ("name", "inertia", "omega0", "thrusters")


def energy_rates(craft: Spacecraft, omega, torque):
    """Rates of the two energy distances under the body torque ``torque`` [N m]:
    (d dE_sep/dt, d dE_max/dt) [N m/s], dE_sep = H^2/2B - E and dE_max = H^2/2A - E
    (001 eqs. 20a-b). ``torque`` may carry leading axes (one row per thruster: each row's
    own contribution; the rates are linear in the torque).

    Derivation from the Euler equations (000 eq. 1, I_j w_j' = T_j + gyroscopic terms,
    whose contributions cancel below). With E = (A w1^2 + B w2^2 + C w3^2)/2,
    dE/dt = sum_j I_j w_j w_j' = w . T (the gyroscopic terms sum to w . (h x w) = 0). With
    h = (A w1, B w2, C w3), H^2 = h . h and dh/dt = T - w x h in the body frame,
    dH^2/dt = 2 h . T (h . (w x h) = 0). Hence, for I_ref = B or A,

        d(H^2/2 I_ref - E)/dt = sum_j (I_j / I_ref - 1) w_j T_j,

    that is d dE_sep/dt = ((A - B)/B) w1 T1 + ((C - B)/B) w3 T3 (T2 does not enter) and
    d dE_max/dt = ((B - A)/A) w2 T2 + ((C - A)/A) w3 T3 (T1 does not enter). So a T1
    thruster lowers dE_sep exactly while w1 T1 > 0 and a T2 thruster lowers dE_max while
    w2 T2 < 0 (checked against central differences of a DOP853 solution in
    tests/test_schedule.py).
    """
    w = jnp.asarray(omega)
    T = jnp.asarray(torque)
    inertia = craft.inertia
    sep = jnp.sum((inertia / craft.B - 1.0) * w * T, axis=-1)
    mx = jnp.sum((inertia / craft.A - 1.0) * w * T, axis=-1)
    return sep, mx


def _concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


class ThrusterSet(eqx.Module):
    """n body-fixed on/off thrusters (module docstring).

    ``ids`` a tuple of unique names (static); ``positions`` (n, 3) [m]; ``directions``
    (n, 3) unit vectors (normalised here; a zero or non-finite direction is refused);
    ``thrust_n`` (n,) [N] > 0; ``isp_s`` (n,) [s] > 0; ``min_on_s`` (n,) [s] >= 0. A
    pytree: the arrays pass through jit, vmap and grad. Constructed from concrete numbers
    every value is validated and a ValueError names the thruster id and the field.
    """

    ids: tuple = eqx.field(static=True)
    positions: Array
    directions: Array
    thrust_n: Array
    isp_s: Array
    min_on_s: Array

    def __init__(self, ids, positions, directions, thrust_n, isp_s, min_on_s):
        ids = tuple(ids)
        f = jnp.result_type(float)
        n = len(ids)
        for i, name in enumerate(ids):
            if not isinstance(name, str) or not name:
                raise ValueError(f"thruster {i}: id must be a non-empty string, got {name!r}")
        seen = set()
        for name in ids:
            if name in seen:
                raise ValueError(f"thruster id {name!r} appears more than once (ids must be "
                                 "unique)")
            seen.add(name)
        self.ids = ids

        def arr(value, field, shape):
            try:
                a = jnp.asarray(value, dtype=f)
            except (TypeError, ValueError) as err:
                raise ValueError(f"thrusters: {field} must be numbers, got {value!r}") from err
            if a.shape != shape:
                raise ValueError(f"thrusters: {field} needs shape {shape} for {n} thrusters "
                                 f"{list(ids)}, got {a.shape}")
            return a

        positions = arr(positions, "position", (n, 3))
        directions = arr(directions, "direction", (n, 3))
        thrust = arr(thrust_n, "thrust_n", (n,))
        isp = arr(isp_s, "isp_s", (n,))
        min_on = arr(min_on_s, "min_on_s", (n,))
        if _concrete(positions, directions, thrust, isp, min_on):
            p, d = np.asarray(positions), np.asarray(directions)
            for i, name in enumerate(ids):
                if not np.all(np.isfinite(p[i])):
                    raise ValueError(f"thruster {name!r}: position must be finite [m], got "
                                     f"{p[i].tolist()}")
                norm = float(np.linalg.norm(d[i]))
                if not (math.isfinite(norm) and norm > 0):
                    raise ValueError(f"thruster {name!r}: direction must be a finite nonzero "
                                     f"vector, got {d[i].tolist()}")
                for field, v, lo, strict in (("thrust_n", thrust, 0.0, True),
                                             ("isp_s", isp, 0.0, True),
                                             ("min_on_s", min_on, 0.0, False)):
                    x = float(v[i])
                    if not math.isfinite(x) or (x <= lo if strict else x < lo):
                        need = "> 0" if strict else ">= 0"
                        raise ValueError(f"thruster {name!r}: {field} must be finite and "
                                         f"{need}, got {x}")
        self.positions = positions
        self.directions = directions / jnp.linalg.norm(directions, axis=-1, keepdims=True)
        self.thrust_n = thrust
        self.isp_s = isp
        self.min_on_s = min_on

    @property
    def n(self) -> int:
        """Number of thrusters."""
        return len(self.ids)

    def torques(self) -> Array:
        """(n, 3) body torques T_i = r_i x F_i d_i [N m]."""
        return jnp.cross(self.positions, self.thrust_n[:, None] * self.directions)

    def mass_flow(self) -> Array:
        """(n,) propellant mass flows F_i / (Isp_i g0) [kg/s]."""
        return self.thrust_n / (self.isp_s * G0)

    def index(self, thruster_id: str) -> int:
        """Position of the thruster named ``thruster_id`` (ValueError if unknown)."""
        try:
            return self.ids.index(thruster_id)
        except ValueError:
            raise ValueError(f"no thruster with id {thruster_id!r}; the ids are "
                             f"{list(self.ids)}") from None

    def subset(self, indices) -> "ThrusterSet":
        """The thrusters at ``indices`` (a sequence of ints), in that order."""
        idx = np.asarray([int(i) for i in indices], dtype=int)
        return ThrusterSet([self.ids[int(i)] for i in idx], self.positions[idx],
                           self.directions[idx], self.thrust_n[idx], self.isp_s[idx],
                           self.min_on_s[idx])


@dataclass(frozen=True)
class CraftFile:
    """A craft as its operators know it: ``name``, principal ``inertia`` (A, B, C) with
    A < B < C [kg m^2], its ``thrusters`` (:class:`ThrusterSet`) and the measured body
    rates ``omega0`` (w1, w2, w3) [rad/s]."""

    name: str
    inertia: tuple
    thrusters: ThrusterSet
    omega0: tuple

    def spacecraft(self) -> Spacecraft:
        """The :class:`~.body.Spacecraft` of the inertias."""
        return Spacecraft(*self.inertia)


def _number(x, where: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ValueError(f"{where} must be a number, got {x!r}")
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"{where} must be finite, got {x!r}")
    return v


def _vector(x, where: str, n: int = 3) -> tuple:
    if not isinstance(x, (list, tuple)) or len(x) != n:
        raise ValueError(f"{where} must be a list of {n} numbers, got {x!r}")
    return tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(x))


def _keys(d, allowed, where: str):
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be an object (a dict), got {type(d).__name__}")
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; allowed keys are "
                         f"{list(allowed)}")
    missing = [k for k in allowed if k not in d]
    if missing:
        raise ValueError(f"{where}: missing key(s) {missing}")


def craft_from_dict(d, source: str = "<dict>") -> CraftFile:
    """A :class:`CraftFile` from the craft-file dict (module docstring); every error is a
    ValueError naming ``source`` and the field (``thrusters[2].thrust_n``, ...)."""
    _keys(d, CRAFT_KEYS, source)
    name = d["name"]
    if not isinstance(name, str):
        raise ValueError(f"{source}: name must be a string, got {name!r}")
    inertia = _vector(d["inertia"], f"{source}: inertia")
    omega0 = _vector(d["omega0"], f"{source}: omega0")
    try:
        Spacecraft(*inertia)
    except ValueError as err:
        raise ValueError(f"{source}: inertia: {err}") from None
    thr = d["thrusters"]
    if not isinstance(thr, list) or not thr:
        raise ValueError(f"{source}: thrusters must be a non-empty list, got {thr!r}")
    rows = []
    for i, t in enumerate(thr):
        where = f"{source}: thrusters[{i}]"
        _keys(t, THRUSTER_KEYS, where)
        tid = t["id"]
        if not isinstance(tid, str) or not tid:
            raise ValueError(f"{where}.id must be a non-empty string, got {tid!r}")
        where = f"{source}: thrusters[{i}] ({tid!r})"
        rows.append((tid, _vector(t["position"], f"{where}.position"),
                     _vector(t["direction"], f"{where}.direction"),
                     _number(t["thrust_n"], f"{where}.thrust_n"),
                     _number(t["isp_s"], f"{where}.isp_s"),
                     _number(t["min_on_s"], f"{where}.min_on_s")))
    ids, pos, dirs, f, isp, mon = (list(c) for c in zip(*rows, strict=True))
    try:
        ts = ThrusterSet(ids, pos, dirs, f, isp, mon)
    except ValueError as err:
        raise ValueError(f"{source}: {err}") from None
    return CraftFile(name=name, inertia=inertia, thrusters=ts, omega0=omega0)


def craft_to_dict(c: CraftFile) -> dict:
    """The craft-file dict of ``c`` (inverse of :func:`craft_from_dict`; plain floats)."""
    t = c.thrusters
    pos, dirs = np.asarray(t.positions).tolist(), np.asarray(t.directions).tolist()
    f, isp, mon = (np.asarray(x).tolist() for x in (t.thrust_n, t.isp_s, t.min_on_s))
    return {
        "name": c.name,
        "inertia": [float(v) for v in c.inertia],
        "omega0": [float(v) for v in c.omega0],
        "thrusters": [
            {"id": t.ids[i], "position": pos[i], "direction": dirs[i], "thrust_n": f[i],
             "isp_s": isp[i], "min_on_s": mon[i]}
            for i in range(t.n)
        ],
    }


def load_craft(path) -> CraftFile:
    """Read a craft file (JSON, module docstring); errors name the file and the field."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            d = json.load(fh)
    except OSError as err:
        raise ValueError(f"{path}: cannot read the craft file ({err.strerror})") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err.msg} at line {err.lineno}, column "
                         f"{err.colno})") from None
    return craft_from_dict(d, source=path)


def save_craft(c: CraftFile, path) -> None:
    """Write ``c`` as a craft file (JSON)."""
    with open(os.fspath(path), "w", encoding="utf-8") as fh:
        json.dump(craft_to_dict(c), fh, indent=2)
        fh.write("\n")


def _couples(lever: float):
    """Positions and directions of the 12-thruster couple layout (module docstring): for
    each axis and sign, thrusters a and b on opposite sides of the centre of mass with
    opposite forces, both giving +-lever times F about that axis."""
    ex, ey, ez = np.eye(3)
    rows = []
    # (axis name, arm of thruster a, force direction of a for the + couple): r x d = axis.
    for axis, arm, push in (("X", ey, ez), ("Y", ez, ex), ("Z", ex, ey)):
        for sign, sname in ((1.0, "+"), (-1.0, "-")):
            rows.append((f"{axis}{sname}a", lever * arm, sign * push))
            rows.append((f"{axis}{sname}b", -lever * arm, -sign * push))
    return rows


def paper_rcs_craft() -> CraftFile:
    """The papers' craft A, B, C = 200, 300, 400 kg m^2 (000 eq. 23) in the pure 5 rpm flat
    spin about +z, with the 12-thruster couple layout of the module docstring: 10 N
    thrusters, Isp 220 s, minimum on-time 0.05 s, 0.8 m lever arms (16 N m per couple)."""
    rows = _couples(0.8)
    n = len(rows)
    ts = ThrusterSet([r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows],
                     [10.0] * n, [220.0] * n, [0.05] * n)
    spin = float(rpm_to_rad_s(PAPER_SPIN_RPM))
    return CraftFile(name="paper craft (000 eq. 23) with a 12-thruster RCS",
                     inertia=tuple(float(v) for v in PAPER_INERTIA), thrusters=ts,
                     omega0=(0.0, 0.0, spin))
