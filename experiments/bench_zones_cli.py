"""The user's path against the engine alone: ``flatspin zones --grid N N --t-end 200
--json`` timed, in one run, against

  (a) the CLI in a fresh subprocess with a warm persistent compilation cache (one run
      first to warm it; a private cache folder, XDG_CACHE_HOME, so the user's is not
      touched): its wall time, and the ``compile_s`` and ``elapsed_s`` (solve) it reports;
  (b) the engine alone in this process on the same cells and the same work:
      flatspin_jax.batch.taylor.classify_batch on all N^2 torques at t_end (warm: the
      second call; minima_times=False, as the map: it reports classes and t_sep and
      locates no w1 minimum that does not decide a class, where heyoka's event
      detection locates every one as it goes), plus what the CLI does on top for the
      same answer: the fourth-quadrant cells without a crossing by t_end
      (flatspin_jax.batch.zonemap: zone ``unresolved`` after the t_end pass) run again
      from t = 0 to the cap t_cap (12800 s, zonemap.T_CAP) by classify_batch on the
      CLI's lanes for them (zonemap.EXTENSION_LANES; warm);
  (b') the same on the engine split as the CLI splits it (run_sweep's strided chunks of
      its default chunk_size, then the extended cells), to locate a difference;
  (c) heyoka on the t_end pass via experiments/bench_zones.py's heyoka engine (a process
      per core, scalar mode, its tol 1e-13) and the same events in heyoka's batch mode (its
      SIMD width, lanes refilled as they finish); the faster is heyoka's time;
  (c') heyoka's batch mode on the CLI's extension too (the same cells, from t = 0 to the
      cap), so that heyoka computes the whole four-zone answer the CLI gives.

and prints CLI elapsed / engine and CLI solve time / heyoka, checking the targets: CLI solve
time within 1.2x of the engine alone; at most half of heyoka's time for the same work (the
t_end pass and the extension). The CLI's elapsed_s includes its compile_s (run_sweep times
from its start: tracing, lowering, cache loads); the solve time is elapsed_s - compile_s,
and the ratios with compile_s are printed as well, as is the older ratio against heyoka's
t_end pass alone.

The engine runs with JAX's default devices here (XLA_FLAGS as in the caller's environment,
as the CLI subprocess gets it), although bench_zones (imported for (c)) asks for one CPU
device per core.

Run:  .venv/bin/python experiments/bench_zones_cli.py [--grid 256] [--repeats 1]
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time

_XLA = os.environ.get("XLA_FLAGS")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_zones  # noqa: E402  (sets XLA_FLAGS for its own runs: undone below)

if _XLA is None:
    os.environ.pop("XLA_FLAGS", None)
else:
    os.environ["XLA_FLAGS"] = _XLA

import numpy as np  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FLATSPIN = os.path.join(os.path.dirname(sys.executable), "flatspin")


# -- heyoka in batch mode (its SIMD width), for the fairest heyoka baseline -----------------

_HB = {}


def _hyb_init(tol, simd):
    """Worker: bench_zones' system, events and tolerance in a taylor_adaptive_batch."""
    import heyoka as hy

    K1, K2, K3, W0 = bench_zones.K1, bench_zones.K2, bench_zones.K3, bench_zones.W0
    w1, w2, w3 = hy.make_vars("w1", "w2", "w3")
    p = hy.par
    rhs = [(w1, p[0] - K1 * w2 * w3), (w2, p[1] + K2 * w1 * w3), (w3, p[2] - K3 * w1 * w2)]
    mins = [[] for _ in range(simd)]

    def cb(ta, t, d_sgn, b):
        mins[b].append(t)

    t0 = time.perf_counter()
    ta = hy.taylor_adaptive_batch(
        rhs, np.tile(np.array([[0.0], [0.0], [W0]]), (1, simd)), pars=np.zeros((3, simd)),
        tol=tol,
        t_events=[hy.t_event_batch(K1 * w3 * w3 - K3 * w1 * w1,
                                   direction=hy.event_direction.negative)],
        nt_events=[hy.nt_event_batch(p[0] - K1 * w2 * w3, cb,
                                     direction=hy.event_direction.positive)])
    _HB.update(ta=ta, mins=mins, hy=hy, simd=simd, compile=time.perf_counter() - t0)


def _hyb_compile_time(_):
    return _HB["compile"]


