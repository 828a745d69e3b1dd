"""Thruster direction search (design/thruster.py) against numpy geometry and a brute-force
scan with the project's own metrics.

The symmetric configuration: a thruster at r = (0, 0, L), F L = 16 N m, nominal direction
(-1, -1, 0)/sqrt(2), so T(0) = L F (z x d) = 16 (cos, sin)(-45 deg) N m. The in-plane tilt
a (along z x n) turns T by +a, an out-of-plane tilt b only shrinks |T| (z x z = 0): the
2-D problem contains the 1-D residual problem on the line b = 0, whose optimum at 16 N m
is alpha = -50.80 deg, dE_max(inf) = 1.1251 N m. A scan (coarse grid, then lines) shows
the 2-D optimum on b = 0 (|T| < 16 N m off the line raises dE_max(inf)).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flatspin_jax as fs
from flatspin_jax.design.thruster import cone_landscape, thruster_search
from flatspin_jax.physics.torque import Thruster
from flatspin_jax.recovery.classify import FAST_RECOVERY

L, F = 0.8, 20.0  # F L = 16 N m
NOMINAL = (-1.0, -1.0, 0.0)
BATCH = 29  # one compiled scan function for every batch below


@pytest.fixture(scope="module")
def w0():
    return fs.flat_spin(spin_rpm=5.0)


@pytest.fixture(scope="module")
def thruster():
    return Thruster((0.0, 0.0, L), F, NOMINAL, cone_half_angle_deg=30.0, isp=220.0)


@pytest.fixture(scope="module")
def result(paper_craft, w0, thruster):
    # the defaults' grid (31 x 31 on the Taylor engine) and step sizes, one start
    return thruster_search(paper_craft, w0, thruster, n_starts=1, max_steps=80, tol_deg=1e-2)


def _numpy_torque(thruster, tilt_deg):
    d = np.asarray(thruster.direction(jnp.deg2rad(jnp.asarray(tilt_deg, float))))
    return np.cross(np.asarray(thruster.position), F * d), d


@pytest.fixture(scope="module")
def scan(paper_craft, w0, thruster):
    """dE_max(inf) [N m] (inf unless fast) at tilts (k, 2) [deg]: numpy torques, the
    project's recovery_metrics, one compiled batch of BATCH lanes."""
    f = jax.jit(jax.vmap(lambda T: (lambda m: (m.dE_max_final, fs.motion_code(m)))(
        fs.recovery_metrics(paper_craft, w0, T))))

    def run(tilts):
        tilts = np.asarray(tilts, float)
        assert len(tilts) <= BATCH
        T = np.array([_numpy_torque(thruster, t)[0] for t in tilts])
        T = np.concatenate([T, np.repeat(T[:1], BATCH - len(T), axis=0)])
        dE, code = (np.asarray(v)[: len(tilts)] for v in f(jnp.asarray(T)))
        return np.where(code == FAST_RECOVERY, dE, np.inf)

    return run


def test_torque_is_numpy_cross_product_and_tilt_is_the_angle(thruster):
    n = np.asarray(NOMINAL) / np.linalg.norm(NOMINAL)
    for tilt in [(0.0, 0.0), (-5.8, 0.0), (12.0, -7.0), (0.0, 29.0), (-21.0, 21.0)]:
        T_np, d = _numpy_torque(thruster, tilt)
        np.testing.assert_allclose(np.asarray(thruster.torque(jnp.deg2rad(jnp.asarray(tilt)))),
                                   T_np, rtol=0, atol=1e-12)
        assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-14)
        # atan2(|d x n|, d . n): acos(d . n) near 0 turns one ulp of d . n into 1e-6 deg
        angle = math.degrees(math.atan2(np.linalg.norm(np.cross(d, n)), d @ n))
        assert angle == pytest.approx(math.hypot(*tilt), abs=1e-9)
    # The symmetric geometry: an in-plane tilt a turns T by +a, out of plane scales |T|.
    T, _ = _numpy_torque(thruster, (-5.8, 0.0))
    assert math.degrees(math.atan2(T[1], T[0])) == pytest.approx(-50.8, abs=1e-9)
    assert np.linalg.norm(T) == pytest.approx(16.0, rel=1e-12)
    T, _ = _numpy_torque(thruster, (0.0, 20.0))
    assert np.linalg.norm(T) == pytest.approx(16.0 * math.cos(math.radians(20.0)), rel=1e-12)
    assert math.degrees(math.atan2(T[1], T[0])) == pytest.approx(-45.0, abs=1e-9)


