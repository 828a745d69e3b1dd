"""Thruster direction search: the continuous-burn thrust direction (and optionally the
mounting point on a face) that recovers fast with the least residual dE_max(inf).

Formulation. A thruster at r [m] pushing with F [N] along d gives T = r x F d [N m]
(:class:`~flatspin_jax.physics.torque.Thruster`). Its direction is the tilt (a, b) [deg] from the
nominal direction, d = :func:`~flatspin_jax.physics.torque.tilted_direction`, restricted to the
mounting cone |(a, b)| <= c (a disk, projection
:func:`~flatspin_jax.physics.torque.project_to_cone`);
with a :class:`~flatspin_jax.physics.torque.Face` the in-plane offset uv [m] of the thruster on the
face is searched too (a box, projection :meth:`Face.project`). The problem is

    minimise dE_max(inf)(x)   subject to   fast_margin(x) > 0   (a fast recovery),

with ``fast_margin`` of :func:`~flatspin_jax.recovery.margins.recovery_margins` (the least
w1' before the separatrix crossing [rad/s^2]; > 0 exactly for a fast recovery and
continuous across the fast/slow boundary).

Constraint handling: an *exact (L1) penalty with a buffer*,

    L(x) = dE_max(inf)/dE_ref + mu * max(0, delta - fast_margin) / m_ref,

m_ref = |T(0)|/A (the scale of w1'), delta = 0.05 m_ref, mu = 10, dE_ref = the best fast
grid value. Why this and not an augmented Lagrangian: in 2-D the fast set is a region, not
a union of intervals, so it cannot be projected onto as in the 1-D residual search; an L1
penalty is exact (the penalised minimiser is the constrained one once mu exceeds the
Lagrange multiplier, no outer loop of mu or multiplier updates, hence one batched Adam
run), and when the constraint is active the minimiser sits on fast_margin = delta > 0,
strictly inside the fast set, so the small oscillation of Adam about it stays fast. On the
paper craft the constraint is inactive at the optimum (the least residual lies well inside
the fast zone, as in 001 Table 2), where the penalty is identically zero.

Method: an ``n_grid`` x ``n_grid`` grid over the cone (points outside dropped) classified
and evaluated on the Taylor engine (:func:`grid_placements`, ~10x faster than the
diffrax evaluator: 31 x 31 directions cost about what 11 x 11 did); the ``n_starts`` best
fast grid points, picked greedily with the points within 1.5 x max(grid spacing, c/5) of
every chosen one excluded so the starts spread over different basins, each refined on two
local engine grids (:func:`refine_starts`: to ~0.04 deg of its local optimum); projected
Adam (``adam.py``, all starts in one jitted batch, tilt in deg, face offsets rescaled so
that the face spans the same numeric range as the cone) from them. Convergence: every
start moves less than ``tol_deg`` in one step (max norm), or ``max_steps``. The answer is
the best *fast* end point, or the best fast (refined) grid point if none is better: never
worse than the grid, always a fast recovery; its ``fast_margin`` and events are those of
the diffrax solve inside the loss (:func:`thruster_loss`'s aux, read by one more run of
the compiled Adam step, :func:`final_evaluation`; the recovery evaluator with its own
program gives the same numbers).

Step sizes: from a refined start Adam needs only a small first step, ``learning_rate`` =
0.03 deg decaying by 0.93 a step (a lane moves up to 0.43 deg, ten times the start's
distance to its optimum). Measured on the design job's search (paper craft, 5 rpm, the
default thruster, 4 starts, ``tol_deg`` 0.01; warm, shared 2-core machine): 17 steps and
2.3 s, against 58 steps and 5.7 s from an 11 x 11 diffrax grid with a first step of 1 deg
decaying by 0.96; the same optimum (tilt -5.80, +0.00 deg, dE_max(inf) 1.1251 N m).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..batch.grid import GridEvaluation, grid_evaluation
from ..physics.body import Spacecraft
from ..physics.torque import Face, Thruster, project_to_cone
from ..programs import device_array
from ..recovery.classify import MOTION_NAMES
from ..recovery.evaluate import Evaluation, as_inertia, evaluation_with_margins, margin_outputs
from ..recovery.margins import recovery_margins
from .adam import FORWARD, AdamOptions, evaluate_loss, forward_grad, prefetch_step, projected_adam

__all__ = ["ThrusterResult", "thruster_search", "cone_landscape"]

_PENALTY_MU = 10.0  # L1 penalty weight on the relative margin deficit
_PENALTY_BUFFER = 0.05  # delta / m_ref: the penalised optimum keeps this fast margin


class ThrusterResult(NamedTuple):
    """Outcome of :func:`thruster_search` (angles in deg, lengths in m, torque in N m,
    dE in N m, times in s, margin in rad/s^2).

    ``tilt_deg`` (a, b) from the nominal direction; ``direction`` the unit thrust
    direction, ``position`` the thruster position (on ``face`` when searched, ``uv_m`` its
    in-plane offset, else None); ``converged``/``steps`` of the Adam run; ``starts_deg`` /
    ``finals_deg`` / ``finals_dE`` the refined starts (tilts) and their end points (dE NaN
    when an end point is not a fast recovery); ``grid_best_dE`` the best fast value of the
    engine grids (the cone grid and the starts' local grids);
    ``evaluation`` the :class:`~flatspin_jax.recovery.evaluate.Evaluation` of the answer
    (its metrics and events: no need to solve it again).
    """

    tilt_deg: tuple[float, float]
    direction: tuple[float, float, float]
    position: tuple[float, float, float]
    torque: tuple[float, float, float]
    dE_max_final: float
    t_sep: float
    motion: str
    fast_margin: float
    converged: bool
    steps: int
    starts_deg: list[tuple[float, float]]
    finals_deg: list[tuple[float, float]]
    finals_dE: list[float]
    uv_m: tuple[float, float] | None
    grid_best_dE: float
    evaluation: Evaluation | None = None


# -- shared with burn.py: validation, the cone grid, starts and the face parameterisation --


def check_inputs(craft, omega0, thruster, face, t_end):
    """Validate the common search inputs; returns omega0 as a (3,) array [rad/s]."""
    if not isinstance(craft, Spacecraft):
        raise ValueError(f"craft must be a Spacecraft, got {type(craft).__name__}")
    if not isinstance(thruster, Thruster):
        raise ValueError(f"thruster must be a Thruster, got {type(thruster).__name__}")
    if face is not None and not isinstance(face, Face):
        raise ValueError(f"face must be a Face or None, got {type(face).__name__}")
    w0 = device_array(omega0, jnp.result_type(float))
    if w0.shape != (3,) or not bool(np.all(np.isfinite(np.asarray(w0)))):
        raise ValueError(f"omega0 needs 3 finite components [rad/s], got {np.asarray(w0)}")
    if not (isinstance(t_end, (int, float)) and math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end must be a positive number [s], got {t_end!r}")
    return w0


def check_count(name, value, minimum):
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= minimum):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def check_search(n_grid, n_starts, max_steps, tol_deg, learning_rate):
    """Validate the settings of a cone search: grid size, starts, Adam steps, the
    convergence tolerance [deg] and the first step [deg]."""
    check_count("n_grid", n_grid, 2)
    check_count("n_starts", n_starts, 1)
    check_count("max_steps", max_steps, 1)
    if not (tol_deg > 0 and learning_rate > 0):
        raise ValueError(f"need tol_deg > 0 and learning_rate > 0, got {tol_deg!r}, "
                         f"{learning_rate!r}")


def cone_deg(thruster: Thruster) -> float:
    """Mounting cone half-angle [deg]."""
    return float(np.rad2deg(float(thruster.cone_half_angle)))


def symmetric_axis(half_width: float, n: int) -> np.ndarray:
    """n points from -w to w, evenly spaced and exactly antisymmetric (x[n-1-i] = -x[i]:
    ``numpy.linspace`` is not, by an ulp, so a tilt b and its mirror -b would give torques
    that differ in the last bit and be solved twice, :func:`solve_distinct`)."""
    # rounded to 1e-12 [units of w]: linspace's 13.999999999999998 prints as the 14 it is
    g = np.round(np.linspace(-half_width, half_width, n), 12)
    g[n - n // 2:] = -g[:n // 2][::-1]  # the upper half mirrors the lower
    if n % 2:
        g[n // 2] = 0.0
    return g


def cone_grid(half_angle_deg: float, n: int) -> np.ndarray:
    """The points (a, b) [deg] of an n x n grid over [-c, c]^2 inside the disk |.| <= c."""
    g = symmetric_axis(half_angle_deg, n)
    a, b = np.meshgrid(g, g, indexing="ij")
    pts = np.stack([a.ravel(), b.ravel()], axis=1)
    return pts[np.hypot(pts[:, 0], pts[:, 1]) <= half_angle_deg * (1 + 1e-12)]


def pick_starts(points: np.ndarray, values: np.ndarray, n: int, spacing: float,
                torques: np.ndarray | None = None) -> list[int]:
    """Indices of up to ``n`` best (least, finite) ``values``, greedily skipping the grid
    neighbours (within 1.5 ``spacing``) of points already picked, then filling up.
    ``torques`` (the points' torques [N m]): a point whose torque equals that of a point
    picked is the same problem and is never picked (with the thruster on the major axis,
    a tilt (a, b) and its mirror (a, -b) give the same torque: r x d ignores d along r)."""
    order = [int(i) for i in np.argsort(values) if np.isfinite(values[i])]
    if torques is not None:
        order = [order[k] for k in sorted(np.unique(torques[order], axis=0,
                                                    return_index=True)[1])]
    chosen: list[int] = []
    for i in order:
        if len(chosen) == n:
            break
        if all(np.max(np.abs(points[i] - points[j])) > 1.5 * spacing for j in chosen):
            chosen.append(i)
    for i in order:
        if len(chosen) == n:
            break
        if i not in chosen:
            chosen.append(i)
    return chosen


class Placement(eqx.Module):
    """Search variables x = (a, b[, u', v']): tilt in deg and, with a face, the offset uv
    [m] rescaled by ``scale`` [m per unit] so the face spans [-ref, ref] like the cone."""

    thruster: Thruster
    face: Face | None
    scale: jax.Array
    cone: jax.Array  # half-angle [deg]
    start_uv: jax.Array  # [m], the face offset used on the grid

    def __init__(self, thruster, face):
        c = cone_deg(thruster)
        ref = c if c > 0 else 10.0
        self.thruster, self.face = thruster, face
        self.cone = device_array(c)  # host values placed without a program each
        if face is None:
            self.scale = device_array(np.zeros(2))
            self.start_uv = device_array(np.zeros(2))
        else:
            self.scale = face.half_size / ref
            # The grid sits at the thruster's own position projected onto the face.
            i = "xyz".index(face.axis[1])
            inplane = jnp.asarray([thruster.position[k] for k in range(3) if k != i])
            self.start_uv = face.project(inplane - face.center)

    @property
    def dim(self) -> int:
        return 2 if self.face is None else 4

    def x_of(self, tilt_deg, uv):
        """Search vector for a tilt [deg] and face offset [m] (numpy, row-wise)."""
        tilt_deg = np.atleast_2d(tilt_deg)
        if self.face is None:
            return tilt_deg
        s = np.asarray(self.scale)
        xuv = np.where(s > 0, np.asarray(uv) / np.where(s > 0, s, 1.0), 0.0)
        return np.concatenate([tilt_deg, np.broadcast_to(xuv, (len(tilt_deg), 2))], axis=1)

    def uv(self, x):
        return None if self.face is None else x[2:4] * self.scale

    def position(self, x):
        return self.thruster.position if self.face is None else self.face.position(self.uv(x))

    def torque(self, x):
        """T = r x F d [N m] at the search vector x."""
        return self.thruster.torque(jnp.deg2rad(x[:2]), self.position(x))

    def project(self, x):
        tilt = project_to_cone(x[:2], self.cone)
        if self.face is None:
            return tilt
        s = self.scale
        uv = self.face.project(x[2:4] * s)
        return jnp.concatenate([tilt, jnp.where(s > 0, uv / jnp.where(s > 0, s, 1.0), 0.0)])


def search_grid(thruster: Thruster, face: Face | None, n_grid: int):
    """The start grid of a cone search: (placement, cone half-angle c [deg], the tilts
    (m, 2) [deg] of the n_grid x n_grid grid inside the cone, their search vectors (m, p)
    with the face offset at the thruster's own position)."""
    place = Placement(thruster, face)
    c = cone_deg(thruster)
    pts = cone_grid(c, n_grid)
    return place, c, pts, place.x_of(pts, place.start_uv)


def answer_fields(thruster: Thruster, placement: Placement, x_best, x0, run) -> dict:
    """The fields a cone search's result reports of its answer ``x_best`` (p,) and of the
    Adam ``run`` from the starts ``x0`` (n, p): tilt_deg, direction, position [m], uv_m
    [m] (None without a face), converged, steps, starts_deg, finals_deg (tilts in deg)."""
    xb = np.asarray(x_best)
    uv = placement.uv(xb)
    return dict(
        tilt_deg=(float(x_best[0]), float(x_best[1])),
        direction=tuple(float(v) for v in np.asarray(thruster.direction(np.deg2rad(xb[:2])))),
        position=tuple(float(v) for v in np.asarray(placement.position(xb))),
        uv_m=None if uv is None else (float(uv[0]), float(uv[1])),
        converged=bool(run.converged),
        steps=int(run.steps),
        starts_deg=[(float(x[0]), float(x[1])) for x in x0],
        finals_deg=[(float(x[0]), float(x[1])) for x in run.x],
    )


# -- evaluation -----------------------------------------------------------------------------


@eqx.filter_jit
def _torques_and_directions(placement, xs):
    return jax.vmap(lambda x: (placement.torque(x),
                               placement.thruster.direction(jnp.deg2rad(x[:2]))))(xs)


def _placement_rows(placement: Placement, xs):
    """(T [N m], d) (N, 3) each at the search vectors xs (N, p), numpy. The rows are
    padded to a multiple of 1024 (copies of the last), so that the grids of every size
    share one compiled program."""
    x = np.atleast_2d(np.asarray(xs, dtype=float))
    n = x.shape[0]
    pad = -n % 1024
    x = np.concatenate([x, np.repeat(x[-1:], pad, axis=0)]) if pad else x
    T, d = _torques_and_directions(placement, device_array(x, jnp.result_type(float)))
    return np.asarray(T)[:n], np.asarray(d)[:n]


def placement_torques(placement: Placement, xs) -> np.ndarray:
    """T = r x F d [N m] at the search vectors xs (N, p), numpy (N, 3)."""
    return _placement_rows(placement, xs)[0]


def placement_directions(placement: Placement, xs) -> np.ndarray:
    """The unit thrust directions d at the search vectors xs (N, p), numpy (N, 3)."""
    return _placement_rows(placement, xs)[1]


def final_evaluation(placement: Placement, xs, data, options: AdamOptions,
                     lanes: int) -> Evaluation:
    """The :class:`Evaluation` with margins at the search vectors xs (n, p), n <= ``lanes``
    the search's Adam lanes (fewer are padded with the first), from the aux of
    :func:`thruster_loss` by one run of the search's compiled Adam step
    (:func:`~.adam.evaluate_loss`; ``data`` and ``options`` those of the search): the
    solve of :func:`~flatspin_jax.recovery.evaluate.evaluate` with margins (the same
    function and solver options), without loading or compiling the evaluator's program
    (4.5 MB compiled: 6-9 s to compile, ~0.9 s to load, 2 cores) for a few points."""
    xs = np.asarray(xs, dtype=float)
    n = len(xs)
    lanes = max(n, int(lanes))
    padded = np.concatenate([xs, np.repeat(xs[:1], lanes - n, axis=0)])
    _, aux = evaluate_loss(thruster_loss, padded, project_placement, None, data,
                           options=options)
    return evaluation_with_margins(jax.tree.map(lambda v: v[:n], aux),
                                   placement_torques(placement, xs))


def solve_distinct(solve, torques: np.ndarray):
    """``solve(torques)`` (a pytree of arrays with the leading axis N) for the torques
    (N, 3) [N m], each distinct torque solved once and its results copied to the rows
    that repeat it bit for bit (mirror-image tilts, :func:`pick_starts`: half of a cone
    grid when the thruster sits on the major axis). A row's results do not depend on the
    other rows of its batch (tests/test_border.py checks the class), so these are the
    numbers of solving every row."""
    _, first, inverse = np.unique(torques, axis=0, return_index=True, return_inverse=True)
    if len(first) == len(torques):
        return solve(torques)
    keep = np.sort(first)  # each distinct torque's first row, in the rows' order
    out = solve(torques[keep])
    take = np.searchsorted(keep, first[np.ravel(inverse)])
    return jax.tree.map(lambda v: np.asarray(v)[take], out)


def grid_placements(craft, omega0, placement: Placement, xs, t_end) -> GridEvaluation:
    """Class, t_sep and dE_max(inf) at the search vectors xs (N, p) on the Taylor engine
    (:func:`~flatspin_jax.batch.grid.grid_evaluation`: the grids, ~10x faster than the
    evaluator and not differentiable), each distinct torque solved once
    (:func:`solve_distinct`)."""
    return solve_distinct(lambda T: grid_evaluation(craft, omega0, T, t_end=t_end),
                          placement_torques(placement, xs))


def refine_starts(craft, omega0, placement: Placement, x0, half_width, t_end, *,
                  k: int = 11, levels: int = 2):
    """Local engine grids around the starts x0 (n, p): each level a k x k grid of tilts
    over +-``half_width`` [deg] about each start (the face offset kept), inside the cone,
    all starts in one batch of :func:`grid_placements`; a start moves to its least fast
    dE_max(inf) [N m] and the next level spans one spacing of this one. Returns (x (n, p),
    dE (n,), inf where no fast point was found: the start is then unchanged).

    Why: a start within a few hundredths of a degree of its local optimum lets projected
    Adam begin with a small step and converge in a few steps (the engine grids cost
    ~0.2 s a level for four starts, an Adam step of four lanes about as much)."""
    x = np.array(x0, dtype=float)
    n = len(x)
    best = np.full(n, np.inf)
    cone = float(placement.cone)
    h = float(half_width)
    for _ in range(levels):
        off = symmetric_axis(h, k)  # mirror offsets give mirror torques, bit for bit
        off[k // 2] = 0.0  # the start itself, exactly: a tilt b = 0 (a symmetric optimum) stays 0
        oa, ob = np.meshgrid(off, off, indexing="ij")
        cand = np.repeat(x[:, None, :], k * k, axis=1)
        cand[:, :, 0] += oa.ravel()
        cand[:, :, 1] += ob.ravel()
        inside = np.hypot(cand[..., 0], cand[..., 1]) <= cone * (1 + 1e-12)
        ev = grid_placements(craft, omega0, placement, cand.reshape(n * k * k, -1), t_end)
        v = np.where(ev.fast & np.isfinite(ev.dE_max_final), ev.dE_max_final, np.inf)
        v = np.where(inside, v.reshape(n, k * k), np.inf)
        j = np.argmin(v, axis=1)
        vj = v[np.arange(n), j]
        better = vj < best
        x[better] = cand[np.arange(n), j][better]
        best = np.where(better, vj, best)
        h = 2 * h / (k - 1)
    return x, best


@forward_grad
def thruster_loss(x, lane, data):
    """The exact-penalty objective of one lane (module docstring): x the search vector,
    ``data`` = {"inertia" [kg m^2], "omega0" [rad/s], "t_end" [s], "placement",
    "dE_ref" [N m], "m_ref" [rad/s^2], "delta" [rad/s^2]}; ``lane`` unused. Module level
    with its data as arguments: a second search reuses the compiled Adam step."""
    del lane
    i = data["inertia"]
    m = recovery_margins(Spacecraft(i[0], i[1], i[2]), data["omega0"],
                         data["placement"].torque(x), t_end=data["t_end"], options=FORWARD)
    deficit = jnp.maximum(0.0, data["delta"] - m.fast_margin)
    value = m.metrics.dE_max_final / data["dE_ref"] + _PENALTY_MU * deficit / data["m_ref"]
    return value, margin_outputs(m)  # what final_evaluation reads


def project_placement(x, lane, data):
    """Projection of a search vector onto the cone (and the face): ``data["placement"]``."""
    del lane
    return data["placement"].project(x)


def cone_landscape(craft: Spacecraft, omega0, thruster: Thruster, *, n: int = 21,
                   t_end: float = 200.0) -> dict:
    """dE_max(inf) [N m] and the motion class over an n x n grid of tilts (a, b) [deg] in
    [-c, c]^2 (c the cone half-angle), for the figure (:func:`plots.plot_cone_landscape`),
    on the Taylor engine (:func:`~flatspin_jax.batch.grid.grid_evaluation`).

    Returns tilt_a_deg (n,), tilt_b_deg (n,), and (n, n) arrays indexed [i, j] at
    (tilt_a_deg[i], tilt_b_deg[j]): dE_max_final [N m] (NaN outside the cone or without a
    recovery), t_sep [s] (NaN likewise), motion (classify codes, -1 outside the cone),
    inside (bool); plus cone_half_angle_deg, torque_nominal [N m] and t_end [s].
    """
    w0 = check_inputs(craft, omega0, thruster, None, t_end)
    check_count("n", n, 2)
    c = cone_deg(thruster)
    g = symmetric_axis(c, n)
    a, b = np.meshgrid(g, g, indexing="ij")
    xs = np.stack([a.ravel(), b.ravel()], axis=1)
    inside = (np.hypot(a, b) <= c * (1 + 1e-12))
    # Only the directions inside the cone are solved (the corners are NaN anyway).
    out = grid_placements(craft, w0, Placement(thruster, None), xs[inside.ravel()], t_end)

    def fill(v, empty):
        full = np.full(n * n, empty, dtype=np.asarray(v).dtype)
        full[inside.ravel()] = v
        return full.reshape(n, n)

    return dict(tilt_a_deg=g, tilt_b_deg=g, dE_max_final=fill(out.dE_max_final, np.nan),
                t_sep=fill(out.t_sep, np.nan), motion=fill(out.code, -1), inside=inside,
                cone_half_angle_deg=c, torque_nominal=np.asarray(thruster.torque()),
                t_end=float(t_end))


def thruster_search(
    craft: Spacecraft,
    omega0,
    thruster: Thruster,
    *,
    face: Face | None = None,
    n_grid: int = 31,
    n_starts: int = 4,
    t_end: float = 200.0,
    max_steps: int = 100,
    tol_deg: float = 1e-3,
    learning_rate: float | None = None,
    decay: float | None = None,
    progress: bool = False,
) -> ThrusterResult:
    """Least dE_max(inf) [N m] over the thrust tilt (a, b) [deg] within the mounting cone
    (and the offset on ``face`` when given) subject to a fast recovery (module docstring).

    ``omega0`` [rad/s] the initial state, ``t_end`` [s] the horizon of each recovery;
    ``learning_rate`` [deg] the first Adam step (decaying by ``decay`` per step; defaults
    0.03 deg and 0.93 from the refined starts, module docstring; with a ``face`` 1.0 and
    0.96, as the offset on the face is not refined and may have far to go); ``tol_deg``
    the per-step movement below which a start counts as converged. Raises ValueError on
    invalid inputs or when no grid point recovers fast.
    """
    if learning_rate is None:
        learning_rate = 0.03 if face is None else 1.0
    if decay is None:
        decay = 0.93 if face is None else 0.96
    w0 = check_inputs(craft, omega0, thruster, face, t_end)
    check_search(n_grid, n_starts, max_steps, tol_deg, learning_rate)
    place, c, pts, xs = search_grid(thruster, face, n_grid)
    f = jnp.result_type(float)
    # The scale of w1': the nominal direction's |T| at the grid's position, over A.
    m_ref = float(np.linalg.norm(np.asarray(thruster.torque(position=place.position(xs[0])))
                                 )) / float(craft.A)

    def loss_data(dE_ref):
        return {"inertia": device_array(as_inertia(craft), f), "omega0": w0,
                "t_end": device_array(t_end, f), "placement": place,
                "dE_ref": device_array(dE_ref, f), "m_ref": device_array(m_ref, f),
                "delta": device_array(_PENALTY_BUFFER * m_ref, f)}

    options = AdamOptions(learning_rate=learning_rate, decay=decay, max_steps=max_steps,
                          tol=tol_deg)
    if len(xs) >= n_starts:
        # n_starts lanes (the grid below has more points): the Adam step compiles in the
        # background meanwhile, where a command keeps its programs (adam.prefetch_step).
        prefetch_step(thruster_loss, xs[:n_starts], project_placement, None, loss_data(1.0),
                      options=options)
    grid = grid_placements(craft, w0, place, xs, t_end)
    fast = grid.fast & np.isfinite(grid.dE_max_final)
    if not np.any(fast):
        raise ValueError(f"no fast recovery on the {n_grid} x {n_grid} grid over the "
                         f"{c:g} deg cone; a stronger thruster or another nominal direction "
                         "is needed")
    dE_grid = np.where(fast, grid.dE_max_final, np.inf)
    ig = int(np.argmin(dE_grid))
    # Starts at least 1.5 x 6 deg apart on a 30 deg cone (the spacing of an 11 x 11 grid),
    # however fine the grid: distinct basins, not neighbours in one valley.
    spacing = max(2 * c / (n_grid - 1), c / 5)
    starts = pick_starts(pts, dE_grid, n_starts, spacing, torques=grid.torque)
    x0, v0 = refine_starts(craft, w0, place, xs[starts], 2 * c / (n_grid - 1), t_end)
    if v0.min() < dE_grid[ig]:  # the refined grid point becomes the one to beat
        k = int(np.argmin(v0))
        xs, dE_grid, ig = np.concatenate([xs, x0[k:k + 1]]), np.append(dE_grid, v0[k]), len(xs)

    data = loss_data(dE_grid[ig])
    run = projected_adam(thruster_loss, x0, project_placement, None, data,
                         options=options, progress=progress, label="x", unit="(deg)")
    fin = final_evaluation(place, run.x, data, options, len(x0))
    fin_fast = fin.fast & np.isfinite(fin.dE_max_final)
    dE_fin = np.where(fin_fast, fin.dE_max_final, np.inf)
    j = int(np.argmin(dE_fin))
    if dE_fin[j] <= dE_grid[ig]:
        x_best, rec = run.x[j], fin.take(j)
    else:  # the refinement never beat the grid: keep the grid point (with its margin)
        x_best = xs[ig]
        rec = final_evaluation(place, xs[ig:ig + 1], data, options, len(x0)).take(0)
    return ThrusterResult(
        **answer_fields(thruster, place, x_best, x0, run),
        torque=tuple(float(v) for v in rec.torque),
        dE_max_final=float(rec.dE_max_final),
        t_sep=float(rec.t_sep),
        motion=MOTION_NAMES[int(rec.code)],
        fast_margin=float(rec.fast_margin),
        finals_dE=[float(v) if f else math.nan for v, f in zip(fin.dE_max_final, fin_fast,
                                                                 strict=True)],
        grid_best_dE=float(dE_grid[ig]),
        evaluation=rec,
    )
