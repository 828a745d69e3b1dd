"""Robust direction search over inertia uncertainty and nutation phase, checked against
scans computed here with the project's own metrics (recovery_metrics + motion_code) on
the same samples."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flatspin_jax as fs
from flatspin_jax.design.robust import robust_objective, robust_search, uncertainty_samples
from flatspin_jax.physics.body import h_squared, nutation_angle_z
from flatspin_jax.recovery.classify import FAST_RECOVERY

W0 = fs.flat_spin(spin_rpm=5.0)
MAG = 16.0
CHUNK = 64


@pytest.fixture(scope="module")
def samples(paper_craft):
    H0 = float(jnp.sqrt(h_squared(paper_craft, W0)))
    return uncertainty_samples(paper_craft, 4, spread=0.02, nutation_deg=0.5, seed=0, H0=H0)


@pytest.fixture(scope="module")
def results(paper_craft, samples):
    return {mode: robust_search(paper_craft, W0, MAG, samples=samples, mode=mode, n_alpha=31)
            for mode in ("expected", "worst")}


@pytest.fixture(scope="module")
def scan(paper_craft, samples):
    """alpha [deg] -> (dE (5, k) [N m], fast (5, k)): row 0 nominal, rows 1-4 the samples."""
    I = np.concatenate([np.asarray(paper_craft.inertia)[None], samples.inertia])
    w = np.concatenate([np.asarray(W0)[None], samples.omega0])

    @jax.jit
    def batch(i, w0, a):
        def one(i, w0, a):
            r = fs.recovery_metrics(fs.Spacecraft(i[0], i[1], i[2]), w0,
                                    fs.polar_torque(MAG, jnp.deg2rad(a)))
            return r.dE_max_final, fs.motion_code(r) == FAST_RECOVERY
        return jax.vmap(one)(i, w0, a)

    def run(alphas):
        alphas = np.asarray(alphas, float)
        k = len(alphas)
        ii = np.repeat(I, k, axis=0)
        ww = np.repeat(w, k, axis=0)
        aa = np.tile(alphas, len(I))
        pad = -len(aa) % CHUNK  # one compiled batch size
        ii = np.concatenate([ii, np.repeat(ii[:1], pad, 0)])
        ww = np.concatenate([ww, np.repeat(ww[:1], pad, 0)])
        aa = np.concatenate([aa, np.full(pad, aa[0])])
        out = [batch(*(jnp.asarray(v[s:s + CHUNK]) for v in (ii, ww, aa)))
               for s in range(0, len(aa), CHUNK)]
        dE, fast = (np.concatenate([np.asarray(o[j]) for o in out])[:len(I) * k]
                    .reshape(len(I), k) for j in range(2))
        return dE, fast

    return run


def _objective(dE, fast, mode):
    """Mode objective over the samples, inf unless fast nominally and in every sample."""
    v = np.mean(dE[1:], axis=0) if mode == "expected" else np.max(dE[1:], axis=0)
    return np.where(np.all(fast, axis=0), v, np.inf)


@pytest.fixture(scope="module")
def brute(scan):
    """Per mode, the best feasible (alpha [deg], value): 2-deg scan, then 0.1 deg around."""
    coarse = np.arange(-90.0, 0.0001, 2.0)
    dE, fast = scan(coarse)
    centres = {m: coarse[int(np.argmin(_objective(dE, fast, m)))] for m in ("expected", "worst")}
    offs = np.arange(-2.0, 2.0001, 0.1)
    fine = np.concatenate([centres["expected"] + offs, centres["worst"] + offs])
    dE, fast = scan(fine)
    out = {}
    for j, m in enumerate(("expected", "worst")):
        sl = slice(j * len(offs), (j + 1) * len(offs))
        v = _objective(dE[:, sl], fast[:, sl], m)
        i = int(np.argmin(v))
        assert np.isfinite(v[i]) and 0 < i < len(offs) - 1
        out[m] = (fine[sl][i], v[i])
    nominal = np.where(fast[0], dE[0], np.inf)
    out["nominal_at_scan"] = (fine, nominal)
    return out


def test_samples_respect_bounds_and_state(paper_craft, samples):
    nominal = np.asarray(paper_craft.inertia)
    assert samples.inertia.shape == (4, 3) and samples.omega0.shape == (4, 3)
    rel = samples.inertia / nominal - 1.0
    assert np.all(np.abs(rel) <= 0.02 + 1e-15)
    A, B, C = samples.inertia.T
    assert np.all((A < B) & (B < C) & (C <= A + B))
    assert np.all((samples.phase >= 0) & (samples.phase < 2 * math.pi))
    for i in range(4):
        c = fs.Spacecraft(*samples.inertia[i])
        H = float(jnp.sqrt(h_squared(c, samples.omega0[i])))
        assert H == pytest.approx(samples.H0, rel=1e-12)
        # the instantaneous nutation never exceeds nu_MAX (000 Table 1)
        assert float(nutation_angle_z(c, samples.omega0[i])) <= math.radians(0.5) + 1e-9


def test_samples_reject_invalid_inertias():
    # near-degenerate crafts: +-10 % often breaks A < B (first) or C <= A + B (second)
    for craft in (fs.Spacecraft(200.0, 210.0, 400.0), fs.Spacecraft(200.0, 300.0, 490.0)):
        s = uncertainty_samples(craft, 32, spread=0.1, nutation_deg=0.0, seed=1)
        A, B, C = s.inertia.T
        assert np.all((A < B) & (B < C) & (C <= A + B))
        assert np.all(np.abs(s.inertia / np.asarray(craft.inertia) - 1) <= 0.1 + 1e-15)
        np.testing.assert_allclose(s.omega0[:, :2], 0.0, atol=1e-15)  # nu = 0: flat spins
    with pytest.raises(ValueError, match="spread"):
        uncertainty_samples(fs.Spacecraft(200.0, 300.0, 400.0), 4, spread=1.5)


@pytest.mark.parametrize("mode", ["expected", "worst"])
def test_robust_optimum_matches_scan(results, brute, mode):
    r = results[mode]
    a_scan, v_scan = brute[mode]
    assert r.mode == mode
    assert abs(r.robust.alpha_deg - a_scan) <= 0.25, (r.robust.alpha_deg, a_scan)
    value = r.robust.dE_expected if mode == "expected" else r.robust.dE_worst
    assert value == pytest.approx(v_scan, rel=0.01)
    assert value <= v_scan * (1 + 1e-3)
    assert r.robust.fast_fraction == 1.0 and r.robust.motion_nominal == "fast_recovery"


def test_nominal_optimum_and_cross_losses(results):
    tol = 1e-3  # N m: Adam's final scatter
    for mode, r in results.items():
        # the nominal optimum is residual_search's: -alpha = 50.80 deg, 1.1251 N m
        assert -r.nominal.alpha_deg == pytest.approx(50.8, abs=0.25)
        assert r.nominal.dE_nominal == pytest.approx(1.1251, rel=0.01)
        assert r.cross_loss["robust_design_nominal"] >= -tol
        own = "nominal_design_expected" if mode == "expected" else "nominal_design_worst"
        assert r.nominal.fast_fraction == 1.0  # so the nominal design is robust-feasible
        assert r.cross_loss[own] >= -tol
        # measured with these samples: the uncertainty moves the optimum by ~4 deg and
        # costs the nominal design a lot
        assert r.cross_loss[own] > 0.1
    curves = results["expected"].curves
    assert curves["samples_dE"].shape == (4, 31)


def test_zero_spread_robust_equals_nominal(paper_craft):
    r = robust_search(paper_craft, W0, MAG, mode="worst", n_samples=1, spread=0.0,
                      nutation_deg=0.0, n_alpha=31)
    assert r.robust.alpha_deg == pytest.approx(r.nominal.alpha_deg, abs=1e-3)
    assert r.robust.dE_worst == pytest.approx(r.nominal.dE_nominal, rel=1e-6)
    for v in r.cross_loss.values():
        assert abs(v) < 1e-4


def test_objective_is_general_and_validates(paper_craft, samples):
    # a thruster-like parameterisation: x = (T1, T2) [N m]
    x = jnp.asarray([10.12, -12.39])
    v = robust_objective(samples, lambda x: jnp.concatenate([x, jnp.zeros(1)]), x,
                         mode="worst")
    assert v.dE.shape == (4,)
    assert float(v.objective) == pytest.approx(float(jnp.max(v.dE)))
    with pytest.raises(ValueError, match="mode"):
        robust_objective(samples, lambda x: x, x, mode="median")
    with pytest.raises(ValueError, match="magnitude"):
        robust_search(paper_craft, W0, -1.0)
    with pytest.raises(ValueError, match="mode"):
        robust_search(paper_craft, W0, MAG, mode="mean")


def test_robust_thruster_over_monte_carlo_samples(paper_craft):
    """The design job's robust search over 32 Monte-Carlo samples (all four uncertainties):
    its answer's fraction and mean residual recomputed by the diffrax evaluator on the
    same per-sample torques, and no compass neighbour at the last step is better by the
    ranking's keys."""
    from flatspin_jax.design.monte_carlo import (
        MonteCarloSpec,
        monte_carlo_samples,
        robustness_keys,
        sample_torques,
    )
    from flatspin_jax.design.robust import judge, robust_thruster
    from flatspin_jax.recovery.evaluate import evaluate

    th = fs.Thruster((0.0, 0.0, 0.8), 20.0, (-1.0, -1.0, 0.0), cone_half_angle_deg=30.0)
    s = monte_carlo_samples(paper_craft, MonteCarloSpec(n=32, seed=5))
    res = robust_thruster(paper_craft, W0, th, s, (-5.8, 0.0), t_end=200.0)
    pt, cap = res["robust"], res["fraction_cap"]
    assert pt.fraction >= cap - 1e-12  # the best fraction of the cone, within 1 point
    d = np.asarray(th.direction(jnp.deg2rad(jnp.asarray(pt.x))))
    T = sample_torques(np.asarray(th.position), 20.0, d, s)
    ev = evaluate(s.inertia, s.omega0, T, t_end=200.0)
    fast = np.asarray(ev.code) == FAST_RECOVERY
    assert pt.fraction == pytest.approx(fast.mean(), abs=1e-12)
    # dE_max(inf) engine vs diffrax: 2e-8 relative on the same horizon (tests/test_grid.py)
    assert pt.objective == pytest.approx(float(np.mean(np.asarray(ev.metrics.dE_max_final)[fast])),
                                         rel=1e-6)
    # The ranking: never worse than the recommended tilt under the same samples.
    rec = res["recommended"]
    k_rec = robustness_keys(rec.fraction, rec.objective, cap)
    k_pt = robustness_keys(pt.fraction, pt.objective, cap)
    assert (k_pt[0], k_pt[1]) <= (k_rec[0], k_rec[1])
    # Local optimum: the 8 compass neighbours at the last step (0.5 deg) are no better.
    nb = pt.x + 0.5 * np.array([[1, 0], [0, 1], [-1, 0], [0, -1],
                                [1, 1], [1, -1], [-1, 1], [-1, -1]], float)
    nb = nb[np.hypot(nb[:, 0], nb[:, 1]) <= 30.0]
    dn = np.asarray(jax.vmap(lambda x: th.direction(jnp.deg2rad(x)))(jnp.asarray(nb)))
    w = np.full((1, 32), 1 / 32)
    frac, obj, _ = judge((s.inertia, s.omega0, 200.0),
                         sample_torques(np.asarray(th.position), 20.0, dn, s), w, w > 0,
                         np.array([False]), among_fast=True)
    kf, ko = robustness_keys(frac[0], obj[0], cap)
    assert np.all((kf > k_pt[0] - 1e-9) & ((kf > k_pt[0] + 1e-9) | (ko >= k_pt[1] - 1e-12)))
    # The inertia/phase samples of robust_search are not enough: a clear error.
    with pytest.raises(ValueError, match="Monte-Carlo samples"):
        robust_thruster(paper_craft, W0, th, uncertainty_samples(paper_craft, 2), (-5.8, 0.0))