def test_search_matches_brute_force_scan(result, scan, thruster):
    # Coarse grid over the 30 deg cone (10 deg spacing), then lines through the best point:
    # along a (0.5 deg), along b (0.1 deg), along a again (0.1 deg).
    g = np.linspace(-30, 30, 7)
    coarse = np.array([(a, b) for a in g for b in g if math.hypot(a, b) <= 30 + 1e-9])
    dE = scan(coarse)
    best = coarse[int(np.argmin(dE))]
    line_a = np.stack([best[0] + np.arange(-7, 7.01, 0.5), np.full(29, best[1])], 1)
    dE_a = scan(line_a)
    best = line_a[int(np.argmin(dE_a))]
    line_b = np.stack([np.full(29, best[0]), best[1] + np.arange(-1.4, 1.401, 0.1)], 1)
    dE_b = scan(line_b)
    best = line_b[int(np.argmin(dE_b))]
    line_a2 = np.stack([best[0] + np.arange(-1.4, 1.401, 0.1), np.full(29, best[1])], 1)
    dE_a2 = scan(line_a2)
    i = int(np.argmin(dE_a2))
    assert 0 < i < 28 and 0 < int(np.argmin(dE_b)) < 28  # interior minima of the lines
    best, dE_best = line_a2[i], dE_a2[i]
    # The 2-D optimum lies on b = 0 and is the 1-D residual optimum.
    assert abs(best[1]) < 0.05
    assert -45.0 + best[0] == pytest.approx(-50.8, abs=0.25)
    assert dE_best == pytest.approx(1.1251, rel=0.01)

    assert result.motion == "fast_recovery" and result.fast_margin > 0
    assert abs(result.tilt_deg[0] - best[0]) <= 0.25
    assert abs(result.tilt_deg[1] - best[1]) <= 0.25
    assert result.dE_max_final == pytest.approx(dE_best, rel=0.01)
    assert result.dE_max_final <= dE_best * (1 + 5e-3)
    assert result.dE_max_final <= result.grid_best_dE
    alpha = math.degrees(math.atan2(result.torque[1], result.torque[0]))
    assert alpha == pytest.approx(-50.8, abs=0.25)
    # The reported torque is r x F d of the reported direction and position.
    np.testing.assert_allclose(result.torque, np.cross(result.position,
                                                       F * np.asarray(result.direction)),
                               atol=1e-10)
    assert result.uv_m is None and len(result.finals_deg) == 1


def test_bad_inputs_raise(paper_craft, w0, thruster):
    with pytest.raises(ValueError, match="n_grid"):
        thruster_search(paper_craft, w0, thruster, n_grid=1)
    with pytest.raises(ValueError, match="n_starts"):
        thruster_search(paper_craft, w0, thruster, n_starts=0)
    with pytest.raises(ValueError, match="t_end"):
        thruster_search(paper_craft, w0, thruster, t_end=-5.0)
    with pytest.raises(ValueError, match="Thruster"):
        thruster_search(paper_craft, w0, (0.0, 0.0, 0.8))
    with pytest.raises(ValueError, match="omega0"):
        thruster_search(paper_craft, [0.0, 0.5], thruster)
    with pytest.raises(ValueError, match="Face"):
        thruster_search(paper_craft, w0, thruster, face="+z")
    with pytest.raises(ValueError, match="tol_deg"):
        thruster_search(paper_craft, w0, thruster, tol_deg=0.0)
    with pytest.raises(ValueError, match="n"):
        cone_landscape(paper_craft, w0, thruster, n=1)
    with pytest.raises(ValueError, match="force"):
        Thruster((0.0, 0.0, L), -1.0, NOMINAL)
    # A weak thruster (|T| = 0.8 N m) recovers fast nowhere: a clear error, not a result.
    weak = Thruster((0.0, 0.0, L), 1.0, NOMINAL, cone_half_angle_deg=30.0)
    with pytest.raises(ValueError, match="no fast recovery"):
        thruster_search(paper_craft, w0, weak, n_grid=7)


