"""Per-cell craft and initial state in the batch engine (cases varying any of
torque, inertia, spin and initial state): ``classify_batch`` and ``run_sweep`` with a
Spacecraft of batched leaves (A, B, C of shape (N,)) and ``omega0`` of shape (N, 3).

A batch mixing 3 inertias x 3 initial states (flat spin about +z, about -z, a 20 deg
nutated state, 000 Table 1 case A) x 4 torques equals, cell by cell, the separate
single-craft, single-state calls and agrees with the diffrax reference
(recovery_metrics + motion_code); run_sweep with per-cell inertia in 2 chunks equals the
one-shot result and resumes.
"""

from __future__ import annotations

import csv
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flatspin_jax.batch import sweep
from flatspin_jax.batch.sweep import run_sweep
from flatspin_jax.batch.taylor import classify_batch
from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.physics.states import nutation_case
from flatspin_jax.recovery.classify import motion_code
from flatspin_jax.recovery.events import recovery_metrics

W0 = 5.0 * 2.0 * math.pi / 60.0
CRAFTS = [(200.0, 300.0, 400.0), (150.0, 320.0, 400.0), (300.0, 350.0, 420.0)]
TORQUES = np.array([(5.0, 10.0, 0.0), (20.0, -15.0, 0.0), (35.0, 30.0, 2.0),
                    (10.0, -35.0, 0.0)])


def states(craft):
    return [np.array([0.0, 0.0, W0]), np.array([0.0, 0.0, -W0]),
            np.asarray(nutation_case(craft, 209.44, 20, "A"))]


def mixed_cells():
    """(inertia (N, 3), omega0 (N, 3), torques (N, 3), group ids) of the mixed batch."""
    rows = []
    for ci, abc in enumerate(CRAFTS):
        for si, w in enumerate(states(Spacecraft(*abc))):
            for T in TORQUES:
                rows.append((abc, w, T, (ci, si)))
    inertia, w0, T, grp = (np.array(x) for x in zip(*rows, strict=True))
    return inertia, w0, T, grp


@pytest.fixture(scope="module")
def mixed():
    inertia, w0, T, grp = mixed_cells()
    craft = Spacecraft(inertia[:, 0], inertia[:, 1], inertia[:, 2])
    return craft, inertia, w0, T, grp, classify_batch(craft, w0, T)


def assert_same(r, ref, sel=slice(None), rtol=1e-12):
    np.testing.assert_array_equal(r.motion[sel], ref.motion)
    for k in ("t_sep", "t_first_min_w1", "t_second_min_w1"):
        np.testing.assert_allclose(getattr(r, k)[sel], getattr(ref, k), rtol=rtol, atol=0,
                                   equal_nan=True)


def test_mixed_batch_equals_single_calls(mixed):
    _, inertia, w0, T, grp, r = mixed
    assert np.all(r.ok)
    assert set(np.unique(r.motion)) == {0, 1, 2}  # the mix covers every class
    for ci, abc in enumerate(CRAFTS):
        for si, w in enumerate(states(Spacecraft(*abc))):
            sel = np.nonzero((grp[:, 0] == ci) & (grp[:, 1] == si))[0]
            ref = classify_batch(Spacecraft(*abc), w, T[sel])
            assert_same(r, ref, sel)
            np.testing.assert_array_equal(r.n_steps[sel], ref.n_steps)


def test_mixed_batch_against_diffrax(mixed):
    craft, _, w0, T, _, r = mixed
    f = jax.jit(jax.vmap(lambda c, w, tq: recovery_metrics(c, w, tq, tail_samples=8)))
    mtr = f(craft, jnp.asarray(w0), jnp.asarray(T))
    code = np.asarray(jax.vmap(motion_code)(mtr))
    np.testing.assert_array_equal(r.motion, code)
    np.testing.assert_allclose(r.t_sep, np.asarray(mtr.t_sep), rtol=1e-6, equal_nan=True)


def test_broadcasting_and_schedule(mixed):
    craft, inertia, w0, T, _, r = mixed
    # Per-cell craft with one shared state; per-cell state with one shared craft.
    s = np.nonzero(np.all(w0 == w0[0], axis=1))[0]
    r1 = classify_batch(Spacecraft(inertia[s, 0], inertia[s, 1], inertia[s, 2]), w0[0], T[s])
    assert_same(r, r1, s)
    s = np.nonzero(np.all(inertia == inertia[0], axis=1))[0]
    r2 = classify_batch(Spacecraft(*CRAFTS[0]), w0[s], T[s])
    assert_same(r, r2, s)
    # One torque (1, 3) against per-cell states; the queue order never changes a result.
    r3 = classify_batch(Spacecraft(*CRAFTS[0]), w0[s], T[s[:1]])
    ref = classify_batch(Spacecraft(*CRAFTS[0]), w0[s], np.repeat(T[s[:1]], s.size, axis=0))
    assert_same(r3, ref)
    r4 = classify_batch(craft, w0, T, schedule=None, lanes=8)
    assert_same(r4, r)
    with pytest.raises(ValueError, match="broadcast"):
        classify_batch(craft, w0[:5], T)
    with pytest.raises(ValueError, match="omega0"):
        classify_batch(craft, w0[:, :2], T)


