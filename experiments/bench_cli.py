"""Wall time of the ``flatspin`` command, cold and warm, with a trace / lower / compile /
rest breakdown. A script, not a test: ``python experiments/bench_cli.py [--quick]``.

Each case runs in a fresh subprocess (the way a user runs the command), with
``XDG_CACHE_HOME`` pointing at a folder of this run: "cold" starts from an empty cache
folder, "warm" reuses the folder a previous case filled. Cases (targets on 2 cores):

* ``flatspin design`` (defaults) cold (<= 30 s) and warm (<= 10 s);
* ``flatspin optimize --magnitude 16`` cold (<= 15 s);
* ``flatspin simulate --torque 10 -10`` warm (<= 3 s);
* ``flatspin plan`` on the built-in papers' craft (cold and warm) and on each craft file
  of ``experiments/crafts/`` (cold), <= 60 s each; the plan's own stage times (constant,
  duty, synchronous, figure) are printed beside them.

``--cases design optimize simulate plan`` picks the groups to run (default all).

How the breakdown is measured: the child registers a ``jax.monitoring`` time-span
listener before running ``flatspin_jax.cli.main`` and records the spans of JAX's own
events, ``/jax/core/compile/jaxpr_trace_duration`` (tracing Python to a jaxpr),
``.../jaxpr_to_mlir_module_duration`` (lowering) and ``.../backend_compile_duration``
(XLA compilation, or loading it from the persistent cache on a hit; the load alone is
``/jax/compilation_cache/cache_retrieval_time_sec``), with the program store's loads of
its kept executables (``programs.EXECUTABLE_LOAD_EVENT``) counted as cache hits. Spans
of one kind can nest (a jit traced inside another's trace), so each column is the length
of the union of its spans, not their sum (across threads too: ``flatspin design`` runs
two, so one thread's tracing may overlap the other's compilation, the columns then add
up to more than the wall time and "rest" may come out negative). "rest" = wall - import
- trace - lower - compile: running the compiled programs plus Python. "import" is the
time to import jax and the package. The load of the machine (``os.getloadavg``) is
printed beside every case: the machine may be shared.

Writes the table to ``experiments/results/bench_cli_cpu2.txt`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# The child: listeners first, then the command; the spans go to a JSON file.
CHILD = r"""
import json, os, sys, time
t0 = time.perf_counter()
import jax
from jax import monitoring
spans = {}
def on_span(event, start, end, **kw):
    spans.setdefault(event, []).append((start, end))
monitoring.register_event_time_span_listener(on_span)
durations = {}
def on_duration(event, secs, **kw):
    durations[event] = durations.get(event, 0.0) + secs
monitoring.register_event_duration_secs_listener(on_duration)
counts = {}
def on_event(event, **kw):
    counts[event] = counts.get(event, 0) + 1
monitoring.register_event_listener(on_event)
import flatspin_jax.cli as cli
t_import = time.perf_counter() - t0
rc = cli.main(sys.argv[2:])
wall = time.perf_counter() - t0
def union(iv):
    total, end = 0.0, -1e300
    for a, b in sorted(iv):
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return total
from flatspin_jax.programs import EXECUTABLE_LOAD_EVENT
exe = spans.get(EXECUTABLE_LOAD_EVENT, [])  # the program store's own executables
out = {"rc": rc, "wall": wall, "import": t_import,
       "trace": union(spans.get("/jax/core/compile/jaxpr_trace_duration", [])),
       "lower": union(spans.get("/jax/core/compile/jaxpr_to_mlir_module_duration", [])),
       "compile": union(spans.get("/jax/core/compile/backend_compile_duration", []) + exe),
       "cache_load": durations.get("/jax/compilation_cache/cache_retrieval_time_sec", 0.0)
                     + sum(b - a for a, b in exe),
       "n_compile": len(spans.get("/jax/core/compile/backend_compile_duration", [])) + len(exe),
       "cache_hits": counts.get("/jax/compilation_cache/cache_hits", 0) + len(exe),
       "cache_misses": counts.get("/jax/compilation_cache/cache_misses", 0)}
json.dump(out, open(sys.argv[1], "w"))
sys.exit(rc)
"""


def run_case(argv, cache_home, out_dir):
    """Run ``flatspin argv`` in a fresh process; returns the child's measurements."""
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as fh:
        stats = fh.name
    env = {k: v for k, v in os.environ.items() if k != "FLATSPIN_NO_CACHE"}
    env["XDG_CACHE_HOME"] = cache_home
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", CHILD, stats, *argv], cwd=out_dir, env=env,
                          capture_output=True, text=True)
    outer = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"flatspin {' '.join(argv)} failed:\n{proc.stderr[-3000:]}")
    with open(stats) as fh:
        r = json.load(fh)
    os.unlink(stats)
    r["process"] = outer
    r["load_before"] = load
    r["load_after"] = os.getloadavg()[0]
    return r


