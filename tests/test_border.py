"""The fast/slow border, point by point: events inside solver steps, one class rule, one
margin sign, both engines, any batch.

Paper craft (A, B, C = 200, 300, 400 kg m^2, 000 eq. 23), 5 rpm flat spin about +z,
torque T = |T| (cos a, sin a, 0) with a < 0 (001 Fig. 2, fourth quadrant), t_end = 200 s.
A coarse scan (0.5 deg, both engines and the scipy reference agreeing) puts the fast/slow
border at -a ~ 52.6 deg (13.5 N m), 63.8 deg (16 N m, between 001 Table 2's 60 deg fast
and 65 deg slow rows) and 82.8 deg (32.4 N m); here each is scanned at 0.01 deg over
+-0.3 deg, plus 80-82.4 deg at 32.4 N m every 0.1 deg (``EXTRA``). The reference
(tests/reference.py ``reference_class``) is scipy DOP853 at rtol 1e-12 with its own event
location (dense output sampled 32 times per step, sign changes and sampled extrema
root-found), sharing no code with the library.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import PAPER_INERTIA, flat_spin_state, reference_class

import flatspin_jax as fs
from flatspin_jax.batch.taylor import classify_batch
from flatspin_jax.recovery.classify import FAST_RECOVERY, is_fast, motion_code
from flatspin_jax.recovery.crossings import dip_screen, first_root, hermite_extremum
from flatspin_jax.recovery.margins import recovery_margins

W0 = flat_spin_state()
#: (|T| [N m], window centre -a [deg]) from the coarse scan (module docstring).
BORDERS = ((13.5, 52.645), (16.0, 63.785), (32.4, 82.835))
STEP_DEG = 0.01
HALF = 30  # points either side: +-0.3 deg
#: Below the 32.4 N m border w1' is already negative before t_sep while the second w1
#: minimum still comes after it (fast): where the least w1' alone disagreed with the class
#: (80.7 to 82.8 deg). Scanned coarsely (0.1 deg) for the margin sign and the reference.
EXTRA = (32.4, np.round(np.arange(80.0, 82.5, 0.1), 6))
#: Points this close to a class change of the reference are not compared with it: the
#: change lies somewhere between two grid points, so both neighbours may go either way.
NEAR_DEG = 0.01


def _torques(mag, alphas_deg):
    a = -np.radians(alphas_deg)
    return np.stack([mag * np.cos(a), mag * np.sin(a), np.zeros_like(a)], axis=1)


@pytest.fixture(scope="module")
def scan():
    mags, alphas, group = [], [], []
    for g, (mag, centre) in enumerate(BORDERS):
        al = np.round(centre + STEP_DEG * np.arange(-HALF, HALF + 1), 6)
        mags.append(np.full(al.shape, mag))
        alphas.append(al)
        group.append(np.full(al.shape, g))
    mags.append(np.full(EXTRA[1].shape, EXTRA[0]))
    alphas.append(EXTRA[1])
    group.append(np.full(EXTRA[1].shape, len(BORDERS)))
    mags, alphas, group = (np.concatenate(x) for x in (mags, alphas, group))
    T = np.concatenate([_torques(m, np.array([a])) for m, a in zip(mags, alphas, strict=True)])
    ref = [reference_class(PAPER_INERTIA, W0, t) for t in T]
    ref_code = np.array([r[0] for r in ref])
    ref_tsep = np.array([r[1] for r in ref])
    # Points farther than NEAR_DEG from every class change of the reference.
    far = np.ones(T.shape[0], bool)
    for g in range(len(BORDERS)):
        sel = np.nonzero(group == g)[0]
        for i in np.nonzero(np.diff(ref_code[sel]))[0]:
            mid = 0.5 * (alphas[sel[i]] + alphas[sel[i + 1]])
            far[sel] &= np.abs(alphas[sel] - mid) > NEAR_DEG
    return dict(T=T, mags=mags, alphas=alphas, group=group, ref_code=ref_code,
                ref_tsep=ref_tsep, far=far)


def _one(T):
    r = recovery_margins(fs.Spacecraft(*PAPER_INERTIA), jnp.asarray(W0), T)
    return motion_code(r.metrics), r.fast_margin, r.metrics.t_sep, is_fast(r.metrics)


_batched = jax.jit(jax.vmap(_one))
_single = jax.jit(_one)


@pytest.fixture(scope="module")
def diffrax_scan(scan):
    code, margin, t_sep, fast = (np.asarray(x) for x in _batched(jnp.asarray(scan["T"])))
    return dict(code=code, margin=margin, t_sep=t_sep, fast=fast)


@pytest.fixture(scope="module")
def taylor_scan(scan):
    return classify_batch(fs.Spacecraft(*PAPER_INERTIA), W0, scan["T"])


def test_windows_straddle_one_border(scan):
    """Each window holds exactly one fast -> slow change of the reference."""
    for g in range(len(BORDERS)):
        codes = scan["ref_code"][scan["group"] == g]
        changes = np.nonzero(np.diff(codes))[0]
        assert changes.size == 1, (BORDERS[g], codes)
        assert codes[0] == FAST_RECOVERY and codes[-1] == fs.SLOW_RECOVERY
    assert np.all(scan["ref_code"][scan["group"] == len(BORDERS)] == FAST_RECOVERY)


def test_margin_sign_is_the_class(diffrax_scan):
    """(a) fast <=> fast_margin > 0 at every point, and is_fast is motion_code == fast."""
    fast = diffrax_scan["code"] == FAST_RECOVERY
    np.testing.assert_array_equal(fast, diffrax_scan["margin"] > 0)
    np.testing.assert_array_equal(fast, diffrax_scan["fast"])


def test_margin_continuous_across_border(scan, diffrax_scan):
    """The margin goes through zero at the border: its jump between the two grid points
    around the class change is no larger than its steps elsewhere in the window (a
    continuous margin changes by O(0.01 deg x slope) per point)."""
    for g in range(len(BORDERS)):
        sel = scan["group"] == g
        m = diffrax_scan["margin"][sel]
        dm = np.abs(np.diff(m))
        i = np.nonzero(np.diff(diffrax_scan["code"][sel]))[0][0]
        assert dm[i] <= 3.0 * np.median(dm), (BORDERS[g], dm[i], np.median(dm))


def test_diffrax_matches_reference(scan, diffrax_scan):
    """(b) the class of recovery_metrics/motion_code (and the margin sign) is the
    reference's at every point farther than NEAR_DEG from a reference class change;
    t_sep to 1e-6 s (the solve's event times agree with DOP853 to ~1e-8 s,
    recovery/simulate.py SolverOptions)."""
    far = scan["far"]
    assert far.sum() >= scan["T"].shape[0] - 2 * len(BORDERS)
    np.testing.assert_array_equal(diffrax_scan["code"][far], scan["ref_code"][far])
    np.testing.assert_allclose(diffrax_scan["t_sep"], scan["ref_tsep"], atol=1e-6, rtol=0)


def test_taylor_matches_reference_and_diffrax(scan, diffrax_scan, taylor_scan):
    """(d) the Taylor engine's class is the reference's and the diffrax path's away from
    the border; its t_sep (tol 1e-13) agrees with the reference to 1e-6 s."""
    far = scan["far"]
    np.testing.assert_array_equal(taylor_scan.motion[far], scan["ref_code"][far])
    np.testing.assert_array_equal(taylor_scan.motion[far], diffrax_scan["code"][far])
    np.testing.assert_allclose(taylor_scan.t_sep, scan["ref_tsep"], atol=1e-6, rtol=0)


def _near_border_indices(scan):
    idx = []
    for g in range(len(BORDERS)):
        sel = np.nonzero(scan["group"] == g)[0]
        i = np.nonzero(np.diff(scan["ref_code"][sel]))[0][0]
        idx += [sel[i - 1], sel[i], sel[i + 1], sel[i + 2]]
    return np.array(idx)


def test_class_independent_of_batch_diffrax(scan, diffrax_scan):
    """(c) the class (and margin) of a torque does not depend on its batch: alone, and in a
    shuffled batch of the same size (other neighbours in every lane)."""
    idx = _near_border_indices(scan)
    for i in idx:
        code, margin, _, _ = _single(jnp.asarray(scan["T"][i]))
        assert int(code) == diffrax_scan["code"][i]
        assert np.sign(float(margin)) == np.sign(diffrax_scan["margin"][i])
    perm = np.random.default_rng(0).permutation(scan["T"].shape[0])
    code, margin, _, _ = (np.asarray(x) for x in _batched(jnp.asarray(scan["T"][perm])))
    np.testing.assert_array_equal(code, diffrax_scan["code"][perm])
    np.testing.assert_array_equal(np.sign(margin), np.sign(diffrax_scan["margin"][perm]))


def test_class_independent_of_batch_taylor(scan, taylor_scan):
    """(c) the same for classify_batch: alone, in a shuffled batch and on fewer lanes."""
    craft = fs.Spacecraft(*PAPER_INERTIA)
    idx = _near_border_indices(scan)
    alone = [int(classify_batch(craft, W0, scan["T"][i:i + 1]).motion[0]) for i in idx]
    np.testing.assert_array_equal(alone, taylor_scan.motion[idx])
    perm = np.random.default_rng(1).permutation(scan["T"].shape[0])
    shuffled = classify_batch(craft, W0, scan["T"][perm], lanes=16, schedule=None)
    np.testing.assert_array_equal(shuffled.motion, taylor_scan.motion[perm])


def test_at_most_one_extremum_per_step(paper_craft):
    """The assumption of recovery/crossings.py: each Dopri8 step holds at most one
    extremum of w1' and of dE_sep (counted from 64 dense-output samples per step), at the
    largest magnitude scanned."""
    T = _torques(32.4, np.array([82.835]))[0]
    traj = fs.simulate(paper_craft, jnp.asarray(W0), jnp.asarray(T), t_end=200.0)
    n = int(traj.n_steps)
    ts = np.asarray(traj.ts)[: n + 1]
    frac = np.linspace(0.0, 1.0, 65)
    tt = (ts[:-1, None] + frac * np.diff(ts)[:, None]).ravel()
    ys = np.asarray(jax.vmap(traj.evaluate)(jnp.asarray(tt)))
    w1d = np.asarray(jax.vmap(lambda y: fs.euler_rates(traj.inertia, traj.torque, y)[0])(
        jnp.asarray(ys)))
    sep = np.asarray(jax.vmap(lambda y: fs.delta_E_sep(paper_craft, y))(jnp.asarray(ys)))
    for g in (w1d, sep):
        dg = np.diff(g.reshape(n, 65), axis=1)
        turns = np.sum(np.diff(np.sign(dg), axis=1) != 0, axis=1)
        assert turns.max() <= 1


def test_in_step_definition():
    """crossings.py on known functions: the Hermite extremum of a cubic is exact; a dip
    g(t) = (t - 0.5)^2 - 0.01 on [0, 1] (both ends positive) passes the screen and holds
    an up root in the second piece; an extremum above half the end values does not pass."""
    g = lambda t: (t - 0.3) ** 3 - 0.5 * (t - 0.3) ** 2 + 0.2  # noqa: E731
    dg = lambda t: 3 * (t - 0.3) ** 2 - (t - 0.3)  # noqa: E731
    # extremum of g on [0.4, 1]: g'(t) = 0 at t = 0.3 + 1/3
    tau, ge = hermite_extremum(0.6, g(0.4), g(1.0), dg(0.4), dg(1.0))
    np.testing.assert_allclose(0.4 + float(tau), 0.3 + 1 / 3, rtol=1e-12)
    np.testing.assert_allclose(float(ge), g(0.3 + 1 / 3), rtol=1e-12)
    p = lambda t: (t - 0.5) ** 2 - 0.01  # noqa: E731
    dp = lambda t: 2 * (t - 0.5)  # noqa: E731
    assert bool(dip_screen(1.0, p(0.0), p(1.0), dp(0.0), dp(1.0)))
    found, in_first = first_root(p(0.0), p(0.5), p(1.0), True, "up")
    assert bool(found) and not bool(in_first)
    found, in_first = first_root(p(0.0), p(0.5), p(1.0), True, "down")
    assert bool(found) and bool(in_first)
    q = lambda t: (t - 0.5) ** 2 + 0.3  # noqa: E731  (0.3 > half the end values 0.55)
    assert not bool(dip_screen(1.0, q(0.0), q(1.0), dp(0.0), dp(1.0)))


#: Cells of the 128 x 128 zone-map grid (T1 = linspace(1, 40), T2 = linspace(-40, 40),
#: bench_zones.py) whose second w1 minimum comes from a dip of w1' below zero inside one
#: Taylor step: a step-end sign test alone calls them fast (measured with the dip
#: refinement switched off in batch/taylor.py); the reference says slow.
_GRID = (np.linspace(1.0, 40.0, 128), np.linspace(-40.0, 40.0, 128))
IN_STEP_CELLS = (2471, 2990, 4021)


def test_in_step_dips_decide_the_class():
    T = np.array([[_GRID[0][i // 128], _GRID[1][i % 128], 0.0] for i in IN_STEP_CELLS])
    ref = [reference_class(PAPER_INERTIA, W0, t) for t in T]
    assert [r[0] for r in ref] == [fs.SLOW_RECOVERY] * len(T)
    taylor = classify_batch(fs.Spacecraft(*PAPER_INERTIA), W0, T)
    np.testing.assert_array_equal(taylor.motion, fs.SLOW_RECOVERY)
    # t_second_min_w1 sits next to a fold (where the minimum is born), so it is far more
    # sensitive to the solution than t_sep: 1e-6 s still resolves it against t_sep.
    np.testing.assert_allclose(taylor.t_second_min_w1, [r[2] for r in ref], atol=1e-6)
    for t in T:  # the single-torque function of the batch test: no new compile
        code, margin, _, _ = _single(jnp.asarray(t))
        assert int(code) == fs.SLOW_RECOVERY and float(margin) < 0
