"""Design-gradient benchmark: the cost of one gradient of dE_max(inf) against one
forward solve, timed in one run on the same case against named baselines:

  (a) baseline: one forward solve, ``recovery_metrics(...).dE_max_final`` (jit, warm);
  (b) reverse mode: ``jax.grad`` w.r.t. the torque (3,) and w.r.t. (torque, A, B, C)
      (the Spacecraft pytree) with the library default (SolverOptions(adjoint=None):
      RecursiveCheckpointAdjoint with max_steps checkpoints, no recomputation in the
      backward pass); ratio to (a), the acceptance criterion is <= 4x; (b') the named
      baseline diffrax's own default, RecursiveCheckpointAdjoint() (log2(max_steps)
      checkpoints, O(n log n) recomputation);
  (c) forward mode: ``jax.jacfwd`` with ``SolverOptions(adjoint=diffrax.ForwardMode())``,
      same two argument sets; ratio to (a);
  (d) external baseline: central finite differences of dE_max(inf) for the 3 torque
      components with scipy solve_ivp DOP853 (rtol 1e-10, atol 1e-12), 6 solves, the
      same tail estimator written out in numpy; ratio (b) / (d), and the gradient
      agreement of (b), (c), (d);
  (e) (a)-(c) vmapped over a batch of 32 torques (|T| = 16 N m, alpha spread +-2.5 deg
      around the case), per lane;
  (f) wall time of ``flatspin optimize --magnitude 16 --quiet`` as a subprocess (fresh
      process: import and compile included) against its 60 s budget.

Case: paper craft A, B, C = 200, 300, 400 kg m^2, pure flat spin 5 rpm about +z, polar
torque |T| = 16 N m at alpha = -50.8 deg (T3 = 0), t_end = 200 s, float64.

Timings: compile (trace + lower + XLA compile, ``jit(...).lower().compile()``) is reported
separately; warm times are the median (and min) of ``--repeats`` calls of the compiled
function. No timing is asserted: machines are noisy (other processes may be running; the
load average is printed before and after).

Run:  .venv/bin/python experiments/bench_design.py [--quick] [--repeats 7] [--no-cli]
      [--out experiments/results/bench_design_cpu2.txt]
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from flatspin_jax.physics.units import PAPER_INERTIA, PAPER_SPIN_RPM, rpm_to_rad_s

A, B, C = PAPER_INERTIA
W0 = rpm_to_rad_s(PAPER_SPIN_RPM)  # [rad/s]
MAGNITUDE = 16.0  # [N m]
ALPHA_DEG = -50.8
T_END = 200.0  # [s]
BATCH = 32
CLI_BUDGET_S = 60.0
RTOL, ATOL = 1e-10, 1e-12  # the library's float64 defaults, also used for scipy
FD_STEP = 1e-3  # [N m] central-difference step (6e-5 of |T|): noise ~ rtol/h ~ 1e-6
NCORES = os.cpu_count() or 1
RESULTS = Path(__file__).resolve().parent / "results"

_LINES: list[str] = []


def log(line: str = "") -> None:
    """Print and keep the line for the results file."""
    print(line, flush=True)
    _LINES.append(line)


def case_torque(alpha_deg=ALPHA_DEG):
    a = math.radians(alpha_deg)
    return np.array([MAGNITUDE * math.cos(a), MAGNITUDE * math.sin(a), 0.0])


# -- scipy baseline (d) ----------------------------------------------------------------------


def scipy_dE_final(T, rtol=RTOL, atol=ATOL, tail_fraction=0.3, samples=768):
    """dE_max(inf) [N m] with DOP853 and the estimator of flatspin_jax.recovery.events written out:
    on the tail window, alpha_c = alpha + (m2 w3 - m3 w2) / (alpha w1), dE_c = (BC/2A)
    alpha_c^2, then the intercept of the least-squares line dE_c = dE_inf + c / w1^2."""
    from scipy.integrate import solve_ivp

    k1, k2, k3 = (C - B) / A, (C - A) / B, (B - A) / C
    m = (T[0] / A, T[1] / B, T[2] / C)

    def rhs(t, w):
        return [m[0] - k1 * w[1] * w[2], m[1] + k2 * w[0] * w[2], m[2] - k3 * w[0] * w[1]]

    sol = solve_ivp(rhs, (0.0, T_END), [0.0, 0.0, W0], method="DOP853", rtol=rtol,
                    atol=atol, dense_output=True)
    if sol.status != 0:
        raise RuntimeError(sol.message)
    tw = np.linspace(T_END * (1.0 - tail_fraction), T_END, samples)
    w1, w2, w3 = sol.sol(tw)
    dE = (B * (B - A) * w2**2 + C * (C - A) * w3**2) / (2.0 * A)
    alpha = np.sqrt(2.0 * A * dE / (B * C))
    alpha_c = alpha + (m[1] * w3 - m[2] * w2) / (alpha * w1)
    dE_c = (B * C / (2.0 * A)) * alpha_c**2
    x = 1.0 / w1**2
    xc = x - x.mean()
    slope = np.sum(xc * dE_c) / np.sum(xc**2)
    return float(dE_c.mean() - slope * x.mean()), sol.t.size - 1


def scipy_fd_gradient(T, h=FD_STEP):
    """Central differences of dE_max(inf) w.r.t. T1, T2, T3: 6 solves."""
    g = np.zeros(3)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        g[i] = (scipy_dE_final(T + e)[0] - scipy_dE_final(T - e)[0]) / (2.0 * h)
    return g


# -- timing ------------------------------------------------------------------------------------


def time_jit(fn, args, repeats):
    """Compile ``jax.jit(fn)`` for ``args`` (timed), then ``repeats`` warm calls."""
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))  # first call: allocations, not timed
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        walls.append(time.perf_counter() - t0)
    return dict(compile=compile_s, median=statistics.median(walls), min=min(walls), out=out,
                n=repeats)


def time_py(fn, repeats):
    walls, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
    return dict(compile=0.0, median=statistics.median(walls), min=min(walls), out=out,
                n=repeats)


def machine_info():
    import diffrax
    import jax
    import jaxlib

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f
                         if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else NCORES
    return (f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M UTC}; {model}; "
            f"os.cpu_count {NCORES}, usable {affinity}; python {platform.python_version()}, "
            f"jax {jax.__version__}, jaxlib {jaxlib.__version__}, diffrax "
            f"{diffrax.__version__}, devices {jax.devices()}, x64 "
            f"{jax.config.jax_enable_x64}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="3 warm repeats (2 for scipy), no CLI run unless --cli")
    ap.add_argument("--repeats", type=int, default=7, help="warm repeats (median; >= 5)")
    ap.add_argument("--scipy-repeats", type=int, default=5)
    ap.add_argument("--no-cli", action="store_true", help="skip (f)")
    ap.add_argument("--cli", action="store_true", help="run (f) even with --quick")
    ap.add_argument("--no-batch", action="store_true", help="skip (e)")
    ap.add_argument("--out", default=str(RESULTS / f"bench_design_cpu{NCORES}.txt"),
                    help="results file (default experiments/results/bench_design_cpuN.txt)")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeats, args.scipy_repeats = 3, 2
        args.no_cli = args.no_cli or not args.cli

    import diffrax
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import flatspin_jax as fs
    from flatspin_jax.recovery.events import recovery_metrics
    from flatspin_jax.recovery.simulate import SolverOptions

    log(f"bench_design: flatspin_jax {fs.__version__}; {machine_info()}")
    log(f"load average at start {os.getloadavg()} (other processes may share the cores)")
    log(f"case: A, B, C = {A:g}, {B:g}, {C:g} kg m^2, flat spin {PAPER_SPIN_RPM:g} rpm, "
        f"|T| = {MAGNITUDE:g} N m "
        f"at alpha = {ALPHA_DEG} deg, t_end = {T_END:g} s; warm repeats {args.repeats} "
        f"(median), scipy repeats {args.scipy_repeats}")

    craft = fs.Spacecraft(A, B, C)
    w0 = jnp.array([0.0, 0.0, W0])
    T = jnp.asarray(case_torque())
    forward_opts = SolverOptions(adjoint=diffrax.ForwardMode())

    def dE_final(torque, craft):
        return recovery_metrics(craft, w0, torque, t_end=T_END).dE_max_final

    # Baseline (b'): diffrax's default RecursiveCheckpointAdjoint keeps log2(max_steps) ~ 13
    # checkpoints, so its backward pass recomputes O(n log n) steps; the library default
    # keeps max_steps checkpoints (no recomputation).
    ckpt_opts = SolverOptions(adjoint=diffrax.RecursiveCheckpointAdjoint())

    def dE_final_ckpt(torque, craft):
        return recovery_metrics(craft, w0, torque, t_end=T_END,
                                options=ckpt_opts).dE_max_final

    def dE_final_fwd(torque, craft):
        return recovery_metrics(craft, w0, torque, t_end=T_END,
                                options=forward_opts).dE_max_final

    single = {
        "(a) forward dE_max_final": (dE_final, None),
        "(b) grad reverse wrt T (3)": (jax.grad(dE_final, argnums=0), "a"),
        "(b) grad reverse wrt T, A, B, C (6)": (jax.grad(dE_final, argnums=(0, 1)), "a"),
        "(b') grad reverse, diffrax default checkpoints, wrt T (3)": (
            jax.grad(dE_final_ckpt), "a"),
        "(c) jacfwd ForwardMode wrt T (3)": (jax.jacfwd(dE_final_fwd, argnums=0), "a"),
        "(c) jacfwd ForwardMode wrt T, A, B, C (6)": (
            jax.jacfwd(dE_final_fwd, argnums=(0, 1)), "a"),
    }
    res = {}
    for name, (fn, _) in single.items():
        res[name] = time_jit(fn, (T, craft), args.repeats)
        log(f"  timed {name}: compile {res[name]['compile']:.1f} s, warm median "
            f"{1e3 * res[name]['median']:.1f} ms")
    n_steps = int(recovery_metrics(craft, w0, T, t_end=T_END).n_steps)

    # (d) scipy central differences
    T_np = case_torque()
    fd_name = "(d) scipy DOP853 central FD wrt T (6 solves)"
    res[fd_name] = time_py(lambda: scipy_fd_gradient(T_np), args.scipy_repeats)
    res["(d') scipy DOP853 one solve"] = time_py(lambda: scipy_dE_final(T_np),
                                                 args.scipy_repeats)
    sp_value, sp_steps = scipy_dE_final(T_np)
    log(f"  timed (d): warm median {res[fd_name]['median']:.2f} s")

    # (e) batch of 32, per lane
    batch = {}
    if not args.no_batch:
        alphas = ALPHA_DEG + np.linspace(-2.5, 2.5, BATCH)
        Tb = jnp.asarray(np.stack([case_torque(a) for a in alphas]))
        for name, fn in {
            "(e) vmap forward": jax.vmap(dE_final, in_axes=(0, None)),
            "(e) vmap grad reverse wrt T": jax.vmap(jax.grad(dE_final), in_axes=(0, None)),
            "(e) vmap grad reverse wrt T, A, B, C": jax.vmap(
                jax.grad(dE_final, argnums=(0, 1)), in_axes=(0, None)),
            "(e) vmap jacfwd ForwardMode wrt T": jax.vmap(jax.jacfwd(dE_final_fwd),
                                                          in_axes=(0, None)),
        }.items():
            batch[name] = time_jit(fn, (Tb, craft), args.repeats)
            log(f"  timed {name}: compile {batch[name]['compile']:.1f} s, warm median "
                f"{1e3 * batch[name]['median']:.1f} ms")
        n_finite = int(np.sum(np.isfinite(np.asarray(batch["(e) vmap forward"]["out"]))))

    # (f) the CLI, a fresh process
    cli = None
    if not args.no_cli:
        exe = Path(sys.executable).parent / "flatspin"
        cmd = [str(exe), "optimize", "--magnitude", "16", "--quiet"]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        cli = dict(wall=time.perf_counter() - t0, rc=proc.returncode,
                   out=proc.stdout.strip().splitlines(), err=proc.stderr.strip()[-500:])
        log(f"  timed (f): {cli['wall']:.1f} s, rc {cli['rc']}")

    # -- report ------------------------------------------------------------------------------
    base = res["(a) forward dE_max_final"]["median"]
    g_rev = np.asarray(res["(b) grad reverse wrt T (3)"]["out"])
    g_fwd = np.asarray(res["(c) jacfwd ForwardMode wrt T (3)"]["out"])
    g_fd = res[fd_name]["out"]
    fd_wall = res[fd_name]["median"]
    v = float(res["(a) forward dE_max_final"]["out"])
    log()
    log(f"dE_max(inf) = {v:.8f} N m (scipy estimator {sp_value:.8f}); solver steps: diffrax "
        f"Dopri8 {n_steps}, scipy DOP853 {sp_steps}")
    log("d dE_max(inf) / dT [N m / N m]:")
    log("  reverse (b) " + " ".join(f"{x:+.9f}" for x in g_rev))
    log("  forward (c) " + " ".join(f"{x:+.9f}" for x in g_fwd))
    log("  scipy FD (d)" + " ".join(f"{x:+.9f}" for x in g_fd))
    scale = float(np.max(np.abs(g_rev)))
    log(f"  max |b - c| / max|b| = {np.max(np.abs(g_rev - g_fwd)) / scale:.1e}; "
        f"max |b - d| / max|b| = {np.max(np.abs(g_rev - g_fd)) / scale:.1e} "
        f"(FD step {FD_STEP:g} N m)")
    g6 = res["(b) grad reverse wrt T, A, B, C (6)"]["out"][1]
    log(f"  d/d(A, B, C) reverse = ({float(g6.A):+.6g}, {float(g6.B):+.6g}, "
        f"{float(g6.C):+.6g}) N m / kg m^2")
    log()
    hdr = (f"{'measurement':46s} {'compile s':>9s} {'median ms':>10s} {'min ms':>9s} "
           f"{'/ (a)':>7s} {'/ (d)':>7s}")
    log(hdr)
    log("-" * len(hdr))
    for name, r in res.items():
        log(f"{name:46s} {r['compile']:9.2f} {1e3 * r['median']:10.2f} {1e3 * r['min']:9.2f} "
            f"{r['median'] / base:7.2f} {r['median'] / fd_wall:7.3f}")
    if batch:
        bbase = batch["(e) vmap forward"]["median"]
        log()
        log(f"batch of {BATCH} (alpha {ALPHA_DEG - 2.5:g} to {ALPHA_DEG + 2.5:g} deg; "
            f"{n_finite}/{BATCH} lanes recover): per lane")
        hdr2 = (f"{'measurement':46s} {'compile s':>9s} {'ms/lane':>10s} {'min ms':>9s} "
                f"{'/ (e) fwd':>9s} {'/ (a)':>7s} {'/ (d)':>7s}")
        log(hdr2)
        log("-" * len(hdr2))
        for name, r in batch.items():
            lane, lane_min = r["median"] / BATCH, r["min"] / BATCH
            log(f"{name:46s} {r['compile']:9.2f} {1e3 * lane:10.2f} {1e3 * lane_min:9.2f} "
                f"{r['median'] / bbase:9.2f} {lane / base:7.2f} {lane / fd_wall:7.3f}")
    if cli is not None:
        log()
        log(f"(f) flatspin optimize --magnitude 16 --quiet (fresh process, compile included): "
            f"{cli['wall']:.1f} s wall, rc {cli['rc']}, {cli['wall'] / CLI_BUDGET_S:.2f} x "
            f"the {CLI_BUDGET_S:g} s budget")
        for line in cli["out"][-8:]:
            log(f"    | {line}")
        if cli["rc"] != 0:
            log(f"    stderr: {cli['err']}")
    log()
    rev = res["(b) grad reverse wrt T (3)"]["median"] / base
    rev6 = res["(b) grad reverse wrt T, A, B, C (6)"]["median"] / base
    log(f"summary: reverse gradient / forward solve = {rev:.2f} x (T), {rev6:.2f} x (T, A, B, C) "
        f"[criterion <= 4 x: {'met' if max(rev, rev6) <= 4 else 'NOT met'}]; forward mode "
        f"{res['(c) jacfwd ForwardMode wrt T (3)']['median'] / base:.2f} x (3 tangents), "
        f"{res['(c) jacfwd ForwardMode wrt T, A, B, C (6)']['median'] / base:.2f} x (6); "
        f"reverse gradient / scipy FD = "
        f"{res['(b) grad reverse wrt T (3)']['median'] / fd_wall:.3f}")
    log("('/ (a)' = median / forward median (a); '/ (d)' = median / scipy-FD median (d); "
        "per lane = batch median / 32)")
    log(f"load average at end {os.getloadavg()}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(_LINES) + "\n")
    print(f"written {out}")


if __name__ == "__main__":
    main()