def sweep_inputs():
    T1, T2 = np.meshgrid(np.linspace(1.0, 40.0, 6), np.linspace(-40.0, 40.0, 6),
                         indexing="ij")
    T = np.stack([T1.ravel(), T2.ravel(), np.zeros(T1.size)], axis=1)
    inertia = np.array(CRAFTS)[np.arange(T.shape[0]) % 3]
    return Spacecraft(inertia[:, 0], inertia[:, 1], inertia[:, 2]), inertia, T


def test_sweep_per_cell_inertia_chunks_and_resume(tmp_path, monkeypatch):
    craft, inertia, T = sweep_inputs()
    w0 = np.array([0.0, 0.0, W0])
    one = run_sweep(craft, w0, T, chunk_size=T.shape[0])
    ref = classify_batch(craft, w0, T)
    assert_same(one, ref, rtol=0)
    calls = []

    def counting(*args, **kw):
        calls.append(np.asarray(args[2]).shape[0])
        return classify_batch(*args, **kw)

    monkeypatch.setattr(sweep, "classify_batch", counting)
    r = run_sweep(craft, w0, T, chunk_size=20, out_dir=tmp_path)  # 2 chunks of 18
    assert calls == [18, 18]
    assert_same(r, one, rtol=0)
    np.testing.assert_array_equal(r.n_steps, one.n_steps)
    with np.load(tmp_path / "chunk_00001.npz") as z:
        np.testing.assert_array_equal(z["inertia"], inertia[1::2])
        assert "omega0" not in z.files
    with open(tmp_path / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["T1", "T2", "T3", "motion", "t_sep", "t_first_min_w1",
                             "n_steps", "ok", "A", "B", "C"]
    np.testing.assert_array_equal([[float(x[k]) for k in "ABC"] for x in rows], inertia)
    s = json.loads((tmp_path / "settings.json").read_text())
    assert set(s["craft"]) == {"per_cell_ABC_sha256"} and s["omega0"] == list(w0)

    # Delete one chunk: only it is recomputed; a full folder recomputes nothing.
    (tmp_path / "chunk_00000.npz").unlink()
    calls.clear()
    r2 = run_sweep(craft, w0, T, chunk_size=20, out_dir=tmp_path)
    assert calls == [18] and r2.n_computed == 18
    assert_same(r2, one, rtol=0)
    calls.clear()
    r3 = run_sweep(craft, w0, T, chunk_size=20, out_dir=tmp_path)
    assert calls == [] and r3.n_computed == 0
    assert_same(r3, one, rtol=0)
    # Other per-cell inertias (same shape) are other settings: the hash catches them.
    other = inertia.copy()
    other[5] = (160.0, 320.0, 400.0)
    with pytest.raises(ValueError, match="craft"):
        run_sweep(Spacecraft(*other.T), w0, T, chunk_size=20, out_dir=tmp_path)


def test_sweep_per_cell_state(tmp_path):
    craft, inertia, T = sweep_inputs()
    c0 = Spacecraft(*CRAFTS[0])
    w0 = np.array(states(c0))[np.arange(T.shape[0]) % 3]
    r = run_sweep(c0, w0, T, chunk_size=20, out_dir=tmp_path)
    assert_same(r, classify_batch(c0, w0, T), rtol=0)
    with open(tmp_path / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[7:] == ["ok", "w10", "w20", "w30"]
    np.testing.assert_array_equal([[float(x[k]) for k in ("w10", "w20", "w30")]
                                   for x in rows], w0)
    s = json.loads((tmp_path / "settings.json").read_text())
    assert set(s["omega0"]) == {"per_cell_sha256"}
    w0b = w0.copy()
    w0b[3, 2] *= 1.001
    with pytest.raises(ValueError, match="omega0"):
        run_sweep(c0, w0b, T, chunk_size=20, out_dir=tmp_path)
    with pytest.raises(ValueError, match="per-cell"):
        run_sweep(c0, w0[:5], T, chunk_size=20)
    with pytest.raises(ValueError, match="per-cell"):
        run_sweep(craft, w0[0], T[:5], chunk_size=20)
