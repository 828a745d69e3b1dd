"""Child process of tests/test_sweep.py: run_sweep on an n x n paper-craft grid with the
devices the environment gives (XLA_FLAGS=--xla_force_host_platform_device_count=4) and save
the results. Usage: python tests/sweep_child.py OUT.npz [n] [chunk_size] [OUT_DIR [DELAY]]:
with OUT_DIR the sweep writes its folder there, sleeping DELAY seconds [s] before each chunk
(so that a test can kill it, or start a second run, while it holds the folder)."""

import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import flatspin_jax.batch.sweep as sweep  # noqa: E402
from flatspin_jax.batch.sweep import run_sweep  # noqa: E402
from flatspin_jax.physics.body import Spacecraft  # noqa: E402
from flatspin_jax.physics.states import flat_spin  # noqa: E402


def grid(n):
    T1, T2 = np.meshgrid(np.linspace(1.0, 40.0, n), np.linspace(-40.0, 40.0, n), indexing="ij")
    return np.stack([T1.ravel(), T2.ravel(), np.zeros(T1.size)], axis=1)


def main():
    path = sys.argv[1]
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 12
    chunk = int(sys.argv[3]) if len(sys.argv) > 3 else 32
    out_dir = sys.argv[4] if len(sys.argv) > 4 else None
    delay = float(sys.argv[5]) if len(sys.argv) > 5 else 0.0
    if delay > 0:
        engine = sweep.classify_batch

        def slow(*args, **kw):
            time.sleep(delay)
            return engine(*args, **kw)

        sweep.classify_batch = slow
    r = run_sweep(Spacecraft(200.0, 300.0, 400.0), flat_spin(spin_rpm=5.0), grid(n),
                  chunk_size=chunk, out_dir=out_dir)
    np.savez(path, motion=r.motion, t_sep=r.t_sep, t_first_min_w1=r.t_first_min_w1,
             n_steps=r.n_steps, ok=r.ok, n_devices=len(jax.local_devices()),
             platform=jax.local_devices()[0].platform, compile_s=r.compile_s,
             elapsed_s=r.elapsed_s, chunk_size=r.settings["chunk_size"])


if __name__ == "__main__":
    main()