def hyb_chunk(job):
    """(motion, t_sep, n_steps) of each cell of ``job`` = (cells, t_end [s]), as
    bench_zones.hy_chunk, on the SIMD lanes: a terminal event stops the whole batch, so
    each return refills the lanes that finished (their crossing, or t_end) with the next
    cells."""
    cells, t_end = job
    ta, mins, hy, L = _HB["ta"], _HB["mins"], _HB["hy"], _HB["simd"]
    A, B, C, W0 = bench_zones.A, bench_zones.B, bench_zones.C, bench_zones.W0
    n = len(cells)
    out = [None] * n
    steps = np.zeros(n, np.int64)
    lane = -np.ones(L, int)
    nxt = 0
    times = np.zeros(L)
    state = np.array(ta.state)
    pars = np.array(ta.pars)

    def refill(i):
        nonlocal nxt
        lane[i] = nxt if nxt < n else -1
        times[i] = 0.0
        mins[i].clear()
        if nxt < n:
            T = cells[nxt]
            state[:, i] = (0.0, 0.0, W0)
            pars[:, i] = (T[0] / A, T[1] / B, T[2] / C)
            nxt += 1

    for i in range(L):
        refill(i)
    while (lane >= 0).any():
        ta.set_time(times)
        ta.state[:] = state
        ta.pars[:] = pars
        ta.reset_cooldowns()
        ta.propagate_until(np.where(lane >= 0, t_end, times))
        times[:] = ta.time
        state[:] = ta.state
        for i in range(L):
            c = lane[i]
            if c < 0:
                continue
            oc, _, _, ns = ta.propagate_res[i]
            steps[c] += ns
            if oc == hy.taylor_outcome.time_limit:
                out[c] = (bench_zones.NO, math.nan)
            elif int(oc) == -1:  # the crossing (terminal event 0)
                t_sep = times[i]
                slow = len(mins[i]) >= 2 and mins[i][1] < t_sep
                out[c] = (bench_zones.SLOW if slow else bench_zones.FAST, t_sep)
            else:  # stopped by another lane's event
                continue
            refill(i)
    return [(mo, ts, int(ns)) for (mo, ts), ns in zip(out, steps, strict=True)]