@pytest.mark.slow
def test_face_search_stays_on_the_face_and_beats_the_centre(paper_craft, w0, thruster):
    # The position on a face is searched with the tilt: the answer must lie on the face
    # rectangle, make T = r x F d (numpy), recover fast and be no worse than the face
    # centre with the best tilt there (the centre r = (0, 0, 0.8) m is the thruster of
    # the symmetric test, whose optimum is alpha = -50.80 deg, 1.1251 N m).
    face = fs.Face("+z", 0.8, (0.15, 0.15))
    r = thruster_search(paper_craft, w0, thruster, face=face, n_grid=7, n_starts=2,
                        max_steps=60, tol_deg=1e-2)
    pos = np.asarray(r.position)
    assert pos[2] == pytest.approx(0.8) and np.all(np.abs(pos[:2]) <= 0.15 + 1e-12)
    d = np.asarray(r.direction)
    np.testing.assert_allclose(r.torque, np.cross(pos, F * d), atol=1e-9)
    assert r.motion == "fast_recovery"
    assert r.dE_max_final <= 1.1251 * (1 + 2e-3)


def test_the_answers_evaluation_is_the_reference_solve(result, paper_craft, w0):
    # The answer's events and margin come from the loss's own solve (thruster.py,
    # final_evaluation): against scipy DOP853 with its own event location at rtol 1e-12
    # (tests/reference.py), the diffrax solve at rtol 1e-10 gives event times within ~1e-8
    # s (recovery/simulate.py SolverOptions); 1e-6 s leaves room for the event location's
    # own tolerance. The class and the margin's sign agree with the reference's class.
    from reference import reference_events

    ev = result.evaluation
    ref = reference_events((200.0, 300.0, 400.0), np.asarray(w0), np.asarray(result.torque))
    for k in ("t_first_min_w1", "t_sep", "t_w3_zero", "t_w2_zero"):
        assert float(getattr(ev.metrics, k)) == pytest.approx(getattr(ref, k), abs=1e-6), k
    assert math.isnan(float(ev.metrics.t_second_min_w1))  # one w1 minimum: fast
    assert math.isnan(ref.t_second_min_w1) or ref.t_second_min_w1 > ref.t_sep
    assert int(ev.code) == FAST_RECOVERY and bool(ev.fast) and float(ev.fast_margin) > 0


def test_mirror_tilts_are_one_problem_solved_once(thruster):
    from flatspin_jax.design.thruster import (
        pick_starts,
        placement_torques,
        search_grid,
        solve_distinct,
        symmetric_axis,
    )

    for w, n in [(30.0, 11), (30.0, 31), (1.0, 10), (6.0, 11)]:
        g = symmetric_axis(w, n)
        assert np.array_equal(g, -g[::-1]) and g[0] == -w and g[-1] == w
        np.testing.assert_allclose(g, np.linspace(-w, w, n), rtol=0, atol=1e-12 * w)
    # r || z: r x d ignores d_z, so a tilt (a, b) and its mirror (a, -b) give the same
    # torque bit for bit (numpy's geometry above: the same in-plane part of d)
    place, c, pts, xs = search_grid(thruster, None, 11)
    T = placement_torques(place, xs)
    mirror = placement_torques(place, xs * np.array([1.0, -1.0]))
    assert np.array_equal(T, mirror)
    # ... so each is solved once, with the numbers of solving every row
    seen = []

    def solve(rows):
        seen.append(len(rows))
        return {"norm": np.linalg.norm(rows, axis=1), "rows": rows}

    out = solve_distinct(solve, T)
    assert seen == [int(np.sum(pts[:, 1] >= 0))]  # the half-disk b >= 0
    np.testing.assert_array_equal(out["rows"], T)
    np.testing.assert_array_equal(out["norm"], np.linalg.norm(T, axis=1))
    # and never two starts of the same problem: the mirror of a pick is skipped
    values = np.hypot(pts[:, 0] + 6.0, np.abs(pts[:, 1]) - 12.0)  # minima at (-6, +-12)
    picks = pick_starts(pts, values, 4, 2 * c / 10, torques=T)
    assert len({tuple(T[i]) for i in picks}) == 4
    both = pick_starts(pts, values, 2, 2 * c / 10)
    assert {tuple(pts[i]) for i in both} == {(-6.0, 12.0), (-6.0, -12.0)}
