"""Zone-map benchmark: classes and t_sep over the (T1, T2) torque grid of the paper
craft, timed in one run on the same cells for

  (a) flatspin_jax.batch.taylor.classify_batch  (the batch engine; compile timed separately),
  (b) scipy solve_ivp DOP853 in a loop    (a random subset, extrapolated),
  (c) jax.vmap of a diffrax Tsit5 + PIDController solve with saved-step event detection
      (flatspin_jax.recovery.events.recovery_metrics with Tsit5; a subset, extrapolated),
  (d) heyoka's Taylor integrator with its event detection (a process per core),

and checks every engine's classes and t_sep against a DOP853 reference (rtol 1e-12,
atol 1e-14) on a random subset of cells.

Craft A, B, C = 200, 300, 400 kg m^2, pure flat spin 5 rpm about +z, T1 in [1, 40],
T2 in [-40, 40] N m (linspace, endpoints included), T3 = 0, t_end = 200 s.

    XLA_FLAGS is set here (before JAX is imported) to one CPU device per core.

Run:  .venv/bin/python experiments/bench_zones.py [--grid 128 256] [--ref-cells 200]
      [--tol 1e-13] [--no-diffrax] [--no-scipy]

heyoka is a benchmark-only extra (``pip install heyoka``); without it (d) is skipped.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import sys
import time

NCORES = os.cpu_count() or 1
os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={NCORES}")

import numpy as np  # noqa: E402

from flatspin_jax.physics.units import PAPER_INERTIA, PAPER_SPIN_RPM, rpm_to_rad_s  # noqa: E402
from flatspin_jax.recovery.classify import FAST_RECOVERY as FAST  # noqa: E402
from flatspin_jax.recovery.classify import NO_RECOVERY as NO  # noqa: E402
from flatspin_jax.recovery.classify import SLOW_RECOVERY as SLOW  # noqa: E402

A, B, C = PAPER_INERTIA
K1, K2, K3 = (C - B) / A, (C - A) / B, (B - A) / C
W0 = rpm_to_rad_s(PAPER_SPIN_RPM)
T_END = 200.0


def grid(n):
    T1, T2 = np.meshgrid(np.linspace(1.0, 40.0, n), np.linspace(-40.0, 40.0, n), indexing="ij")
    return np.stack([T1.ravel(), T2.ravel(), np.zeros(T1.size)], axis=1)


# -- scipy DOP853 (reference and engine b) -----------------------------------------------


def scipy_cell(T, rtol=1e-12, atol=1e-14):
    """(motion, t_sep, n_steps) of one cell: terminal crossing event, minima counted."""
    from scipy.integrate import solve_ivp

    m = (T[0] / A, T[1] / B, T[2] / C)

    def rhs(t, w):
        return [m[0] - K1 * w[1] * w[2], m[1] + K2 * w[0] * w[2], m[2] - K3 * w[0] * w[1]]

    def sep(t, w):
        return K1 * w[2] ** 2 - K3 * w[0] ** 2

    sep.terminal, sep.direction = True, -1.0

    def dw1(t, w):
        return m[0] - K1 * w[1] * w[2]

    dw1.direction = 1.0
    sol = solve_ivp(rhs, (0.0, T_END), [0.0, 0.0, W0], method="DOP853", rtol=rtol, atol=atol,
                    events=[sep, dw1])
    ts = sol.t_events[0]
    mins = [t for t in sol.t_events[1] if t > 0]
    if len(ts) == 0:
        return NO, math.nan, sol.t.size - 1
    t_sep = float(ts[0])
    slow = len(mins) >= 2 and mins[1] < t_sep
    return (SLOW if slow else FAST), t_sep, sol.t.size - 1


def scipy_chunk(args):
    cells, rtol, atol = args
    return [scipy_cell(T, rtol, atol) for T in cells]


def run_scipy(cells, rtol, atol, pool):
    chunks = np.array_split(cells, max(1, min(len(cells), 4 * NCORES)))
    t0 = time.perf_counter()
    res = [r for part in pool.map(scipy_chunk, [(c, rtol, atol) for c in chunks]) for r in part]
    wall = time.perf_counter() - t0
    mo, ts, ns = (np.array(x) for x in zip(*res, strict=True))
    return dict(motion=mo.astype(int), t_sep=ts.astype(float), n_steps=ns, wall=wall)


# -- heyoka (engine d) --------------------------------------------------------------------

_HY = {}


def _hy_init(tol):
    import heyoka as hy

    w1, w2, w3 = hy.make_vars("w1", "w2", "w3")
    p = hy.par
    rhs = [(w1, p[0] - K1 * w2 * w3), (w2, p[1] + K2 * w1 * w3), (w3, p[2] - K3 * w1 * w2)]
    mins = []

    def cb(ta, t, d_sgn):
        mins.append(t)

    t0 = time.perf_counter()
    kw = {} if tol is None else {"tol": tol}
    ta = hy.taylor_adaptive(
        rhs, [0.0, 0.0, W0], pars=[0.0, 0.0, 0.0], **kw,
        t_events=[hy.t_event(K1 * w3 * w3 - K3 * w1 * w1, direction=hy.event_direction.negative)],
        nt_events=[hy.nt_event(p[0] - K1 * w2 * w3, cb, direction=hy.event_direction.positive)],
    )
    _HY.update(ta=ta, mins=mins, compile=time.perf_counter() - t0, hy=hy)
    return _HY["compile"]


def _hy_compile_time(_):
    return _HY["compile"], _HY["ta"].order


def hy_chunk(cells):
    ta, mins, hy = _HY["ta"], _HY["mins"], _HY["hy"]
    out = []
    for T in cells:
        mins.clear()
        ta.time = 0.0
        ta.state[:] = [0.0, 0.0, W0]
        ta.pars[:] = [T[0] / A, T[1] / B, T[2] / C]
        ta.reset_cooldowns()
        res = ta.propagate_until(T_END)
        oc, nsteps = res[0], res[3]
        if oc == hy.taylor_outcome.time_limit:
            out.append((NO, math.nan, nsteps))
        else:
            t_sep = ta.time
            slow = len(mins) >= 2 and mins[1] < t_sep
            out.append((SLOW if slow else FAST, t_sep, nsteps))
    return out


def run_heyoka(cells, pool):
    chunks = np.array_split(cells, max(1, len(cells) // 512))
    t0 = time.perf_counter()
    res = [r for part in pool.map(hy_chunk, chunks, chunksize=1) for r in part]
    wall = time.perf_counter() - t0
    mo, ts, ns = (np.array(x) for x in zip(*res, strict=True))
    return dict(motion=mo.astype(int), t_sep=ts.astype(float), n_steps=ns, wall=wall)


# -- the JAX engines ----------------------------------------------------------------------


def run_taylor(cells, tol, repeats):
    from flatspin_jax.batch.taylor import classify_batch
    from flatspin_jax.physics.body import Spacecraft

    craft = Spacecraft(A, B, C)
    w0 = np.array([0.0, 0.0, W0])
    t0 = time.perf_counter()
    classify_batch(craft, w0, cells, t_end=T_END, tol=tol)
    first = time.perf_counter() - t0
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = classify_batch(craft, w0, cells, t_end=T_END, tol=tol)
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    return dict(motion=r.motion, t_sep=r.t_sep, n_steps=r.n_steps, wall=wall,
                compile=max(0.0, first - wall), ok=bool(np.all(r.ok)))


def run_diffrax(cells, rtol, atol, max_steps):
    import diffrax
    import jax
    import jax.numpy as jnp

    from flatspin_jax.physics.body import Spacecraft
    from flatspin_jax.recovery.classify import motion_code
    from flatspin_jax.recovery.events import recovery_metrics
    from flatspin_jax.recovery.simulate import SolverOptions

    craft = Spacecraft(A, B, C)
    opts = SolverOptions(solver=diffrax.Tsit5(), rtol=rtol, atol=atol, max_steps=max_steps)
    w0 = jnp.array([0.0, 0.0, W0])

    def one(T):
        mtr = recovery_metrics(craft, w0, T, t_end=T_END, options=opts, tail_samples=8)
        return motion_code(mtr), mtr.t_sep, mtr.n_steps, mtr.ok

    devs = jax.devices()
    nd = len(devs)
    n = len(cells)
    per = -(-n // nd)
    padded = np.concatenate([cells, np.repeat(cells[-1:], per * nd - n, axis=0)])
    mesh = jax.sharding.Mesh(np.asarray(devs), ("d",))
    P = jax.sharding.PartitionSpec
    f = jax.jit(jax.shard_map(jax.vmap(one), mesh=mesh, in_specs=P("d"), out_specs=P("d"),
                              check_vma=False))
    x = jax.device_put(jnp.asarray(padded), jax.sharding.NamedSharding(mesh, P("d")))
    t0 = time.perf_counter()
    jax.block_until_ready(f(x))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    mo, ts, ns, ok = jax.block_until_ready(f(x))
    wall = time.perf_counter() - t0
    return dict(motion=np.asarray(mo)[:n].astype(int), t_sep=np.asarray(ts)[:n],
                n_steps=np.asarray(ns)[:n], wall=wall, compile=max(0.0, first - wall),
                ok=bool(np.all(np.asarray(ok)[:n])))


# -- report ----------------------------------------------------------------------------------


def agreement(mo, ts, ref_mo, ref_ts):
    """(class agreement fraction, max rel t_sep error where both crossed)."""
    agree = float(np.mean(mo == ref_mo))
    both = np.isfinite(ts) & np.isfinite(ref_ts)
    err = float(np.max(np.abs(ts[both] / ref_ts[both] - 1.0))) if both.any() else math.nan
    return agree, err


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid", type=int, nargs="+", default=[128, 256])
    ap.add_argument("--ref-cells", type=int, default=200)
    ap.add_argument("--scipy-cells", type=int, default=64)
    ap.add_argument("--diffrax-cells", type=int, default=256)
    ap.add_argument("--tol", type=float, default=1e-13, help="Taylor tolerance (ours, heyoka)")
    ap.add_argument("--rtol", type=float, default=1e-10, help="scipy/diffrax rtol")
    ap.add_argument("--atol", type=float, default=1e-12, help="scipy/diffrax atol")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-diffrax", action="store_true")
    ap.add_argument("--no-scipy", action="store_true")
    ap.add_argument("--heyoka-default-tol", action="store_true",
                    help="also time heyoka at its default tol (machine epsilon)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import flatspin_jax

    print(f"flatspin_jax {flatspin_jax.__version__}, jax {jax.__version__}, "
          f"devices {jax.devices()}, {NCORES} cores, load avg {os.getloadavg()}")
    ctx = mp.get_context("spawn")
    try:
        import heyoka  # noqa: F401

        have_hy = True
    except ImportError:
        have_hy = False
        print("heyoka not installed (pip install heyoka): engine (d) skipped")
    rng = np.random.default_rng(args.seed)
    pools = {}
    if have_hy:
        pools["hy"] = ctx.Pool(NCORES, initializer=_hy_init, initargs=(args.tol,))
        hy_compile, hy_order = pools["hy"].map(_hy_compile_time, range(NCORES))[0]
        if args.heyoka_default_tol:
            pools["hy0"] = ctx.Pool(NCORES, initializer=_hy_init, initargs=(None,))
            hy0_compile, hy0_order = pools["hy0"].map(_hy_compile_time, range(NCORES))[0]
    pools["sp"] = ctx.Pool(NCORES)

    rows = []
    for n in args.grid:
        cells = grid(n)
        N = len(cells)
        print(f"\n=== {n}x{n} = {N} cells ===", flush=True)
        idx = np.sort(rng.choice(N, size=min(args.ref_cells, N), replace=False))
        ref = run_scipy(cells[idx], 1e-12, 1e-14, pools["sp"])
        print(f"reference DOP853 rtol 1e-12 on {len(idx)} random cells: {ref['wall']:.1f} s; "
              f"classes {np.bincount(ref['motion'], minlength=3)}", flush=True)
        res = {}
        res["taylor"] = run_taylor(cells, args.tol, args.repeats)
        res["taylor"]["extrap"] = False
        if have_hy:
            walls = []
            for _ in range(max(1, args.repeats - 1)):
                r = run_heyoka(cells, pools["hy"])
                walls.append(r["wall"])
            r["wall"] = min(walls)
            r["compile"], r["extrap"] = hy_compile, False
            res[f"heyoka tol={args.tol:g}"] = r
            if args.heyoka_default_tol:
                r = run_heyoka(cells, pools["hy0"])
                r["compile"], r["extrap"] = hy0_compile, False
                res["heyoka tol=eps"] = r
        if not args.no_scipy:
            sidx = np.sort(rng.choice(idx, size=min(args.scipy_cells, idx.size), replace=False))
            r = run_scipy(cells[sidx], args.rtol, args.atol, pools["sp"])
            r["wall_subset"], r["wall"] = r["wall"], r["wall"] * N / len(sidx)
            r["compile"], r["extrap"], r["subset"] = 0.0, True, sidx
            res[f"scipy DOP853 rtol={args.rtol:g}"] = r
        if not args.no_diffrax:
            didx = np.sort(rng.choice(idx, size=min(args.diffrax_cells, idx.size), replace=False))
            # Tsit5 at rtol 1e-10 takes up to ~42 000 steps (accepted and rejected) on the
            # fast cells that spin up to ~20 rad/s by 200 s: with 32 768 they ran out and
            # were (rightly) reported unfinished.
            r = run_diffrax(cells[didx], args.rtol, args.atol, max_steps=65536)
            r["wall_subset"], r["wall"] = r["wall"], r["wall"] * N / len(didx)
            r["extrap"], r["subset"] = True, didx
            res[f"diffrax vmap Tsit5 rtol={args.rtol:g}"] = r

        ours = res["taylor"]["wall"]
        hy_key = next((k for k in res if k.startswith("heyoka tol=") and "eps" not in k), None)
        print(f"{'engine':44s} {'wall s':>9s} {'compile s':>9s} {'us/cell':>9s} "
              f"{'mean st':>8s} {'max st':>7s} {'class%':>7s} {'tsep rel':>9s} "
              f"{'/ours':>7s} {'ours/':>7s}")
        for name, r in res.items():
            if "subset" in r:
                # on the engine's own subset: against the reference where the subsets
                # overlap, else against engine (a) on the same cells
                sub = r["subset"]
                common = np.intersect1d(sub, idx)
                if common.size >= 8:
                    i_s, i_r = np.searchsorted(sub, common), np.searchsorted(idx, common)
                    agree, err = agreement(r["motion"][i_s], r["t_sep"][i_s],
                                           ref["motion"][i_r], ref["t_sep"][i_r])
                    name_ = name + f" (vs ref, {common.size})"
                else:
                    agree, err = agreement(r["motion"], r["t_sep"], res["taylor"]["motion"][sub],
                                           res["taylor"]["t_sep"][sub])
                    name_ = name + " (vs a)"
            else:
                agree, err = agreement(r["motion"][idx], r["t_sep"][idx], ref["motion"],
                                       ref["t_sep"])
                name_ = name
            ratio = r["wall"] / ours
            tag = "*" if r.get("extrap") else " "
            print(f"{name_:44s} {r['wall']:9.3f}{tag}{r.get('compile', 0.0):9.2f} "
                  f"{r['wall'] / N * 1e6:9.1f} {np.mean(r['n_steps']):8.1f} "
                  f"{np.max(r['n_steps']):7d} {100 * agree:7.2f} {err:9.1e} {ratio:7.2f} "
                  f"{(ours / r['wall']):7.3f}")
            rows.append((n, name, r["wall"], r.get("compile", 0.0), agree, err))
        print("(* extrapolated from a random subset; '/ours' = engine wall / engine (a) wall; "
              "'ours/' = (a)/engine)")
        if hy_key:
            hy = res[hy_key]
            same = np.mean(hy["motion"] == res["taylor"]["motion"])
            both = np.isfinite(hy["t_sep"]) & np.isfinite(res["taylor"]["t_sep"])
            terr = np.max(np.abs(hy["t_sep"][both] / res["taylor"]["t_sep"][both] - 1))
            nd = np.nonzero(hy["motion"] != res["taylor"]["motion"])[0]
            print(f"taylor vs {hy_key} on all {N} cells: classes {100 * same:.3f} % "
                  f"({nd.size} differ: {[tuple(cells[i][:2].round(3)) for i in nd[:6]]}), "
                  f"max t_sep rel {terr:.1e}; ratio taylor/heyoka = {ours / hy['wall']:.3f}")
        counts = np.bincount(res["taylor"]["motion"], minlength=3)
        for c in range(3):
            sel = res["taylor"]["motion"] == c
            if sel.any():
                print(f"  class {c} ({['no', 'fast', 'slow'][c]}): {counts[c]} cells, taylor "
                      f"steps mean {res['taylor']['n_steps'][sel].mean():.1f} max "
                      f"{res['taylor']['n_steps'][sel].max()}")
        sys.stdout.flush()
    for p in pools.values():
        p.terminate()
    return rows


if __name__ == "__main__":
    main()
