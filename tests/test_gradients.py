"""Gradients of the recovery metrics against central differences (reverse and forward mode),
vmap against the Python loop, and bad input (ValueError at construction, flags
inside jit).
"""

from __future__ import annotations

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.physics.states import flat_spin
from flatspin_jax.physics.torque import constant_torque
from flatspin_jax.recovery.events import recovery_metrics
from flatspin_jax.recovery.simulate import SolverOptions, simulate

OMEGA0 = flat_spin(spin_rpm=5.0)
DEFAULT = SolverOptions()
FORWARD = SolverOptions(adjoint=diffrax.ForwardMode())

#: p = (T1, T2, T3 [N m], A, B, C [kg m^2]); a T3 != 0 point exercises all six partials.
P0 = np.array([10.0, -10.0, 0.5, 200.0, 300.0, 400.0])
NAMES = ["T1", "T2", "T3", "A", "B", "C"]
OUTPUTS = ["t_sep", "dE_max_final"]


def _metrics_of_p(p, options=DEFAULT):
    return recovery_metrics(Spacecraft(p[3], p[4], p[5]), OMEGA0, p[:3], options=options)


def _outputs(p, options=DEFAULT):
    m = _metrics_of_p(p, options)
    return jnp.stack([m.t_sep, m.dE_max_final])


# One compiled function per transformation, built once (module level).
_jac_rev = jax.jit(jax.jacrev(_outputs))
_jac_fwd = jax.jit(jax.jacfwd(lambda p: _outputs(p, FORWARD)))
_batched = jax.jit(jax.vmap(_metrics_of_p))


def _outputs_concrete(p):
    # Spacecraft from Python floats and a float64 torque array: the same trace as every
    # other recovery_metrics call of the suite (default options), so no recompile.
    craft = Spacecraft(float(p[3]), float(p[4]), float(p[5]))
    m = recovery_metrics(craft, OMEGA0, jnp.asarray(p[:3], dtype=jnp.float64))
    return np.array([float(m.t_sep), float(m.dE_max_final)])


@pytest.fixture(scope="module")
def fd_jacobian():
    """Central differences, h = 1e-5 x scale (10 N m for torques, the inertia itself):
    adaptive-step noise ~ tol/h dominates below (h = 1e-6: 1.7e-4 error on d dE_max/dT3),
    truncation error h^2 above (h = 1e-3: 3e-3 on d dE_max/dC). Measured error here:
    <= 2e-5 relative."""
    J = np.zeros((2, 6))
    for j in range(6):
        h = 1e-5 * (10.0 if j < 3 else P0[j])
        e = np.zeros(6)
        e[j] = h
        J[:, j] = (_outputs_concrete(P0 + e) - _outputs_concrete(P0 - e)) / (2 * h)
    return J


def _check_jacobian(J, fd):
    assert np.all(np.isfinite(J))
    for i, out in enumerate(OUTPUTS):
        for j, name in enumerate(NAMES):
            assert J[i, j] == pytest.approx(fd[i, j], rel=1e-4), f"d {out} / d {name}"


def test_gradients_reverse_mode(fd_jacobian):
    _check_jacobian(np.asarray(_jac_rev(jnp.asarray(P0))), fd_jacobian)


def test_gradients_forward_mode(fd_jacobian):
    _check_jacobian(np.asarray(_jac_fwd(jnp.asarray(P0))), fd_jacobian)


@pytest.mark.slow  # its own reverse-mode compile (~14 s)
def test_grad_of_spacecraft_pytree():
    # jax.grad w.r.t. a Spacecraft returns a Spacecraft of partials, equal to the p-form.
    T = jnp.asarray(P0[:3])
    g = jax.grad(lambda c: recovery_metrics(c, OMEGA0, T).t_sep)(Spacecraft(200.0, 300.0, 400.0))
    J = np.asarray(_jac_rev(jnp.asarray(P0)))
    np.testing.assert_allclose([g.A, g.B, g.C], J[0, 3:], rtol=1e-9)


# -- vmap vs the Python loop ------------------------------------------------------------------



def _batch_P(n=64, seed=0):
    """Torques over recovery / no recovery / slow zones (T1 in [4, 24], T2 in [-16, 14],
    T3 in [-1, 1]) on the paper craft."""
    rng = np.random.default_rng(seed)
    P = np.tile(P0, (n, 1))
    P[:, 0] = rng.uniform(4.0, 24.0, n)
    P[:, 1] = rng.uniform(-16.0, 14.0, n)
    P[:, 2] = rng.uniform(-1.0, 1.0, n)
    return P


def _as_dict(m):
    return {k: np.asarray(v) for k, v in vars(m).items()}


