"""The batch engine: chunked, resumable, optionally sharded sweeps of
:func:`flatspin_jax.batch.taylor.classify_batch` over many constant body-fixed torques.

:func:`run_sweep` classifies the recovery of a craft from an initial state under each
torque ``torques[i]`` [N m] (for example the cells of a (T1, T2) zone map, 001 Fig. 2);
the craft and the state are shared by all cells or given per cell (below)
and returns a :class:`SweepResult` with, per cell, the motion class, ``t_sep``,
``t_first_min_w1``, ``t_second_min_w1`` [s], the Taylor steps and an ``ok`` flag (the
rules of :mod:`flatspin_jax.batch.taylor` / :mod:`flatspin_jax.recovery.classify`).

**Chunks.** The cells run at most ``chunk_size`` at a time, so memory is bounded for any
N. Chunk ``i`` of ``n_chunks = ceil(N / chunk_size)`` holds the strided cells
``i, i + n_chunks, i + 2 n_chunks, ...``, so every chunk samples the whole torque
range: the chunks then take similar times (an honest ETA) and have similar numbers of
events to locate, so ``classify_batch``'s event-location kernel, compiled per
power-of-two-ish record bucket, is rarely recompiled (a 64^2 map in 4 contiguous chunks
compiled it 4 times, strided once). Chunks hold ``ceil(N / n_chunks)`` cells (the
recorded ``chunk_size``); shorter ones are padded with copies of their last torque and
the padding dropped, so one compiled lane loop serves every chunk.

**Output folder and resume.** With ``out_dir``, each chunk is written as soon as it
finishes to ``chunk_{i:05d}.npz`` (arrays ``motion, t_sep, t_first_min_w1,
t_second_min_w1, n_steps, ok, torque`` of the chunk's real cells, ``cells`` their indices
in the input, plus the settings and
their sha256 ``settings_hash``), atomically (temp file + rename), and at the end
``results.csv`` (header ``T1,T2,T3,motion,t_sep,t_first_min_w1,n_steps,ok``, motion by
name, ``nan`` where an event did not occur, ``ok`` 1 or 0) and ``settings.json`` (with the
per-class ``counts``, ``unfinished`` among them, and ``n_unfinished``). A cell that the
batch engine cut off at its step budget is ``unfinished`` (motion code -1, ``ok`` 0)
everywhere: in the result, the chunk files, the CSV and the counts; it is never a class.
A rerun with the same
``out_dir`` and settings (``resume=True``) loads the chunk files already there and
computes only the missing ones; an interrupted sweep therefore resumes where it
stopped. The settings that must match are the craft (A, B, C, or the sha256 of the
per-cell inertias), ``omega0`` (or the sha256 of the per-cell states), ``t_end``,
``tol``, ``dtype``, the number of chunks, N, the sha256 of the torques, the step budget
``max_steps`` and the caller's ``settings`` dict; any difference raises ``ValueError``
naming each differing key with both values. A chunk file that cannot be read (truncated,
bit-flipped: the zip CRC or structure fails, or its arrays are missing or of the wrong
shape) is recomputed.
``resume=False`` deletes this module's files in ``out_dir`` and starts again.

**One run per folder.** A run holds ``out_dir/sweep.lock`` (created with
``O_CREAT | O_EXCL``, holding its host, pid and settings hash) from before it reads or
clears the folder until it returns or raises. A second run into the same folder raises
``RuntimeError`` naming the folder and the holder's pid and touches nothing; a lock left by
a dead process on this host (killed, crashed) is taken over. A lock from another host
cannot be checked and is never taken over (delete it by hand if that run is gone). In a
multi-process run, process 0 holds the lock for all.

**Precision.** float64 by default (needs ``jax.config.update("jax_enable_x64", True)``;
without it a ValueError asks for it or for ``dtype=jnp.float32``). ``dtype=jnp.float32``
(Taylor tol 1e-6) agrees with float64 on the paper-craft zone map (T1 in [1, 40], T2 in
[-40, 40] N m, 5 rpm about +z, 200 s): 100 % of the classes and ``t_sep`` within 1.2e-6
relative on the 12 x 12 grid (tests/test_sweep.py, which asserts >= 99.5 % and 1e-4);
the Taylor engine's benchmark reported 100 % and 3.6e-5 on the 128^2 map.

**Devices.** With more than one local device (``len(jax.local_devices()) > 1``) every
chunk is sharded over all of them: ``classify_batch(devices=...)`` puts the cell axis on
a 1-D ``jax.sharding.Mesh`` (``NamedSharding(mesh, PartitionSpec("d"))``) and runs one
lock-step loop per device under ``jax.shard_map``; ``chunk_size`` is rounded up to a
multiple of the device count. Results are identical to one device (tested with 4 forced
CPU devices). On a CPU host the default single device is the fast choice: XLA's thread
pool already runs the step on every core; forced host devices only help testing.

**Several processes (hosts).** Start the same script once per process, each calling
``jax.distributed.initialize(coordinator_address="HOST0:PORT", num_processes=P,
process_id=p)`` before any other JAX call (HOST0 the host of process 0, any free port;
SLURM, Open MPI and TPU pods fill in the arguments themselves), with the same inputs.
Chunk ``i`` is computed by process ``i % P`` on its own local devices (sharded as
above), so the hot loop needs no cross-process traffic. At the end the processes merge
their results in one all-reduce (a maximum over a mesh of one device per process; on CPU
XLA's gloo collectives, the default ``jax_cpu_collectives_implementation`` of jax 0.10, so
no flag is needed): each process sends the bytes of the cells of the chunks it owns
(the lowest process that holds a chunk) and zeros elsewhere, so the merge is bit for bit
and every process returns the full :class:`SweepResult` (``n_computed`` its own cells;
``settings["n_computed_by_process"]``); the merge needs two buffers of 37 B per cell on
each process, whatever P. Before any of them touches ``out_dir`` the
processes agree (a small all-gather) that they run the same sweep (the settings hash: a
difference raises ValueError on every process) and that process 0 holds the folder's
lock; a failure on one process (the lock held by another sweep, a settings mismatch
with the folder, an unwritable file) raises on all of them, naming it, instead of
leaving the others waiting at a collective. That exchange is also the barrier between
``resume=False`` clearing the folder and anyone writing into it. If a process dies while
computing, JAX's distributed service aborts the others once it has missed its heartbeats
(``jax.distributed.initialize(heartbeat_timeout_seconds=...)``, 100 s by default; seen
here with 5 s); the chunk files already written stay, and a rerun resumes from them.
With ``out_dir``: each process writes the chunk files it computes; process 0 holds
``sweep.lock`` and writes ``results.csv`` and ``settings.json`` (``n_processes`` = P),
and every process returns only once those are written. On a shared file system a rerun
resumes with any number of processes (one included: tests/test_distributed.py runs two
processes on one host and resumes their folder in one); with a folder per host, a rerun
with the same P finds each process's own chunks again and only process 0's folder has
the summary files.

**Per-cell parameters.** Any of torque, inertia, spin and initial state may vary from
cell to cell: ``craft`` may have batched leaves (A, B, C each a scalar or of shape (N,))
and ``omega0`` may be (N, 3) (a spin rate is a per-cell state, e.g. (0, 0, w3[i])); a
size-1 batch axis broadcasts. Per-cell arrays are chunked and padded exactly like the
torques (the padding repeats the chunk's last cell), written to the chunk files
(``inertia`` (n, 3) [kg m^2], ``omega0`` (n, 3) [rad/s]) and hashed into the resume
settings: ``craft`` is then ``{"per_cell_ABC_sha256": ...}`` (sha256 of the (N, 3)
float64 inertias) and ``omega0`` ``{"per_cell_sha256": ...}`` instead of the values.
``results.csv`` gets extra trailing columns ``A,B,C`` (when the craft is per cell) and
``w10,w20,w30`` (when the state is per cell), only then, so the shared-parameter file
is unchanged. A per-cell state must not be zero.
"""