def test_compass_judges_every_point_once(monkeypatch):
    # robust_compass on a smooth bowl, its engine judgement replaced by the bowl itself:
    # it reaches the bowl's minimum to its last step, and judges no point twice (after an
    # axis move five of the eight neighbours were judged in the round before), the
    # padding of small batches aside.
    from flatspin_jax.design import robust
    from flatspin_jax.design.robust import robust_compass

    judged = []

    class Ev:
        def __init__(self, n):
            self.dE_max_final = np.zeros((1, n))
            self.fast = np.ones((1, n), bool)
            self.code = np.full((1, n), FAST_RECOVERY)

    def fake_judge(conditions, torques, weights, required, worst, *, among_fast=False,
                   classes_only=False, pad_to=None, program=None):
        T = np.asarray(torques)
        if not classes_only:  # the classes come first: every point reaches the cap here
            judged.append((T[:, :2].copy(), pad_to))
        obj = (T[:, 0] - 1.3) ** 2 + 2.0 * (T[:, 1] + 0.7) ** 2
        if classes_only:
            obj = np.full_like(obj, np.inf)
        return np.ones((len(weights), len(T))), np.tile(obj, (len(weights), 1)), Ev(len(T))

    monkeypatch.setattr(robust, "judge", fake_judge)
    (pt,) = robust_compass(None, lambda xs: np.c_[xs, np.zeros(len(xs))], lambda xs: xs,
                           [[0.0, 0.0]], np.ones((1, 1)), np.ones((1, 1), bool),
                           np.array([False]), step=2.0, min_step=0.05)
    assert abs(pt.x[0] - 1.3) <= 0.05 and abs(pt.x[1] + 0.7) <= 0.05
    assert pt.objective == pytest.approx((pt.x[0] - 1.3) ** 2 + 2 * (pt.x[1] + 0.7) ** 2)
    keys = [tuple(np.round(p, 9)) for batch, _ in judged for p in batch]
    assert len(keys) == len(set(keys))
    # run as batches of 3 (small rounds) or of whole rounds of 8 moves, without copies
    assert all(pad in (None, 3) or pad % 8 == 0 for _, pad in judged[1:])
    assert any(pad == 3 for _, pad in judged)


