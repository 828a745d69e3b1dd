"""Pareto front of the equatorial torque (|T| against dE_max(inf) and t_sep), checked
against brute-force direction scans computed here with the project's own metrics
(recovery_metrics + motion_code, fast recoveries only)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flatspin_jax as fs
from flatspin_jax.design.pareto import non_dominated, pareto_front
from flatspin_jax.recovery.classify import FAST_RECOVERY

W0 = fs.flat_spin(spin_rpm=5.0)
MAGS = (13.5, 16.0, 24.0)
CHUNK = 64


@pytest.fixture(scope="module")
def result(paper_craft):
    return pareto_front(paper_craft, W0, magnitudes=MAGS, n_alpha=31)


@pytest.fixture(scope="module")
def scan(paper_craft):
    """(magnitude, alpha [deg]) -> (dE_max(inf) [N m], t_sep [s]), inf where not fast."""

    @jax.jit
    def batch(m, a):
        r = jax.vmap(lambda m, a: fs.recovery_metrics(
            paper_craft, W0, fs.polar_torque(m, jnp.deg2rad(a))))(m, a)
        fast = fs.motion_code(r) == FAST_RECOVERY
        return jnp.where(fast, r.dE_max_final, jnp.inf), jnp.where(fast, r.t_sep, jnp.inf)

    def run(mags, alphas):
        m, a = np.broadcast_arrays(np.asarray(mags, float), np.asarray(alphas, float))
        m, a = m.ravel(), a.ravel()
        pad = -len(m) % CHUNK  # one compiled batch size
        m, a = np.concatenate([m, np.full(pad, m[0])]), np.concatenate([a, np.full(pad, a[0])])
        out = [batch(jnp.asarray(m[s:s + CHUNK]), jnp.asarray(a[s:s + CHUNK]))
               for s in range(0, len(m), CHUNK)]
        n = len(m) - pad
        return tuple(np.concatenate([np.asarray(o[j]) for o in out])[:n] for j in range(2))

    return run


@pytest.fixture(scope="module")
def brute(scan):
    """Per objective (0: dE_max(inf), 1: t_sep) and magnitude, the best fast (alpha [deg],
    value) of a 2-deg scan over the 4th quadrant refined on a 0.1-deg scan around it."""
    coarse = np.arange(-90.0, 0.0001, 2.0)
    cv = scan(np.repeat(MAGS, len(coarse)), np.tile(coarse, len(MAGS)))
    centres = [[coarse[int(np.argmin(cv[w].reshape(len(MAGS), -1)[k]))]
                for k in range(len(MAGS))] for w in (0, 1)]
    offs = np.arange(-2.0, 2.0001, 0.1)
    mags = np.repeat(np.tile(MAGS, 2), len(offs))
    alphas = (np.ravel(centres)[:, None] + offs[None, :]).ravel()
    fv = scan(mags, alphas)
    out = {}
    for w in (0, 1):
        for k, mag in enumerate(MAGS):
            row = slice((w * len(MAGS) + k) * len(offs), (w * len(MAGS) + k + 1) * len(offs))
            v, a = fv[w][row], alphas[row]
            i = int(np.argmin(v))
            assert np.isfinite(v[i]) and 0 < i < len(offs) - 1  # inside the fine window
            out[w, mag] = (a[i], v[i])
    return out


@pytest.mark.parametrize("which", [0, 1], ids=["dE_max", "t_sep"])
def test_optima_match_brute_force_scan(result, brute, which):
    alphas = result.alpha_dE_deg if which == 0 else result.alpha_t_deg
    values = result.dE_max_final if which == 0 else result.t_sep
    for k, mag in enumerate(MAGS):
        a_scan, v_scan = brute[which, mag]
        assert abs(alphas[k] - a_scan) <= 0.25, (mag, alphas[k], a_scan)
        assert values[k] == pytest.approx(v_scan, rel=0.01)
        # The fast intervals' ends are bisected to boundary_tol_deg and backed off by it,
        # so at a fast/slow boundary (13.5 N m) the search may stop up to 0.02 deg before
        # the last point the scan calls fast: hence 1 %, not "never worse".


def test_paper_point_at_16_nm(result):
    k = MAGS.index(16.0)
    # residual_search at 16 N m: -alpha = 50.80 deg, dE_max(inf) = 1.1251 N m.
    assert -result.alpha_dE_deg[k] == pytest.approx(50.8, abs=0.25)
    assert result.dE_max_final[k] == pytest.approx(1.125, rel=0.01)
    lo, hi = result.fast_intervals_deg[k][0]
    assert 62.0 <= -lo < 65.0  # the fast zone ends near -alpha = 62-63 deg (001 Table 2)


def test_fronts_are_non_dominated_and_fast(result, scan):
    for front, key in ((result.front, "dE_max_final"), (result.front_t_sep, "t_sep")):
        assert front
        pts = [(p["magnitude"], p[key]) for p in front]
        for i, (m_i, f_i) in enumerate(pts):
            for j, (m_j, f_j) in enumerate(pts):
                if i != j:
                    assert not (m_j <= m_i and f_j <= f_i and (m_j < m_i or f_j < f_i))
        # every feasible magnitude off the front is dominated by a front point
        for k in range(len(MAGS)):
            v = (result.dE_max_final if key == "dE_max_final" else result.t_sep)[k]
            if not any(p["magnitude"] == MAGS[k] for p in front):
                assert any(m <= MAGS[k] and f <= v for m, f in pts)
        for p in front:
            assert p["motion"] == "fast_recovery"
            T = fs.polar_torque(p["magnitude"], np.deg2rad(p["alpha_deg"]))
            np.testing.assert_allclose(p["torque"], np.asarray(T), rtol=1e-12, atol=1e-12)
        # every front point is a fast recovery (the scan is finite only where fast)
        dE, t_sep = scan([p["magnitude"] for p in front], [p["alpha_deg"] for p in front])
        assert np.all(np.isfinite(dE))
        np.testing.assert_allclose(dE if key == "dE_max_final" else t_sep,
                                   [p[key] for p in front], rtol=1e-6)
    json.dumps(result.to_json())  # plain types only


def test_non_dominated_property():
    rng = np.random.default_rng(3)
    c, f = rng.random(40), rng.random(40)
    f[5] = np.nan
    mask = non_dominated(c, f)
    assert not mask[5]
    for i in range(40):
        dominated = np.any((c <= c[i]) & (f <= f[i]) & ((c < c[i]) | (f < f[i])))
        assert mask[i] == (np.isfinite(f[i]) and not dominated)


def test_rejects_bad_input(paper_craft):
    with pytest.raises(ValueError, match="magnitudes"):
        pareto_front(paper_craft, W0, magnitudes=[-1.0])
    with pytest.raises(ValueError, match="alpha_range"):
        pareto_front(paper_craft, W0, magnitudes=[16.0], alpha_range_deg=(0.0, -90.0))