def machine_speed() -> dict:
    """Seconds of two fixed workloads on this machine, the best of three, printed above the
    table so that tables taken on different machines can be compared (these machines are
    shared and differ: a machine that takes 3x as long here takes about 3x as long for
    every case): a pure-Python loop of 10^7 additions (the interpreter: tracing, the
    job's own Python) and 20 numpy float64 multiply-adds over 10^6 elements (the FPU and
    memory)."""
    import numpy as np

    def best(f):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            f()
            times.append(time.perf_counter() - t0)
        return min(times)

    def python_loop():
        s = 0
        for i in range(10_000_000):
            s += i

    x = np.linspace(0.0, 1.0, 1_000_000)

    def numpy_fma():
        y = np.zeros_like(x)
        for _ in range(20):
            y = y * x + x

    return {"python_loop_s": best(python_loop), "numpy_s": best(numpy_fma)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", help="table file (default experiments/results/"
                                  "bench_cli_cpu2.txt, or bench_cli_<cases>_cpu2.txt for a "
                                  "subset of --cases)")
    ap.add_argument("--quick", action="store_true",
                    help="design without the Pareto front (config pareto: false)")
    ap.add_argument("--cases", nargs="+", default=["design", "optimize", "simulate", "plan"],
                    choices=["design", "optimize", "simulate", "plan"])
    args = ap.parse_args(argv)
    if args.out is None:
        tag = "" if len(args.cases) == 4 else "_" + "_".join(args.cases)
        args.out = os.path.join(HERE, "results", f"bench_cli{tag}_cpu2.txt")
    work = tempfile.mkdtemp(prefix="bench_cli_")
    cache = os.path.join(work, "cache")
    design = ["design", "--out", os.path.join(work, "design"), "--json"]
    if args.quick:
        cfg = os.path.join(work, "quick.json")
        with open(cfg, "w") as fh:
            json.dump({"pareto": False}, fh)
        design += ["--config", cfg]
    cases = [
        # (label, argv, empty the cache first, target [s])
        ("design cold", design, True, 30.0),
        ("design warm", design, False, 10.0),
        ("optimize --magnitude 16 cold", ["optimize", "--magnitude", "16", "--json"], True,
         15.0),
        ("simulate --torque 10 -10 warm", ["simulate", "--torque", "10", "-10", "--json"],
         False, 3.0),
    ]
    crafts = sorted(f for f in os.listdir(os.path.join(HERE, "crafts")) if f.endswith(".json"))
    plan = ["plan", "--out", os.path.join(work, "plan0"), "--json"]
    cases += [("plan cold", plan, True, 60.0), ("plan warm", plan, False, 60.0)]
    cases += [(f"plan {c} cold", ["plan", "--craft", os.path.join(HERE, "crafts", c), "--out",
                                  os.path.join(work, f"plan{k + 1}"), "--json"], True, 60.0)
              for k, c in enumerate(crafts)]
    cases = [c for c in cases if c[0].split()[0] in args.cases]
    speed = machine_speed()
    rows = []
    home = None
    for label, cmd, cold, target in cases:
        if cold:  # an empty cache folder; the warm case after it reuses it
            home = os.path.join(cache, f"case{len(rows)}")
        elif label.startswith("simulate"):  # warm: its own folder, filled by one run first
            home = os.path.join(cache, f"case{len(rows)}")
            run_case(cmd, home, work)
        r = run_case(cmd, home, work)
        if cmd[0] == "plan":
            with open(os.path.join(cmd[cmd.index("--out") + 1], "plan.json")) as fh:
                r["stages"] = json.load(fh)["timing_s"]
        rows.append((label, target, r))
        print(f"{label:32s} {r['wall']:7.1f} s (target {target:g} s), load "
              f"{r['load_before']:.2f}->{r['load_after']:.2f}", flush=True)
    head = (f"{'case':32s} {'wall':>6s} {'target':>6s} {'met':>4s} {'import':>6s} "
            f"{'trace':>6s} {'lower':>6s} {'compile':>7s} {'(load)':>6s} {'rest':>6s} "
            f"{'n_comp':>6s} {'hits':>5s} {'load1':>5s}")
    lines = [f"flatspin CLI timings, {os.cpu_count()} CPUs visible, "
             f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}"
             + (" (design without the Pareto front)" if args.quick else ""),
             f"machine: Python loop of 10^7 additions {speed['python_loop_s']:.2f} s, numpy "
             f"20 multiply-adds over 10^6 float64 {speed['numpy_s']:.3f} s (best of 3; "
             "compare tables of different machines by these)",
             "seconds; compile includes loading from the persistent cache (load); rest = "
             "wall - import - trace - lower - compile; load1 = 1-min load average before",
             "(flatspin design runs two threads: one thread's tracing overlaps the other's "
             "compilation, so its columns may add up to more than the wall time and rest "
             "may be negative)",
             head]
    for label, target, r in rows:
        rest = r["wall"] - r["import"] - r["trace"] - r["lower"] - r["compile"]
        met = "yes" if r["wall"] <= target else "no"
        lines.append(
            f"{label:32s} {r['wall']:6.1f} {target:6.1f} {met:>4s} "
            f"{r['import']:6.1f} {r['trace']:6.1f} {r['lower']:6.1f} {r['compile']:7.1f} "
            f"{r['cache_load']:6.1f} {rest:6.1f} {r['n_compile']:6d} {r['cache_hits']:5d} "
            f"{r['load_before']:5.2f}")
        if "stages" in r:
            lines.append(f"{'':32s} stages: " + ", ".join(
                f"{k[:-2]} {v:.1f} s" for k, v in r["stages"].items()))
    text = "\n".join(lines) + "\n"
    print(text)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as fh:
        fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