def test_vmap_matches_loop():
    P = _batch_P()
    batched = _as_dict(_batched(jnp.asarray(P)))
    kinds = set()
    for i, p in enumerate(P):
        craft = Spacecraft(float(p[3]), float(p[4]), float(p[5]))
        one = _as_dict(recovery_metrics(craft, OMEGA0, jnp.asarray(p[:3], dtype=jnp.float64)))
        # Same inputs, but the vectorised code may round differently, and a rounding
        # change can flip one accept/reject decision of the step controller. Then the two
        # solutions still agree to the solve's global error, ~n_steps x rtol = 1e3 x 1e-10
        # of each quantity's scale: allow 1e-6 (and a step or two in the count).
        for k, v in one.items():
            if k == "n_steps":
                assert abs(int(batched[k][i]) - int(v)) <= 2, (i, k)
            elif v.dtype == bool or np.issubdtype(v.dtype, np.integer):
                assert batched[k][i] == v, (i, k)
            else:
                np.testing.assert_allclose(batched[k][i], v, rtol=1e-6, atol=1e-9,
                                           equal_nan=True, err_msg=f"lane {i} {k}")
        kinds.add(bool(one["recovered"]))
    assert kinds == {True, False}  # the batch really mixes recovery and none


def test_vmap_flags_bad_lanes():
    # Invalid inertias in some lanes: those lanes report ok = False, the others are
    # unchanged (no abort, no NaN poisoning). Same shape as above: no recompile.
    P = _batch_P()
    bad = {3: (300.0, 200.0, 400.0), 17: (100.0, 200.0, 400.0), 40: (math.nan, 300.0, 400.0),
           51: (-200.0, 300.0, 400.0)}
    Pb = P.copy()
    for i, abc in bad.items():
        Pb[i, 3:] = abc
    good = _as_dict(_batched(jnp.asarray(P)))
    mixed = _as_dict(_batched(jnp.asarray(Pb)))
    for i in range(len(P)):
        if i in bad:
            assert not mixed["ok"][i], i
        else:
            assert mixed["ok"][i] == good["ok"][i]
            for k in ("t_sep", "dE_max_final", "t_first_min_w1"):
                np.testing.assert_allclose(mixed[k][i], good[k][i], rtol=1e-10, equal_nan=True)


# -- bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "abc, needle",
    [
        ((300.0, 200.0, 400.0), "A=300"),  # unordered
        ((200.0, 400.0, 300.0), "C=300"),  # unordered
        ((100.0, 200.0, 400.0), "C=400"),  # C > A + B: not a rigid body
        ((math.nan, 300.0, 400.0), "nan"),
        ((200.0, 300.0, math.inf), "inf"),
        ((-100.0, 300.0, 400.0), "-100"),
        ((0.0, 300.0, 400.0), "positive"),
    ],
)
def test_spacecraft_rejects(abc, needle):
    with pytest.raises(ValueError, match=needle):
        Spacecraft(*abc)


def test_spacecraft_rejects_non_numbers():
    with pytest.raises(ValueError):
        Spacecraft("200", 300.0, 400.0)


@pytest.mark.parametrize("shape", [(1,), (4,), (3, 1)])
def test_constant_torque_rejects_wrong_length(shape):
    with pytest.raises(ValueError, match="torque"):
        constant_torque(np.ones(shape))


@pytest.mark.parametrize("n", [1, 4])
@pytest.mark.parametrize("fn", [simulate, recovery_metrics], ids=["simulate", "recovery_metrics"])
def test_entry_points_reject_wrong_torque_length(fn, n):
    # Regression: before ce04018 simulate ran a length-4 torque and recovery_metrics raised
    # TypeError from a broadcast.
    craft = Spacecraft(200.0, 300.0, 400.0)
    with pytest.raises(ValueError, match="torque"):
        fn(craft, OMEGA0, jnp.ones(n))


def test_two_component_torque_is_equatorial():
    # Regression: before ce04018 a 2-vector (T1, T2) ran as (T1, T2, T2) (the out-of-bounds
    # index torque[2] clamps to torque[1]).
    craft = Spacecraft(200.0, 300.0, 400.0)
    a = simulate(craft, OMEGA0, jnp.asarray([10.0, -10.0]))
    b = simulate(craft, OMEGA0, jnp.asarray([10.0, -10.0, 0.0]))
    np.testing.assert_allclose(a.evaluate(20.0), b.evaluate(20.0), rtol=1e-12)


def test_traced_invalid_inertias_are_flagged():
    # Inside jit no check can raise: is_valid() says False, and metrics.ok is False (the
    # batched, jitted lanes of test_vmap_flags_bad_lanes cover recovery_metrics).
    valid = jax.jit(jax.vmap(lambda abc: Spacecraft(abc[0], abc[1], abc[2]).is_valid()))
    abc = jnp.asarray([(300.0, 200.0, 400.0), (100.0, 200.0, 400.0), (math.nan, 300.0, 400.0),
                       (-200.0, 300.0, 400.0), (200.0, 300.0, math.inf), (200.0, 300.0, 400.0)])
    np.testing.assert_array_equal(np.asarray(valid(abc)), [False] * 5 + [True])
