"""Design search: the residual optimum at |T| = 16 N m."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flatspin_jax as fs
from flatspin_jax.design import residual_search


@pytest.fixture(scope="module")
def result(paper_craft):
    return residual_search(paper_craft, fs.flat_spin(spin_rpm=5.0), 16.0)


def test_residual_optimum_matches_brute_force_scan(paper_craft, result):
    # Brute force with the project's own metrics: -alpha on a 0.05 deg grid near 001 Table
    # 2's best rows (50.5-51 deg), fast recoveries only.
    grid = np.arange(49.0, 53.0001, 0.05)
    w0 = fs.flat_spin(spin_rpm=5.0)
    scan = jax.jit(jax.vmap(lambda a: fs.recovery_metrics(
        paper_craft, w0, fs.polar_torque(16.0, -jnp.deg2rad(a)))))(jnp.asarray(grid))
    fast = np.asarray(fs.motion_code(scan)) == fs.FAST_RECOVERY
    dE = np.where(fast, np.asarray(scan.dE_max_final), np.inf)
    i = int(np.argmin(dE))
    assert 0 < i < len(grid) - 1  # an interior minimum of the scan
    assert result.motion == "fast_recovery"
    assert abs(-result.alpha_deg - grid[i]) <= 0.25
    assert result.dE_max_final == pytest.approx(dE[i], rel=0.01)
    assert result.dE_max_final <= dE[i] * (1 + 1e-3)
    # 001 Table 2's best printed row: -alpha ~ 50.5-51 deg, dE_max(inf) ~ 1.135 N m (ERRATA
    # E-001-T2-dE: the long-run value there is 1.13 and the minimum lies near 50.8 deg).
    assert 50.5 <= -result.alpha_deg <= 51.0
    assert result.dE_max_final == pytest.approx(1.135, rel=0.01)


def test_residual_search_starts_at_grid_minima_and_stays_fast(result):
    # Every lane starts at a local minimum of the grid inside a fast interval (refined on
    # the engine's local grids) and ends inside the same interval.
    assert 1 <= len(result.starts_deg) <= 3
    assert len(result.finals_deg) == len(result.starts_deg)
    lo, hi = result.fast_intervals_deg[0]
    assert all(lo <= a <= hi for a in result.starts_deg + result.finals_deg)
    # The fast zone at 16 N m ends near -alpha = 62-63 deg (001 Table 2: 65 deg is slow).
    assert 60.0 <= hi < 65.0
    # The best start is within a few hundredths of a degree of the optimum, so Adam
    # moves it little (the starts' refinement is to 0.02 deg, 2 grid levels of 2 deg).
    assert min(abs(a + result.alpha_deg) for a in result.starts_deg) < 0.05
    assert result.converged and result.steps < 20


def test_residual_search_rejects_bad_magnitude(paper_craft):
    with pytest.raises(ValueError, match="magnitude"):
        residual_search(paper_craft, fs.flat_spin(spin_rpm=5.0), -1.0)
    with pytest.raises(ValueError, match="magnitude"):
        residual_search(paper_craft, fs.flat_spin(spin_rpm=5.0), math.nan)


def test_forward_mode_gradient_of_the_searches_matches_central_differences(paper_craft):
    # The direction searches take their gradient through adam.forward_grad (forward mode
    # through the solve); check it against central differences of the plain (reverse-mode
    # options) metric.
    from flatspin_jax.design.adam import FORWARD, forward_grad

    w0 = fs.flat_spin(spin_rpm=5.0)

    def dE(x, opts):
        return fs.recovery_metrics(paper_craft, w0, fs.polar_torque(
            16.0, -jnp.deg2rad(x[0]), jnp.deg2rad(x[1])), options=opts).dE_max_final

    g = jax.jit(jax.grad(forward_grad(lambda x, _d: dE(x, FORWARD))))(
        jnp.array([48.0, 3.0]), None)
    f = jax.jit(lambda x: dE(x, fs.SolverOptions()))
    h = 1e-3  # deg
    fd = [(float(f(jnp.array([48.0, 3.0]) + h * e)) - float(f(jnp.array([48.0, 3.0]) - h * e)))
          / (2 * h) for e in np.eye(2)]
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-4)


def test_a_second_search_compiles_nothing(paper_craft, result):
    # The loss is a module-level function with its data as arguments, the lanes are padded
    # to max_starts and the engine's batches to a size bucket, so a second residual search
    # (another step size and budget: data, not static) neither traces the Adam step again
    # nor compiles anything: the fixture's search already compiled every program it needs.
    from jax import monitoring

    from flatspin_jax.design.adam import step_traces
    from flatspin_jax.design.residual import polar_loss

    traces = step_traces(polar_loss)
    assert traces >= 1
    compiles = []

    def listen(event, secs, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(kw.get("fun_name"))

    monitoring.register_event_duration_secs_listener(listen)
    try:
        again = residual_search(paper_craft, fs.flat_spin(spin_rpm=5.0), 16.0,
                                learning_rate=0.05, max_steps=2)
    finally:
        monitoring.unregister_event_duration_listener(listen)
    assert again.steps == 2
    assert step_traces(polar_loss) == traces
    assert compiles == []


def test_fast_intervals_on_the_engine_match_the_evaluator(paper_craft):
    # The intervals come from the Taylor engine's grid; the diffrax evaluator's classes on
    # the same 2-deg grid (its points lie far from the fast/slow border near 62.7 deg)
    # give the same intervals.
    from flatspin_jax.design import fast_intervals
    from flatspin_jax.design.residual import polar_torques
    from flatspin_jax.recovery.evaluate import evaluate

    w0 = fs.flat_spin(spin_rpm=5.0)
    grid = np.linspace(0.0, 90.0, 46)
    ev = evaluate(paper_craft, w0, polar_torques(16.0, -grid))
    engine = fast_intervals(paper_craft, w0, 16.0, n=46)
    assert engine == fast_intervals(paper_craft, w0, 16.0, n=46, evaluation=ev)
    assert len(engine) == 1 and 60.0 <= engine[0][1] < 65.0