from __future__ import annotations

import functools
import hashlib
import json
import operator
import os
import sys
import threading
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from .. import programs
from ..physics.body import Spacecraft
from ..physics.units import positive_quantity
from ..recovery.classify import MOTION_NAMES
from .taylor import DEFAULT_MAX_STEPS, batch_inputs, classify_batch

__all__ = ["SweepResult", "run_sweep", "compile_seconds"]

_CSV_HEADER = "T1,T2,T3,motion,t_sep,t_first_min_w1,n_steps,ok"
_LOCK = "sweep.lock"
_FIELDS = ("motion", "t_sep", "t_first_min_w1", "t_second_min_w1", "n_steps", "ok")
_HASHED = ("craft", "omega0", "t_end", "tol", "dtype", "n_chunks", "N", "torques_sha256",
           "max_steps", "minima_times")
# Recorded in settings.json, not part of the resume check (the chunk membership depends on
# n_chunks and N only, so a folder resumes on another device count with the same chunks).
_META = ("settings_hash", "flatspin_jax_version", "jax_version", "n_devices", "n_processes",
         "chunk_size", "compile_s", "elapsed_s", "n_computed", "n_computed_by_process",
         "counts", "n_unfinished")


class SweepResult(eqx.Module):
    """Per-cell results of :func:`run_sweep` (numpy arrays of shape (N,), input order).

    ``motion`` int32 codes of :data:`flatspin_jax.recovery.classify.MOTION_NAMES`; ``t_sep``,
    ``t_first_min_w1``, ``t_second_min_w1`` [s] float64, NaN when the event did not occur
    (module :mod:`flatspin_jax.batch.taylor`); ``n_steps`` Taylor steps; ``ok`` False if a cell
    hit the step budget (then ``motion`` is ``unfinished``, -1: no class). ``compile_s``
    [s] time spent tracing and compiling in this call, ``elapsed_s`` [s] its wall time
    (both 0-ish when everything was resumed from files);
    ``n_cells`` = N; ``n_computed`` cells computed in this call by this process (the rest
    were loaded, or computed by the other processes: module docstring); ``settings`` the
    dict written to ``settings.json``.
    """

    motion: np.ndarray
    t_sep: np.ndarray
    t_first_min_w1: np.ndarray
    t_second_min_w1: np.ndarray
    n_steps: np.ndarray
    ok: np.ndarray
    compile_s: float
    elapsed_s: float
    n_cells: int
    n_computed: int
    settings: dict

    def counts(self) -> dict[str, int]:
        """Cells per motion class name (every class present, zeros included), and the
        ``unfinished`` cells apart."""
        return {name: int(np.count_nonzero(self.motion == code))
                for code, name in MOTION_NAMES.items()}


