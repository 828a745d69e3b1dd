"""Benchmark: the Monte-Carlo of one thruster direction (design/monte_carlo.py) on the batch
engine against vmapped diffrax doing the same work, in one run.

Work: N samples (default 10^4) of inertia (+-5 %), nutation amplitude and phase, thrust
error (2 %) and misalignment (0.5 deg) for the design job's recommended direction on the
paper craft; per sample the class and dE_max(inf) by the converged horizon rule
(recovery/converge.py). Engine: :func:`flatspin_jax.design.monte_carlo.monte_carlo` (Taylor
lanes, ``batch.taylor.residual_batch``), timed cold (compile included) and warm at its
default per-sample tolerance (``MC_RTOL``, 1e-2), and warm at the baseline's (1e-3): the
ratio is taken at the same tolerance. Baseline: ``recovery.converge.evaluate_converged``
(vmapped diffrax, 32-lane chunks, rtol 1e-3) on a random subset of ``--subset`` samples,
extrapolated to N. The two agree on the subset: the class, and dE_max(inf) within the sum
of the two bounds.

    python experiments/bench_monte_carlo.py [--n 10000] [--subset 64] [--out FILE]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import flatspin_jax as fs  # noqa: E402
from flatspin_jax.design.monte_carlo import (  # noqa: E402
    MC_RTOL,
    MonteCarloSpec,
    monte_carlo,
    monte_carlo_samples,
    sample_torques,
)
from flatspin_jax.recovery.classify import FAST_RECOVERY  # noqa: E402
from flatspin_jax.recovery.converge import evaluate_converged  # noqa: E402

POS, FORCE = (0.0, 0.0, 0.8), 20.0
# The design job's recommendation: T = r x F d = (10.07, -12.43, 0) N m, alpha = -51 deg.
DIRECTION = (-0.77715, -0.62932, 0.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--subset", type=int, default=64)
    ap.add_argument("--out", default=None, help="also write the report to this file")
    a = ap.parse_args(argv)
    lines = []

    def say(s=""):
        print(s, flush=True)
        lines.append(s)

    craft = fs.Spacecraft(200.0, 300.0, 400.0)
    H0 = 400.0 * 5.0 * np.pi / 30.0
    say(f"Monte-Carlo benchmark, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}, "
        f"jax {jax.__version__}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    t = time.perf_counter()
    s = monte_carlo_samples(craft, MonteCarloSpec(n=a.n), H0=H0)
    say(f"samples: {a.n} in {time.perf_counter() - t:.2f} s")
    t = time.perf_counter()
    cold = monte_carlo(s, POS, FORCE, DIRECTION)
    t_cold = time.perf_counter() - t
    t = time.perf_counter()
    warm = monte_carlo(s, POS, FORCE, DIRECTION)
    t_warm = time.perf_counter() - t
    say(f"engine  cold {t_cold:7.2f} s   warm {t_warm:7.2f} s   ({1e3 * t_warm / a.n:.3f} ms "
        f"per sample warm; rtol {MC_RTOL:g}, the default)")
    t = time.perf_counter()
    tight = monte_carlo(s, POS, FORCE, DIRECTION, rtol=1e-3)
    t_tight = time.perf_counter() - t
    say(f"engine  warm {t_tight:7.2f} s at rtol 1e-3 (the baseline's); largest change of a "
        f"sample's dE by the default: {np.nanmax(np.abs(warm.dE - tight.dE)):.2e} N m")
    j = warm.to_json()
    say(f"  P(fast) {j['p_fast']:.4f} {j['p_fast_interval']}, dE mean {j['dE_mean']:.4f}, "
        f"p95 {j['dE_p95']:.4f}, worst {j['dE_worst']:.4f} N m, converged "
        f"{j['converged_fraction']:.4f}")
    assert np.array_equal(cold.motion, warm.motion)

    rng = np.random.default_rng(1)
    idx = np.sort(rng.choice(a.n, size=min(a.subset, a.n), replace=False))
    T = sample_torques(POS, FORCE, DIRECTION, s)[idx]
    t = time.perf_counter()
    evaluate_converged(s.inertia[idx[:32]], s.omega0[idx[:32]], T[:32])  # compile
    t_c = time.perf_counter() - t
    t = time.perf_counter()
    ref = evaluate_converged(s.inertia[idx], s.omega0[idx], T)
    t_ref = time.perf_counter() - t
    per = t_ref / len(idx)
    say(f"diffrax evaluate_converged: {len(idx)} samples {t_ref:.2f} s (first chunk with "
        f"compile {t_c:.2f} s) -> {per * a.n:.1f} s for {a.n} (extrapolated)")
    say(f"ratio diffrax / engine (warm, both at rtol 1e-3): {per * a.n / t_tight:.0f}x "
        f"(against the default {per * a.n / t_warm:.0f}x); target engine <= 10 s: "
        f"{'met' if t_warm <= 10 else 'NOT met'} warm, {'met' if t_cold <= 10 else 'not met'} "
        "cold")
    m = ref.evaluation.metrics
    fast_ref = np.asarray(m.recovered) & (np.asarray(ref.evaluation.code) == FAST_RECOVERY)
    agree = np.mean((tight.motion[idx] == FAST_RECOVERY) == fast_ref)
    rec = np.isfinite(tight.dE[idx]) & np.isfinite(m.dE_max_final)
    err = np.abs(tight.dE[idx][rec] - m.dE_max_final[rec])
    say(f"agreement on the subset: fast/not fast {100 * agree:.1f} %, max |dE engine - dE "
        f"diffrax| {err.max():.2e} N m, max relative {np.max(err / m.dE_max_final[rec]):.2e}")
    if a.out:
        with open(a.out, "w") as fh:
            fh.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