def run_heyoka_batch(cells, pool, t_end=bench_zones.T_END):
    chunks = np.array_split(cells, max(1, len(cells) // 512))
    if len(chunks) < bench_zones.NCORES and len(cells) >= bench_zones.NCORES:
        chunks = np.array_split(cells, bench_zones.NCORES)  # every process gets a share
    t0 = time.perf_counter()
    res = [r for part in pool.map(hyb_chunk, [(c, t_end) for c in chunks], chunksize=1)
           for r in part]
    wall = time.perf_counter() - t0
    mo, ts, ns = (np.array(x) for x in zip(*res, strict=True))
    return dict(motion=mo.astype(int), t_sep=ts.astype(float), n_steps=ns, wall=wall)


def run_cli(n, t_end, env, cwd):
    """One ``flatspin zones`` in a fresh process: (wall [s], its JSON)."""
    cmd = [FLATSPIN, "zones", "--grid", str(n), str(n), "--t-end", f"{t_end:g}", "--json"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr[-2000:]}")
    return wall, json.loads(p.stdout)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid", type=int, default=256)
    ap.add_argument("--t-end", type=float, default=200.0)
    ap.add_argument("--repeats", type=int, default=1, help="timed CLI runs / engine calls "
                    "(the least is reported)")
    ap.add_argument("--no-heyoka", action="store_true")
    args = ap.parse_args(argv)
    n, t_end = args.grid, args.t_end

    tmp = tempfile.mkdtemp(prefix="bench_zones_cli_")
    env = dict(os.environ, XDG_CACHE_HOME=os.path.join(tmp, "cache"))
    env.pop("FLATSPIN_NO_CACHE", None)
    print(f"{os.cpu_count()} cores, load avg {os.getloadavg()}; CLI {FLATSPIN}, cache "
          f"{env['XDG_CACHE_HOME']}", flush=True)

    # (a) the CLI: a cold run fills the cache, then the timed warm runs
    cold_wall, cold = run_cli(n, t_end, env, tmp)
    print(f"(a) CLI cold (fills the cache): wall {cold_wall:.2f} s, compile_s "
          f"{cold['compile_s']:.2f}, elapsed_s {cold['elapsed_s']:.2f}", flush=True)
    warm = [run_cli(n, t_end, env, tmp) for _ in range(args.repeats)]
    cli_wall, cli = min(warm, key=lambda r: r[1]["elapsed_s"])
    print(f"(a) CLI warm: wall {cli_wall:.2f} s, compile_s {cli['compile_s']:.2f}, "
          f"elapsed_s {cli['elapsed_s']:.2f}; {cli['n_extended']} cells extended; counts "
          f"{cli['counts']}", flush=True)

    # (b) the engine alone, in this process
    import jax

    jax.config.update("jax_enable_x64", True)
    from flatspin_jax.batch import zonemap
    from flatspin_jax.batch.sweep import run_sweep
    from flatspin_jax.batch.taylor import classify_batch
    from flatspin_jax.physics.body import Spacecraft
    from flatspin_jax.physics.states import flat_spin
    from flatspin_jax.physics.units import PAPER_INERTIA, PAPER_SPIN_RPM

    craft = Spacecraft(*PAPER_INERTIA)
    w0 = np.asarray(flat_spin(spin_rpm=PAPER_SPIN_RPM))
    cells = zonemap.torque_grid((1.0, 40.0), (-40.0, 40.0), n, n).torques
    assert np.array_equal(cells, bench_zones.grid(n)), "bench_zones' grid differs"

    def timed(f):
        f()  # compile (or warm up)
        best = np.inf
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            out = f()
            best = min(best, time.perf_counter() - t0)
        return out, best

    r, eng_main = timed(lambda: classify_batch(craft, w0, cells, t_end=t_end,
                                                      minima_times=False))
    zone = zonemap.split_zones(r.motion, cells, w0)
    ext = np.nonzero(zone == zonemap.UNRESOLVED)[0]
    if ext.size:
        e, eng_ext = timed(lambda: classify_batch(craft, w0, cells[ext], t_end=zonemap.T_CAP,
                                                lanes=zonemap.EXTENSION_LANES,
                                                minima_times=False))
        motion = r.motion.copy()
        motion[ext] = e.motion
    else:
        eng_ext, motion = 0.0, r.motion
    eng = eng_main + eng_ext
    z = zonemap.split_zones(motion, cells, w0)
    counts = {zonemap.ZONE_NAMES[c]: int(np.sum(z == c)) for c in zonemap.ZONE_ORDER}
    same = counts == cli["counts"]
    print(f"(b) engine alone: classify_batch {n * n} cells at {t_end:g} s {eng_main:.2f} s "
          f"({1e6 * eng_main / (n * n):.1f} us/cell), + {ext.size} cells to "
          f"{zonemap.T_CAP:g} s {eng_ext:.2f} s = {eng:.2f} s; same counts as the CLI: "
          f"{same}", flush=True)

    # (b') the CLI's own split of the same work, on the engine: run_sweep's strided chunks
    # (flatspin_jax.batch.sweep, its default chunk_size) and the extended cells as they are
    # (the engine pads every batch to its size bucket itself)
    chunk = inspect.signature(run_sweep).parameters["chunk_size"].default
    n_chunks = -(-len(cells) // chunk)
    _, eng_chunks = timed(lambda: [classify_batch(craft, w0, cells[i::n_chunks], t_end=t_end,
                                                  minima_times=False)
                                   for i in range(n_chunks)])
    eng_pad = 0.0
    if ext.size:
        _, eng_pad = timed(lambda: classify_batch(craft, w0, cells[ext], t_end=zonemap.T_CAP,
                                                lanes=zonemap.EXTENSION_LANES,
                                                minima_times=False))
    print(f"(b') the CLI's split on the engine: {n_chunks} strided chunk(s) of <= {chunk} "
          f"cells {eng_chunks:.2f} s, extension {ext.size} cells {eng_pad:.2f} s = "
          f"{eng_chunks + eng_pad:.2f} s", flush=True)

    # (c) heyoka (bench_zones' engine d), the t_end pass
    hy_wall, hy_ext = np.nan, 0.0
    if not args.no_heyoka:
        if t_end != bench_zones.T_END:
            raise SystemExit(f"bench_zones' heyoka engine runs to {bench_zones.T_END} s")
        ctx = mp.get_context("spawn")
        pool = ctx.Pool(bench_zones.NCORES, initializer=bench_zones._hy_init, initargs=(1e-13,))
        hy_compile, _ = pool.map(bench_zones._hy_compile_time, range(bench_zones.NCORES))[0]
        walls = []
        for _ in range(args.repeats):
            h = bench_zones.run_heyoka(cells, pool)
            walls.append(h["wall"])
        pool.terminate()
        agree = np.mean(h["motion"] == r.motion)
        print(f"(c) heyoka ({bench_zones.NCORES} processes, scalar, tol 1e-13): {min(walls):.2f}"
              f" s ({1e6 * min(walls) / (n * n):.1f} us/cell; compile {hy_compile:.2f} s); "
              f"classes equal to (b) at {t_end:g} s: {100 * agree:.3f} %", flush=True)
        import heyoka as hy

        simd = hy.recommended_simd_size()
        pool = ctx.Pool(bench_zones.NCORES, initializer=_hyb_init, initargs=(1e-13, simd))
        hyb_compile = pool.map(_hyb_compile_time, range(bench_zones.NCORES))[0]
        bwalls, xwalls = [], []
        for _ in range(args.repeats):
            hb = run_heyoka_batch(cells, pool)
            bwalls.append(hb["wall"])
            if ext.size:  # the same extension as the CLI's: those cells from t = 0 to the cap
                hx = run_heyoka_batch(cells[ext], pool, t_end=zonemap.T_CAP)
                xwalls.append(hx["wall"])
        pool.terminate()
        agree = np.mean(hb["motion"] == r.motion)
        both = np.isfinite(hb["t_sep"]) & np.isfinite(h["t_sep"])
        print(f"(c) heyoka ({bench_zones.NCORES} processes, batch of {simd}, tol 1e-13): "
              f"{min(bwalls):.2f} s ({1e6 * min(bwalls) / (n * n):.1f} us/cell; compile "
              f"{hyb_compile:.2f} s); classes equal to (b) {100 * agree:.3f} %, t_sep vs "
              f"scalar max rel "
              f"{np.max(np.abs(hb['t_sep'][both] / h['t_sep'][both] - 1), initial=0):.1e}",
              flush=True)
        hy_wall = min(min(walls), min(bwalls))
        print(f"    heyoka at its best: {hy_wall:.2f} s", flush=True)
        hy_ext = min(xwalls) if xwalls else 0.0
        if xwalls:
            print(f"(c') heyoka batch mode on the same extension ({ext.size} cells from t = 0 to "
                  f"{zonemap.T_CAP:g} s): {hy_ext:.2f} s; classes equal to the engine's "
                  f"{100 * np.mean(hx['motion'] == e.motion):.3f} %; heyoka for the CLI's "
                  f"whole answer (four zones): {hy_wall + hy_ext:.2f} s", flush=True)

    el = cli["elapsed_s"]
    r_eng = el / eng
    print(f"\nCLI elapsed / engine alone = {el:.2f} / {eng:.2f} = {r_eng:.3f} "
          f"(target <= 1.2: {'met' if r_eng <= 1.2 else 'NOT met'}); CLI wall {cli_wall:.2f} s"
          f" = {cli_wall / eng:.2f} x engine")
    solve = el - cli["compile_s"]
    print(f"  CLI elapsed_s includes its compile_s (tracing, lowering, cache loads: "
          f"flatspin_jax/batch/sweep.py run_sweep times from its start); without it "
          f"{solve:.2f} s = {solve / eng:.3f} x engine")
    if np.isfinite(hy_wall):
        hy_all = hy_wall + hy_ext
        print(f"CLI solve time / heyoka, the same work (the {t_end:g} s pass and the extension) "
              f"= {solve:.2f} / {hy_all:.2f} = {solve / hy_all:.3f} (target <= 0.5: "
              f"{'met' if solve / hy_all <= 0.5 else 'NOT met'}); with the CLI's compile_s: "
              f"{el / hy_all:.3f}")
        r_hy = el / hy_wall
        print(f"CLI elapsed / heyoka = {el:.2f} / {hy_wall:.2f} = {r_hy:.3f} (target <= 0.5: "
              f"{'met' if r_hy <= 0.5 else 'NOT met'}; heyoka runs the {t_end:g} s pass only, the "
              f"CLI also the extension; engine {t_end:g} s pass / heyoka = "
              f"{eng_main / hy_wall:.3f})")
    print(f"load avg at the end {os.getloadavg()} (the machine is shared with other jobs)")


if __name__ == "__main__":
    main()