# -- compile-time accounting ---------------------------------------------------------------

_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration",
                   "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")
_compile_by_thread: dict[int, float] = {}
_listening = [False]


def _on_event(event, duration, **_):
    if event in _COMPILE_EVENTS:  # JAX reports it in the thread that compiled
        key = threading.get_ident()
        _compile_by_thread[key] = _compile_by_thread.get(key, 0.0) + duration


def compile_seconds() -> float:
    """Seconds the calling thread has spent tracing, lowering and compiling (or loading
    compiled programs from the persistent cache) since the first call, over all jits,
    plus the seconds it waited for a program another thread was compiling for it
    (:func:`flatspin_jax.programs.waited_seconds`): the ``compile_s`` of the sweeps and
    maps (differences of two calls). Per thread, because a program prefetched in the
    background (:func:`flatspin_jax.programs.prefetch`) compiles while this thread
    computes: counted where it delays this thread, not where it overlaps its work."""
    if not _listening[0]:
        jax.monitoring.register_event_duration_secs_listener(_on_event)
        _listening[0] = True
    return _compile_by_thread.get(threading.get_ident(), 0.0) + programs.waited_seconds()


# -- validation and settings ---------------------------------------------------------------


def _check_inputs(craft, omega0, torques, t_end, chunk_size, tol, settings):
    if not isinstance(craft, Spacecraft):
        raise ValueError(f"craft must be a Spacecraft, got {type(craft).__name__}")
    T = np.asarray(torques, dtype=np.float64)
    if T.ndim != 2 or T.shape[1] != 3:
        raise ValueError(f"torques must have shape (N, 3), got {T.shape}")
    if T.shape[0] == 0:
        raise ValueError("torques is empty (N = 0)")
    if not np.all(np.isfinite(T)):
        bad = np.argwhere(~np.isfinite(T))[0]
        raise ValueError(f"torques must be finite, got {T[bad[0], bad[1]]} at {tuple(bad)}")
    for name in "ABC":
        v = np.asarray(getattr(craft, name))
        if v.ndim == 1 and v.shape[0] not in (1, T.shape[0]):
            raise ValueError(f"per-cell craft.{name} must have shape (N,) = ({T.shape[0]},) "
                             f"like the torques, got {v.shape}")
    w0 = np.asarray(omega0, dtype=np.float64)
    if w0.ndim == 2 and w0.shape[1] == 3 and w0.shape[0] not in (1, T.shape[0]):
        raise ValueError(f"per-cell omega0 must have shape (N, 3) = {T.shape} like the "
                         f"torques, got {w0.shape}")
    inertia, w0, _ = batch_inputs(craft, w0, T)
    if not np.all(np.isfinite(w0)):
        raise ValueError(f"omega0 must be finite, got {w0}")
    if w0.ndim == 2 and not np.all(np.any(w0 != 0, axis=1)):
        bad = int(np.nonzero(~np.any(w0 != 0, axis=1))[0][0])
        raise ValueError(f"per-cell omega0[{bad}] is zero: there is no spin to recover")
    if isinstance(chunk_size, bool):
        raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}")
    try:
        cs = operator.index(chunk_size)
    except TypeError:
        raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}") from None
    if cs <= 0:
        raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}")
    te = positive_quantity(t_end, "t_end", "s")
    if tol is not None and not (0 < float(tol) < 1):
        raise ValueError(f"need 0 < tol < 1, got {tol!r}")
    if settings is not None and not isinstance(settings, dict):
        raise ValueError(f"settings must be a dict or None, got {type(settings).__name__}")
    return T, inertia, w0, cs, te