def test_lazy_judging_makes_the_choices_of_full_judging(paper_craft, monkeypatch):
    # The robust search classifies every candidate first and computes the residual only
    # where the capped fraction can match the best; judging every candidate in full
    # (classes_only ignored) must give the same answer, bit for bit: the classes come from
    # the same program and steps (batch.taylor.residual_batch).
    from flatspin_jax.design import robust
    from flatspin_jax.design.monte_carlo import MonteCarloSpec, monte_carlo_samples

    th = fs.Thruster((0.0, 0.0, 0.8), 20.0, (-1.0, -1.0, 0.0), cone_half_angle_deg=30.0)
    s = monte_carlo_samples(paper_craft, MonteCarloSpec(n=16, seed=7))
    lazy = robust.robust_thruster(paper_craft, W0, th, s, (-5.8, 0.0), t_end=200.0)
    real = robust.judge
    calls = {"classes": 0, "full": 0}

    def full_judge(*args, classes_only=False, **kw):
        calls["classes" if classes_only else "full"] += 1
        return real(*args, **kw)  # always the full judgement

    monkeypatch.setattr(robust, "judge", full_judge)
    full = robust.robust_thruster(paper_craft, W0, th, s, (-5.8, 0.0), t_end=200.0)
    assert calls["classes"] > 0
    for key in ("recommended", "robust"):
        a, b = lazy[key], full[key]
        np.testing.assert_array_equal(a.x, b.x)
        assert a.fraction == b.fraction and a.objective == b.objective
        np.testing.assert_array_equal(a.dE, b.dE)
        np.testing.assert_array_equal(a.code, b.code)
    assert lazy["best_fraction"] == full["best_fraction"]


