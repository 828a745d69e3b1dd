"""The batch engine (flatspin_jax.batch.sweep): chunking against one-shot classify_batch, output
files, resume after deletion / interruption, settings mismatch, float32 agreement,
sharding over 4 forced CPU devices (a subprocess), progress line, input validation.
Paper craft A, B, C = 200, 300, 400, 5 rpm flat spin about +z, t_end = 200 s, a 12 x 12
grid T1 in [1, 40], T2 in [-40, 40] N m, chunk_size 32 (144 cells: 5 chunks of 29, the last
padded)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import flatspin_jax.batch.sweep as sweep
from flatspin_jax.batch.sweep import SweepResult, run_sweep
from flatspin_jax.batch.taylor import classify_batch
from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.physics.states import flat_spin
from flatspin_jax.recovery.classify import MOTION_NAMES

CRAFT = Spacecraft(200.0, 300.0, 400.0)
W0 = np.asarray(flat_spin(spin_rpm=5.0))
CHUNK = 32
N_SIDE = 12
HERE = Path(__file__).resolve().parent


def grid(n=N_SIDE):
    T1, T2 = np.meshgrid(np.linspace(1.0, 40.0, n), np.linspace(-40.0, 40.0, n), indexing="ij")
    return np.stack([T1.ravel(), T2.ravel(), np.zeros(T1.size)], axis=1)


GRID = grid()
N_CHUNKS = -(-GRID.shape[0] // CHUNK)  # 5 strided chunks of 29 cells (the last 28 + 1 pad)
SIZE = -(-GRID.shape[0] // N_CHUNKS)


@pytest.fixture(scope="module")
def child(tmp_path_factory):
    """The 4-device run, started first so that it overlaps the in-process tests."""
    out = tmp_path_factory.mktemp("child") / "sharded.npz"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1")
    proc = subprocess.Popen([sys.executable, str(HERE / "sweep_child.py"), str(out),
                             str(N_SIDE), str(CHUNK)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    yield proc, out
    if proc.poll() is None:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="module")
def base(child):
    return run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK)


def assert_same(a, b, rtol=0.0):
    np.testing.assert_array_equal(a.motion, b.motion)
    for k in ("t_sep", "t_first_min_w1"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=rtol, atol=0)
    np.testing.assert_array_equal(a.n_steps, b.n_steps)
    np.testing.assert_array_equal(a.ok, b.ok)


def counting(monkeypatch, fail_after=None):
    calls = []

    def wrapped(*args, **kw):
        if fail_after is not None and len(calls) >= fail_after:
            raise KeyboardInterrupt("simulated interruption")
        calls.append(np.asarray(args[2]).shape[0])
        return classify_batch(*args, **kw)

    monkeypatch.setattr(sweep, "classify_batch", wrapped)
    return calls


def test_chunked_equals_one_shot(base):
    one = classify_batch(CRAFT, W0, GRID)
    assert isinstance(base, SweepResult)
    assert base.n_cells == GRID.shape[0] == base.n_computed
    assert base.settings["chunk_size"] == SIZE and base.settings["n_chunks"] == N_CHUNKS
    np.testing.assert_array_equal(base.motion, one.motion)
    for k in ("t_sep", "t_first_min_w1", "t_second_min_w1"):
        np.testing.assert_allclose(getattr(base, k), getattr(one, k), rtol=1e-12, atol=0)
    assert base.ok.all() and one.ok.all()
    counts = base.counts()
    assert set(counts) == set(MOTION_NAMES.values())
    assert sum(counts.values()) == GRID.shape[0]
    # All three classes are on this grid; nothing is unfinished.
    assert all(v > 0 for k, v in counts.items() if k != "unfinished")
    assert counts["unfinished"] == 0
    assert base.compile_s >= 0 and base.elapsed_s > 0


def test_out_dir_files_csv_and_resume(base, tmp_path, monkeypatch):
    calls = counting(monkeypatch)
    r = run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, out_dir=tmp_path,
                  settings={"grid": [N_SIDE, N_SIDE]})
    assert calls == [SIZE] * N_CHUNKS  # padded last chunk: the same shape every call
    assert_same(r, base)
    files = sorted(p.name for p in tmp_path.glob("chunk_*.npz"))
    assert files == [f"chunk_{i:05d}.npz" for i in range(N_CHUNKS)]
    with np.load(tmp_path / "chunk_00004.npz") as z:
        np.testing.assert_array_equal(z["cells"], np.arange(4, GRID.shape[0], N_CHUNKS))
        assert z["motion"].shape == (SIZE - 1,)
        np.testing.assert_array_equal(z["torque"], GRID[4::N_CHUNKS])
        np.testing.assert_array_equal(z["motion"], base.motion[4::N_CHUNKS])
        assert {"t_sep", "t_first_min_w1", "n_steps", "ok"} <= set(z.files)
    with open(tmp_path / "results.csv") as f:
        assert f.readline().strip() == "T1,T2,T3,motion,t_sep,t_first_min_w1,n_steps,ok"
    with open(tmp_path / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == GRID.shape[0]
    np.testing.assert_array_equal([[float(r_[k]) for k in ("T1", "T2", "T3")] for r_ in rows],
                                  GRID)
    assert [r_["motion"] for r_ in rows] == [MOTION_NAMES[int(c)] for c in base.motion]
    np.testing.assert_array_equal([float(r_["t_sep"]) for r_ in rows], base.t_sep)
    np.testing.assert_array_equal([int(r_["n_steps"]) for r_ in rows], base.n_steps)
    assert [int(r_["ok"]) for r_ in rows] == [1] * GRID.shape[0]
    s = json.loads((tmp_path / "settings.json").read_text())
    assert s["craft"] == {"A": 200.0, "B": 300.0, "C": 400.0}
    assert s["N"] == GRID.shape[0] and s["chunk_size"] == SIZE and s["dtype"] == "float64"
    assert s["tol"] == 1e-13 and s["t_end"] == 200.0 and s["grid"] == [N_SIDE, N_SIDE]
    assert len(s["torques_sha256"]) == 64
    for k in ("flatspin_jax_version", "jax_version", "compile_s", "elapsed_s", "omega0"):
        assert k in s
    assert s["counts"] == base.counts() and s["n_unfinished"] == 0
    assert not (tmp_path / "sweep.lock").exists()  # released at the end

    # Delete one chunk: only that chunk is recomputed, the other files are untouched.
    mtimes = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("chunk_*.npz")}
    (tmp_path / "chunk_00002.npz").unlink()
    calls.clear()
    r2 = run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, out_dir=tmp_path,
                   settings={"grid": [N_SIDE, N_SIDE]})
    assert calls == [SIZE] and r2.n_computed == SIZE
    for name, t in mtimes.items():
        if name != "chunk_00002.npz":
            assert (tmp_path / name).stat().st_mtime_ns == t
    assert_same(r2, base)
    # Everything finished: nothing is recomputed.
    calls.clear()
    r3 = run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, out_dir=tmp_path,
                   settings={"grid": [N_SIDE, N_SIDE]})
    assert calls == [] and r3.n_computed == 0
    assert_same(r3, base)

    # Other settings in the same folder: ValueError naming what differs, nothing computed.
    with pytest.raises(ValueError, match="t_end"):
        run_sweep(CRAFT, W0, GRID, t_end=150.0, chunk_size=CHUNK, out_dir=tmp_path,
                  settings={"grid": [N_SIDE, N_SIDE]})
    with pytest.raises(ValueError, match="torques_sha256"):
        run_sweep(CRAFT, W0, GRID * 1.01, chunk_size=CHUNK, out_dir=tmp_path,
                  settings={"grid": [N_SIDE, N_SIDE]})
    with pytest.raises(ValueError, match="grid"):
        run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, out_dir=tmp_path)
    (tmp_path / "settings.json").unlink()  # chunk files alone also carry the settings
    with pytest.raises(ValueError, match="craft"):
        run_sweep(Spacecraft(200.0, 300.0, 410.0), W0, GRID, chunk_size=CHUNK,
                  out_dir=tmp_path, settings={"grid": [N_SIDE, N_SIDE]})
    assert calls == []


def test_interrupted_sweep_resumes(base, tmp_path, monkeypatch):
    counting(monkeypatch, fail_after=2)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, out_dir=tmp_path)
    assert sorted(p.name for p in tmp_path.glob("chunk_*")) == ["chunk_00000.npz",
                                                                "chunk_00001.npz"]
    assert not (tmp_path / "results.csv").exists()
    calls = counting(monkeypatch)
    r = run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, out_dir=tmp_path)
    assert len(calls) == N_CHUNKS - 2 and r.n_computed == GRID.shape[0] - 2 * SIZE
    assert_same(r, base)
    assert (tmp_path / "results.csv").exists()
    # resume=False starts again.
    calls.clear()
    run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, out_dir=tmp_path, resume=False)
    assert len(calls) == N_CHUNKS


def test_without_minima_times_the_same_classes_and_crossings(base, tmp_path):
    # The zone map's setting: the w1 minima are not located. The classes and t_sep must be
    # those of the full sweep, bit for bit (the rule reads a second minimum's step, or its
    # located time where it shares the crossing's step, either way); the minima are NaN.
    r = run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, out_dir=tmp_path, minima_times=False)
    np.testing.assert_array_equal(r.motion, base.motion)
    np.testing.assert_array_equal(r.t_sep, base.t_sep)
    np.testing.assert_array_equal(r.n_steps, base.n_steps)
    assert np.isnan(r.t_first_min_w1).all() and np.isnan(r.t_second_min_w1).all()
    assert np.isfinite(base.t_first_min_w1).any()
    # Part of the resume check: this folder does not serve a sweep that wants the minima.
    with pytest.raises(ValueError, match="minima_times"):
        run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, out_dir=tmp_path)
    again = run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, out_dir=tmp_path, minima_times=False)
    assert again.n_computed == 0
    np.testing.assert_array_equal(again.motion, base.motion)


def test_float32_agrees_with_float64(base):
    r = run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, dtype=jnp.float32)
    assert r.settings["dtype"] == "float32" and r.settings["tol"] == 1e-6
    agree = np.mean(r.motion == base.motion)
    same = r.motion == base.motion
    both = same & np.isfinite(base.t_sep)
    np.testing.assert_array_equal(np.isfinite(r.t_sep[same]), np.isfinite(base.t_sep[same]))
    rel = np.max(np.abs(r.t_sep[both] / base.t_sep[both] - 1.0))
    print(f"float32 vs float64: classes {100 * agree:.2f} %, t_sep max rel {rel:.2e}")
    assert agree >= 0.995
    assert rel < 1e-4


def test_sharded_over_4_forced_devices_matches_one(base, child):
    proc, out = child
    try:
        _, err = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 0, err[-3000:]
    with np.load(out) as z:
        assert int(z["n_devices"]) == 4 and str(z["platform"]) == "cpu"
        assert int(z["chunk_size"]) == 32  # 29 rounded up to a multiple of 4 devices
        np.testing.assert_array_equal(z["motion"], base.motion)
        np.testing.assert_allclose(z["t_sep"], base.t_sep, rtol=1e-12, atol=0)
        np.testing.assert_allclose(z["t_first_min_w1"], base.t_first_min_w1, rtol=1e-12,
                                   atol=0)
        assert z["ok"].all()


def test_progress_on_stderr_only_when_asked(base, capsys):
    run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, progress=True)
    cap = capsys.readouterr()
    assert cap.out == ""
    assert "\r" in cap.err and f"{GRID.shape[0]}/{GRID.shape[0]} cells" in cap.err
    assert "cells/s" in cap.err and "ETA" in cap.err
    assert cap.err.count("\r") >= N_CHUNKS
    run_sweep(CRAFT, W0, GRID, chunk_size=CHUNK, progress=False)
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err == ""


@pytest.mark.parametrize("kw, match", [
    (dict(torques=np.zeros((4, 2))), "shape"),
    (dict(torques=np.zeros((0, 3))), "empty"),
    (dict(torques=np.array([[1.0, np.nan, 0.0]])), "finite"),
    (dict(chunk_size=0), "chunk_size"),
    (dict(chunk_size=2.5), "chunk_size"),
    (dict(chunk_size=True), "chunk_size"),
    (dict(t_end=0.0), "t_end"),
    (dict(t_end=np.inf), "t_end"),
    (dict(omega0=np.zeros((4, 3))), "per-cell"),
    (dict(omega0=np.zeros(2)), "omega0"),
    (dict(tol=2.0), "tol"),
    (dict(dtype=jnp.int32), "dtype"),
    (dict(settings={"N": 3}), "reserved"),
    (dict(lanes=0), "lanes"),
    (dict(lanes=True), "lanes"),
    (dict(lanes=64.0), "lanes"),
    (dict(minima_times=None), "minima_times"),
    (dict(minima_times=0), "minima_times"),
])
def test_validation(kw, match):
    args = dict(torques=GRID[:4], omega0=W0)
    args.update(kw)
    torques, omega0 = args.pop("torques"), args.pop("omega0")
    with pytest.raises(ValueError, match=match):
        run_sweep(CRAFT, omega0, torques, **args)


# -- a killed run, damaged chunk files, two runs into one folder (subprocesses) ---------------

N16 = 16
GRID16 = grid(N16)
CHUNK16 = 16  # 16 strided chunks of 16 cells


def _start_child(tmp, out_dir, delay):
    """tests/sweep_child.py writing ``out_dir``, sleeping ``delay`` s before each chunk."""
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1")
    env.pop("XLA_FLAGS", None)
    return subprocess.Popen([sys.executable, str(HERE / "sweep_child.py"), str(tmp),
                             str(N16), str(CHUNK16), str(out_dir), str(delay)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(pred, proc, timeout=300.0):
    import time

    t0 = time.monotonic()
    while not pred():
        if proc.poll() is not None:
            raise AssertionError(f"child ended early: {proc.communicate()[1][-2000:]}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError("child too slow")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def base16():
    """The uninterrupted 16 x 16 sweep, in process (no folder)."""
    return run_sweep(CRAFT, W0, GRID16, chunk_size=CHUNK16)


def test_killed_sweep_with_damaged_chunks_resumes(base16, tmp_path, monkeypatch):
    out = tmp_path / "run"
    proc = _start_child(tmp_path / "child.npz", out, 0.3)
    try:
        _wait_for(lambda: len(list(out.glob("chunk_*.npz"))) >= 4, proc)
    finally:
        proc.kill()  # SIGKILL: no cleanup, the lock file stays behind with a dead pid
        proc.wait()
    lock = json.loads((out / "sweep.lock").read_text())
    assert lock["pid"] == proc.pid
    done = sorted(out.glob("chunk_*.npz"))
    assert 4 <= len(done) < N16 and not (out / "results.csv").exists()
    # Damage two finished chunks: one truncated (zipfile.BadZipFile on open), one with a
    # flipped bit in its data (the member's CRC-32 fails on read).
    raw = done[0].read_bytes()
    done[0].write_bytes(raw[: len(raw) // 2])
    raw = bytearray(done[1].read_bytes())
    raw[len(raw) // 3] ^= 0x10
    done[1].write_bytes(bytes(raw))
    calls = counting(monkeypatch)
    r = run_sweep(CRAFT, W0, GRID16, chunk_size=CHUNK16, out_dir=out)  # takes the stale lock
    assert r.n_computed == GRID16.shape[0] - (len(done) - 2) * CHUNK16
    assert len(calls) == N16 - len(done) + 2
    assert_same(r, base16)
    assert not (out / "sweep.lock").exists()
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r_["motion"] for r_ in rows] == [MOTION_NAMES[int(c)] for c in base16.motion]


def test_second_run_into_a_folder_refuses(base16, tmp_path):
    out = tmp_path / "run"
    first = _start_child(tmp_path / "first.npz", out, 0.3)
    try:
        _wait_for(lambda: (out / "sweep.lock").exists()
                  and bool((out / "sweep.lock").read_text()), first)
        with pytest.raises(RuntimeError, match=rf"{out}.*pid {first.pid}"):
            run_sweep(CRAFT, W0, GRID16, chunk_size=CHUNK16, out_dir=out)
        with pytest.raises(RuntimeError, match=rf"pid {first.pid}"):  # nor may it clear it
            run_sweep(CRAFT, W0, GRID16, chunk_size=CHUNK16, out_dir=out, resume=False)
        _, err = first.communicate(timeout=600)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, err[-2000:]
    # The first run's results are complete and equal to the uninterrupted run.
    with np.load(tmp_path / "first.npz") as z:
        np.testing.assert_array_equal(z["motion"], base16.motion)
        np.testing.assert_array_equal(z["t_sep"], base16.t_sep)
    assert len(list(out.glob("chunk_*.npz"))) == N16
    with open(out / "results.csv") as f:
        assert len(list(csv.DictReader(f))) == GRID16.shape[0]
    assert not (out / "sweep.lock").exists()
    r = run_sweep(CRAFT, W0, GRID16, chunk_size=CHUNK16, out_dir=out)  # now free: all loaded
    assert r.n_computed == 0
    assert_same(r, base16)