def _resolve_dtype(dtype):
    x64 = bool(jax.config.jax_enable_x64)
    dt = jnp.dtype(jnp.float64 if dtype is None else dtype)
    if dt not in (jnp.dtype(jnp.float32), jnp.dtype(jnp.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {dt}")
    if dt == jnp.float64 and not x64:
        raise ValueError('float64 needs jax.config.update("jax_enable_x64", True) '
                         "(or pass dtype=jnp.float32)")
    return dt


def _jsonable(x):
    try:
        return json.loads(json.dumps(x, allow_nan=True))
    except (TypeError, ValueError) as e:
        raise ValueError(f"settings must be JSON-serializable: {e}") from None


def _settings_hash(core: dict) -> str:
    return hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()


def _diff(old: dict, new: dict) -> list[str]:
    keys = sorted(set(old) | set(new))
    return [f"{k}: {old.get(k, '<absent>')!r} in the folder vs {new.get(k, '<absent>')!r} now"
            for k in keys if old.get(k, "<absent>") != new.get(k, "<absent>")]


def _mismatch(where: str, old: dict, new: dict) -> ValueError:
    lines = _diff(old, new)
    return ValueError(f"out_dir holds a sweep with different settings ({where}): "
                      + "; ".join(lines) + " - use another out_dir or resume=False")


# -- files ---------------------------------------------------------------------------------


def _chunk_path(out_dir, i):
    return os.path.join(out_dir, f"chunk_{i:05d}.npz")


def _write_chunk(out_dir, i, arrays, core_json, digest):
    path = _chunk_path(out_dir, i)
    tmp = path + f".tmp{os.getpid()}"
    with open(tmp, "wb") as f:
        np.savez(f, **arrays, settings=np.asarray(core_json), settings_hash=np.asarray(digest),
                 index=np.asarray(i))
    os.replace(tmp, path)


_CHUNK_KEYS = _FIELDS + ("torque", "cells", "settings", "settings_hash", "index")


def _read_chunk(path):
    """The chunk's arrays, or None if the file is unreadable (then it is recomputed).

    Unreadable: any failure to open or decode it (a truncated or bit-flipped npz fails
    the zip structure or a member's CRC-32: ``zipfile.BadZipFile``, ``zlib.error``,
    ``ValueError`` ...) or a missing array; the caller checks the shapes."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception:  # noqa: BLE001 - whatever is wrong with the file, it is redone
        return None
    if not all(k in arrays for k in _CHUNK_KEYS):
        return None
    return arrays


def _lock_info(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


def _acquire_lock(out_dir, digest):
    """Create ``out_dir/sweep.lock`` or raise RuntimeError (module docstring)."""
    import socket

    path = os.path.join(out_dir, _LOCK)
    me = {"host": socket.gethostname(), "pid": os.getpid(), "settings_hash": digest}
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            fd = None
        if fd is None:
            info = _lock_info(path)
            if info is None:
                # Being written right now, or left empty by a crash: wait for its writer.
                time.sleep(0.2)
                info = _lock_info(path)
                if info is None and time.time() - _mtime(path) < 10.0:
                    raise RuntimeError(
                        f"out_dir {out_dir!r} is locked by another sweep ({path} is being "
                        "written); wait for it or use another out_dir")
            if info is not None:
                pid, host = int(info.get("pid", -1)), info.get("host")
                if host != me["host"] or _pid_alive(pid):
                    raise RuntimeError(
                        f"out_dir {out_dir!r} is in use by another sweep (pid {pid} on host "
                        f"{host!r}, lock file {path}); wait for it to finish or use another "
                        "out_dir (delete the lock file only if that process is gone)")
            # Stale: its process is dead. Move it aside under a name of our own and check
            # that what we moved is still that stale lock (a concurrent taker may have
            # replaced it by its own live one: then put that back and refuse).
            aside = f"{path}.stale{os.getpid()}"
            try:
                os.rename(path, aside)
            except FileNotFoundError:
                continue
            moved = _lock_info(aside)
            if moved is not None and info is not None and moved != info:
                os.rename(aside, path)
                raise RuntimeError(
                    f"out_dir {out_dir!r} is in use by another sweep (pid "
                    f"{moved.get('pid')} on host {moved.get('host')!r}, lock file {path})")
            os.remove(aside)
            continue
        with os.fdopen(fd, "w") as f:
            json.dump(me, f)
        return path
    raise RuntimeError(f"out_dir {out_dir!r}: could not take the lock {path}")


def _mtime(path):
    try:
        return os.path.getmtime(path)
    except OSError:
        return 0.0


def _release_lock(path):
    info = _lock_info(path)
    if info is not None and info.get("pid") == os.getpid():
        try:
            os.remove(path)
        except FileNotFoundError:
            pass


def _write_csv(path, T, res, inertia=None, w0=None):
    """results.csv; per-cell inertias (columns A,B,C) and initial states (w10,w20,w30)
    are appended only when given per cell."""
    header, extra = _CSV_HEADER, []
    if inertia is not None:
        header += ",A,B,C"
        extra.append(inertia)
    if w0 is not None:
        header += ",w10,w20,w30"
        extra.append(w0)
    extra = np.concatenate(extra, axis=1).tolist() if extra else [()] * T.shape[0]
    tmp = path + f".tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(header + "\n")
        names = [MOTION_NAMES[c] for c in res["motion"].tolist()]
        for row, ex in zip(zip(*T.T.tolist(), names,
                               res["t_sep"].tolist(), res["t_first_min_w1"].tolist(),
                               res["n_steps"].tolist(), res["ok"].tolist(), strict=True),
                           extra, strict=True):
            tail = "".join(f",{v!r}" for v in ex)
            f.write(f"{row[0]!r},{row[1]!r},{row[2]!r},{row[3]},{row[4]!r},{row[5]!r},"
                    f"{int(row[6])},{int(row[7])}{tail}\n")
    os.replace(tmp, path)


def _write_json(path, obj):
    tmp = path + f".tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True)
        f.write("\n")
    os.replace(tmp, path)


def _clear(out_dir):
    for name in os.listdir(out_dir):
        if (name.startswith("chunk_") and name.endswith(".npz")) or name in (
                "results.csv", "settings.json"):
            try:
                os.remove(os.path.join(out_dir, name))
            except FileNotFoundError:  # several processes clear one shared folder
                pass


# -- progress ------------------------------------------------------------------------------


class _Progress:
    """One line on stderr, rewritten with \\r per chunk: cells done / total, rate, ETA."""

    def __init__(self, total, enabled, label=""):
        self.total, self.enabled, self.label = total, enabled, label
        self.t0 = time.perf_counter()
        self.computed = 0

    def update(self, done, computed_now):
        self.computed += computed_now
        if not self.enabled:
            return
        dt = time.perf_counter() - self.t0
        rate = self.computed / dt if dt > 0 and self.computed else 0.0
        left = self.total - done
        eta = _hms(left / rate) if rate > 0 else "--:--:--"
        pct = 100.0 * done / self.total
        sys.stderr.write(f"\rsweep{self.label} {done}/{self.total} cells ({pct:5.1f} %) "
                         f"{rate:,.0f} cells/s ETA {eta}   ")
        sys.stderr.flush()

    def close(self):
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _hms(s):
    s = int(round(s))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"


# -- the sweep -----------------------------------------------------------------------------


def run_sweep(
    craft: Spacecraft,
    omega0: ArrayLike,
    torques: ArrayLike,
    *,
    t_end: float = 200.0,
    chunk_size: int = 65536,
    out_dir: str | os.PathLike | None = None,
    resume: bool = True,
    progress: bool = False,
    dtype=None,
    tol: float | None = None,
    settings: dict | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    lanes: int | None = None,
    minima_times: bool = True,
) -> SweepResult:
    """Classify the recoveries of ``craft`` from ``omega0`` [rad/s] (one (3,) state, or
    (N, 3) per cell) under each constant body-fixed torque ``torques[i]`` [N m] (shape
    (N, 3)) over 0 <= t <= ``t_end`` [s] (module docstring). ``craft`` may have batched
    leaves A, B, C of shape (N,) (a craft per cell).

    ``chunk_size``: the most cells per chunk (clipped to N, rounded up to a multiple of
    the local device count; chunks are strided, module docstring). Each chunk ends with a
    drain of its last lanes, so fewer chunks are faster: the default holds a 256^2 map in
    one (measured, 2 cores, warm: 0.95-1.08 s against 1.06-1.31 s in 4 chunks of 16384;
    peak memory: 454 MB for the 256^2 map's chunk, 438 MB for a 64^2 map). ``out_dir`` writes
    chunk files, ``results.csv`` and ``settings.json`` and, with ``resume=True``, reuses
    finished chunk files of the same settings; ``progress=True`` prints a progress line
    (cells, cells/s, ETA) on stderr. ``dtype``
    float64 (default, needs x64) or float32; ``tol`` the local Taylor tolerance (default
    1e-13 in float64, 1e-6 in float32). ``settings``: an optional JSON-serializable dict
    (e.g. the CLI's grid) recorded in ``settings.json`` and part of the resume check.
    ``max_steps``: the Taylor-step budget per cell (:func:`~.taylor.classify_batch`); a
    cell that spends it is ``unfinished``. Part of the resume check. ``lanes``: the
    lock-step lanes per device (None: the engine's rule, :func:`~.taylor.classify_batch`);
    a speed setting only, the results do not depend on it. ``minima_times=False``: the w1
    minima are not located (``t_first_min_w1``, ``t_second_min_w1`` NaN; the classes and
    t_sep the same, :func:`~.taylor.classify_batch`), for a caller that reports neither
    (the zone map); part of the resume check.
    Multi-device and multi-host use: module docstring.
    """
    t_start = time.perf_counter()
    c_start = compile_seconds()
    T, inertia, w0, cs, te = _check_inputs(craft, omega0, torques, t_end, chunk_size, tol,
                                           settings)
    if (isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer))
            or not 0 < max_steps < 2**31):
        raise ValueError(f"max_steps must be an int in [1, 2^31), got {max_steps!r}")
    if lanes is not None and (isinstance(lanes, bool) or not isinstance(lanes, (int, np.integer))
                              or lanes < 1):
        raise ValueError(f"lanes must be None or an int >= 1, got {lanes!r}")
    if not isinstance(minima_times, (bool, np.bool_)):
        raise ValueError(f"minima_times must be True or False, got {minima_times!r}")
    per_craft, per_w0 = inertia.ndim == 2, w0.ndim == 2
    dt = _resolve_dtype(dtype)
    if tol is None:
        tol = 1e-13 if dt == jnp.float64 else 1e-6
    tol = float(tol)
    extra = _jsonable(settings or {})
    clash = sorted(set(extra) & (set(_HASHED) | set(_META)))
    if clash:
        raise ValueError(f"settings keys {clash} are reserved by run_sweep")

    n = T.shape[0]
    devices = jax.local_devices()
    nd = len(devices)
    pid = jax.process_index()
    n_chunks = _ceil_div(n, _ceil_div(min(cs, n), nd) * nd)
    cs = _ceil_div(_ceil_div(n, n_chunks), nd) * nd  # as even as the chunk count allows

    core = {
        "craft": ({"per_cell_ABC_sha256": _sha256(inertia)} if per_craft else
                  {"A": float(inertia[0]), "B": float(inertia[1]), "C": float(inertia[2])}),
        "omega0": ({"per_cell_sha256": _sha256(w0)} if per_w0 else [float(v) for v in w0]),
        "t_end": te,
        "tol": tol,
        "dtype": dt.name,
        "n_chunks": int(n_chunks),
        "N": int(n),
        "torques_sha256": _sha256(T),
        "max_steps": int(max_steps),
        # Only where False: a folder written with the minima times serves as before.
        **({} if minima_times else {"minima_times": False}),
        **extra,
    }
    core = _jsonable(core)
    core_json = json.dumps(core, sort_keys=True)
    digest = _settings_hash(core)

    out = {
        "motion": np.zeros(n, np.int32),
        "t_sep": np.full(n, np.nan),
        "t_first_min_w1": np.full(n, np.nan),
        "t_second_min_w1": np.full(n, np.nan),
        "n_steps": np.zeros(n, np.int64),
        "ok": np.zeros(n, bool),
    }
    have = np.zeros(n_chunks, bool)

    lock, err = None, None
    try:
        if out_dir is not None:
            out_dir = os.fspath(out_dir)
            os.makedirs(out_dir, exist_ok=True)
            if pid == 0:
                lock = _acquire_lock(out_dir, digest)
    except (OSError, RuntimeError) as e:
        err = e
    try:
        # Every process learns whether process 0 holds the folder (and that all of them
        # run the same sweep) before any of them touches it.
        _agree(digest, err, "taking the lock of out_dir")
        if out_dir is not None:
            try:
                if not resume:
                    _clear(out_dir)
                else:
                    _check_folder(out_dir, core, digest, n_chunks, have, out)
            except (OSError, ValueError) as e:
                err = e
            # Also the barrier between clearing the folder and writing into it.
            _agree(digest, err, "reading out_dir")
        return _run_locked(craft, T, inertia, w0, te, tol, dt, core, core_json, digest, out,
                           have, out_dir, progress, n_chunks, cs, devices, t_start, c_start,
                           int(max_steps), lanes, bool(minima_times))
    finally:
        if lock is not None:
            _release_lock(lock)


def _run_locked(craft, T, inertia, w0, te, tol, dt, core, core_json, digest, out, have,
                out_dir, progress, n_chunks, cs, devices, t_start, c_start, max_steps,
                lanes=None, minima_times=True):
    """The body of :func:`run_sweep` once the folder is held and read: compute this
    process's missing chunks, merge the processes' results, write the summary files."""
    n = T.shape[0]
    nd = len(devices)
    nproc, pid = jax.process_count(), jax.process_index()
    per_craft, per_w0 = inertia.ndim == 2, w0.ndim == 2

    sizes = [len(range(i, n, n_chunks)) for i in range(n_chunks)]
    mine = [i for i in range(n_chunks) if i % nproc == pid]
    prog = _Progress(sum(sizes[i] for i in mine), progress and pid == 0,
                     f" (process 0 of {nproc})" if nproc > 1 else "")
    done = int(sum(sizes[i] for i in mine if have[i]))
    prog.update(done, 0)
    n_computed = 0
    try:
        for i in mine:
            if have[i]:
                continue
            cells = np.arange(i, n, n_chunks)
            pad = cs - cells.size
            # Padding repeats the chunk's last cell (torque, craft and state alike).
            idx = np.concatenate([cells, np.repeat(cells[-1:], pad)]) if pad else cells
            rows = T[idx]
            c_i = _cells_craft(craft, n, idx) if per_craft else craft
            w_i = w0[idx] if per_w0 else w0
            r = classify_batch(c_i, w_i, rows, t_end=te, tol=tol, dtype=dt,
                               devices=devices, max_steps=max_steps, lanes=lanes,
                               minima_times=minima_times)
            for k in _FIELDS:
                out[k][cells] = np.asarray(getattr(r, k))[:cells.size]
            have[i] = True
            if out_dir is not None:
                chunk = {k: out[k][cells] for k in _FIELDS}
                chunk.update(torque=T[cells], cells=cells)
                if per_craft:
                    chunk["inertia"] = inertia[cells]
                if per_w0:
                    chunk["omega0"] = w0[cells]
                _write_chunk(out_dir, i, chunk, core_json, digest)
            done += cells.size
            n_computed += cells.size
            prog.update(done, cells.size)
    finally:
        prog.close()

    by_process = [int(n_computed)]
    if nproc > 1:
        out, by_process = _merge(out, have, n_chunks, n, n_computed)

    compile_s = compile_seconds() - c_start
    elapsed_s = time.perf_counter() - t_start
    meta = dict(core, settings_hash=digest, chunk_size=int(cs), n_devices=int(nd),
                n_processes=int(nproc), flatspin_jax_version=_package_version(),
                jax_version=jax.__version__, compile_s=float(compile_s),
                elapsed_s=float(elapsed_s), n_computed=int(sum(by_process)),
                n_computed_by_process=by_process, counts=_count_names(out["motion"]),
                n_unfinished=int(np.count_nonzero(~out["ok"])))
    err = None
    if out_dir is not None and pid == 0:
        try:
            _write_csv(os.path.join(out_dir, "results.csv"), T, out,
                       inertia if per_craft else None, w0 if per_w0 else None)
            _write_json(os.path.join(out_dir, "settings.json"), meta)
        except OSError as e:
            err = e
    # Every process returns once the summary files are complete (or all raise).
    _agree(digest, err, "writing results.csv and settings.json")
    return SweepResult(**out, compile_s=float(compile_s), elapsed_s=float(elapsed_s),
                       n_cells=int(n), n_computed=int(n_computed), settings=meta)


def _count_names(motion):
    return {name: int(np.count_nonzero(motion == code)) for code, name in MOTION_NAMES.items()}


def _check_folder(out_dir, core, digest, n_chunks, have, out):
    """Load the finished chunks of this sweep from ``out_dir``; raise on other settings."""
    spath = os.path.join(out_dir, "settings.json")
    old = None
    if os.path.exists(spath):
        try:
            with open(spath) as f:
                old = json.load(f)
        except (OSError, ValueError):
            old = None  # damaged: the chunk files carry the settings too; rewritten at the end
    if isinstance(old, dict):
        old_core = {k: v for k, v in old.items() if k not in _META}
        if old.get("settings_hash") != digest or old_core != core:
            raise _mismatch("settings.json", old_core, core)
    n = out["motion"].shape[0]
    for name in sorted(os.listdir(out_dir)):
        if not (name.startswith("chunk_") and name.endswith(".npz")):
            continue
        z = _read_chunk(os.path.join(out_dir, name))
        if z is None:
            continue
        if str(z["settings_hash"]) != digest:
            raise _mismatch(name, json.loads(str(z["settings"])), core)
        i = int(z["index"])
        if not 0 <= i < n_chunks:
            continue
        cells = np.arange(i, n, n_chunks)
        if not np.array_equal(z.get("cells"), cells):
            continue
        if any(z[k].shape != cells.shape for k in _FIELDS):
            continue  # damaged inside a readable file: recomputed
        for k in _FIELDS:
            out[k][cells] = z[k]
        have[i] = True


def _sha256(x) -> str:
    return hashlib.sha256(np.ascontiguousarray(x, dtype=np.float64).tobytes()).hexdigest()


def _cells_craft(craft, n, idx):
    """The craft of cells ``idx``: each batched leaf (shape (N,) or (1,)) indexed."""
    def leaf(v):
        v = jnp.asarray(v)
        return jnp.broadcast_to(v, (n,))[idx] if v.ndim else v

    return jax.tree.map(leaf, craft)


def _ceil_div(a, b):
    return -(-a // b)


# -- several processes ---------------------------------------------------------------------

#: One cell of the merge buffer (packed, no padding: its bytes are what the processes send).
_CELL = np.dtype([("motion", np.int32), ("t_sep", np.float64), ("t_first_min_w1", np.float64),
                  ("t_second_min_w1", np.float64), ("n_steps", np.int64), ("ok", np.bool_)])
#: Bytes of the agreement record: a kind byte, the settings hash, an error message.
_AGREE_KINDS = {0: None, 1: ValueError, 2: RuntimeError, 3: OSError}
_AGREE_BYTES = 1 + 64 + 447


def _max_over_processes(x: np.ndarray) -> np.ndarray:
    """The elementwise maximum over all processes of a uint8 array of the same shape on
    each (one all-reduce over a mesh of one device per process; on CPU, XLA's gloo
    collectives). Every merge below sends bytes that are non-zero on at most one process,
    so the maximum is that process's byte, exactly."""
    from jax.sharding import NamedSharding, PartitionSpec

    first = {}
    for d in sorted(jax.devices(), key=lambda d: (d.process_index, d.id)):
        first.setdefault(d.process_index, d)
    mesh, f = _max_program(tuple(first[p] for p in range(jax.process_count())))
    x = np.ascontiguousarray(x, dtype=np.uint8)
    g = jax.make_array_from_process_local_data(NamedSharding(mesh, PartitionSpec("p")),
                                               x[None])
    return np.asarray(f(g).addressable_data(0))


@functools.lru_cache(maxsize=4)
def _max_program(devices):
    """The mesh over ``devices`` (one per process) and the jitted maximum over its axis,
    built once: a new jit per call would compile again every time (~0.1 s each, a dozen
    per sweep)."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.asarray(devices), ("p",))
    return mesh, jax.jit(lambda a: jnp.max(a, axis=0),
                         out_shardings=NamedSharding(mesh, PartitionSpec()))


def _rows_of_processes(row: np.ndarray) -> np.ndarray:
    """(P, L) uint8: row p is process p's ``row`` (L bytes, the same L on every process)."""
    row = np.ascontiguousarray(row).view(np.uint8).ravel()
    buf = np.zeros((jax.process_count(), row.size), np.uint8)
    buf[jax.process_index()] = row
    return _max_over_processes(buf)


def _agree(digest: str, err: BaseException | None, stage: str) -> None:
    """With several processes: raise on every process if one of them failed at ``stage``
    (its own exception on that process, the same type naming the failed process on the
    others) or if their settings hashes differ (they would not be running the same
    sweep); a barrier otherwise. With one process: raise ``err`` if given."""
    if jax.process_count() == 1:
        if err is not None:
            raise err
        return
    kind = 0 if err is None else next((k for k, t in _AGREE_KINDS.items()
                                       if t is not None and isinstance(err, t)), 2)
    rec = np.zeros(_AGREE_BYTES, np.uint8)
    rec[0] = kind
    rec[1:65] = np.frombuffer(digest.encode("ascii")[:64].ljust(64), np.uint8)
    if err is not None:
        msg = str(err).encode("utf-8", "replace")[:_AGREE_BYTES - 65]
        rec[65:65 + len(msg)] = np.frombuffer(msg, np.uint8)
    rows = _rows_of_processes(rec)
    if err is not None:
        raise err
    for p, r in enumerate(rows):
        if r[0]:
            text = bytes(r[65:]).rstrip(b"\0").decode("utf-8", "replace")
            raise _AGREE_KINDS.get(int(r[0]), RuntimeError)(
                f"sweep failed on process {p} of {rows.shape[0]} while {stage}: {text}")
    hashes = [bytes(r[1:65]).decode("ascii", "replace") for r in rows]
    if len(set(hashes)) > 1:
        raise ValueError("the processes run different sweeps (settings hashes "
                         + ", ".join(f"process {p}: {h[:12]}" for p, h in enumerate(hashes))
                         + "): run the same script with the same inputs on every process")


def _merge(out, have, n_chunks, n, n_computed):
    """Every process's results merged (module docstring): each chunk from the lowest
    process that holds it (computed or loaded), bit for bit. Returns the merged arrays
    and the cells computed by each process."""
    pid = jax.process_index()
    held = _rows_of_processes(have.astype(np.uint8)).astype(bool)  # (P, n_chunks)
    if not held.any(axis=0).all():
        missing = np.nonzero(~held.any(axis=0))[0]
        raise RuntimeError(f"chunks {missing[:8].tolist()} were computed by no process")
    owner = np.argmax(held, axis=0)
    rec = np.zeros(n, _CELL)
    mine = (owner == pid)[np.arange(n) % n_chunks]
    for k in _FIELDS:
        rec[k][mine] = out[k][mine]
    merged = _max_over_processes(rec.view(np.uint8)).view(_CELL)
    res = {k: np.ascontiguousarray(merged[k]) for k in _FIELDS}
    by_process = _rows_of_processes(np.asarray([n_computed], np.int64)).view(np.int64)
    return res, [int(v) for v in by_process.ravel()]

def _package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("flatspin_jax")
    except PackageNotFoundError:
        return "0.0.0+unknown"