def test_classes_only_gives_the_full_runs_classes(paper_craft):
    # grid_evaluation(classes_only=True) stops the lanes at their crossings: the same
    # classes, t_sep and second w1 minima as the full evaluation, bit for bit, with the
    # residual NaN; pad_to (the 2048 bucket's program and lanes instead of the 1024
    # bucket's, computing only the 144 real cases) changes no result.
    from flatspin_jax.batch.grid import grid_evaluation
    from flatspin_jax.design.monte_carlo import MonteCarloSpec, monte_carlo_samples

    s = monte_carlo_samples(paper_craft, MonteCarloSpec(n=24, seed=3))
    a = np.radians(np.linspace(-75.0, -25.0, 6))
    T = 16.0 * np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    args = (s.inertia[:, None, :], s.omega0[:, None, :], T[None])
    full = grid_evaluation(*args, t_end=200.0)
    cls = grid_evaluation(*args, t_end=200.0, classes_only=True)
    padded = grid_evaluation(*args, t_end=200.0, pad_to=2000)
    assert len(set(full.code.ravel().tolist())) >= 2  # fast and slow both present
    np.testing.assert_array_equal(cls.code, full.code)
    np.testing.assert_array_equal(cls.t_sep, full.t_sep)
    np.testing.assert_array_equal(cls.t_second_min_w1, full.t_second_min_w1)
    assert np.isnan(cls.dE_max_final).all() and not cls.converged.any()
    assert (cls.n_steps <= full.n_steps).all() and cls.n_steps.sum() < full.n_steps.sum() / 3
    # and so does running on another batch's program (tail_program: the robust search on
    # the Monte-Carlo's), its bucket and lanes (64 here, against 128 of the default)
    from flatspin_jax.batch.taylor import tail_program

    cases, lanes = tail_program(2000)
    shared = grid_evaluation(*args, t_end=200.0, pad_to=cases, lanes=lanes)
    for f in ("code", "t_sep", "dE_max_final", "t_w3_zero", "n_steps"):
        np.testing.assert_array_equal(getattr(padded, f), getattr(full, f))
        np.testing.assert_array_equal(getattr(shared, f), getattr(full, f))
    with pytest.raises(ValueError, match="pad_to"):
        grid_evaluation(*args, t_end=200.0, pad_to=10)
    with pytest.raises(ValueError, match="classes_only"):
        grid_evaluation(*args, t_end=200.0, classes_only=1)
