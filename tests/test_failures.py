"""Bad input and edge cases of the batch engine, the sweep folder and the event gradients:
each ends in a ValueError / RuntimeError naming the value, or in an explicit flag in the
result (``unfinished``, ``ok`` False, NaN with a NaN gradient), never in a traceback or a
number presented as valid.

Every engine call with a step budget has 256 cells (the 16 x 16 paper-craft grid, or a list
padded to 256 by :mod:`flatspin_jax.batch.zonemap`) and ``max_steps=50``, so that lane loop
compiles once for the file. 50 steps: the fast recoveries of this grid cross within ~30
steps, the slow ones and the no-recovery cells need hundreds (measured: at most 942 on the
default budget), so the budget cuts off a mix of cells while leaving classes elsewhere.
"""

from __future__ import annotations

import csv
import json
import math
import os
import socket
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import PAPER_INERTIA, euler_rhs, reference_events
from scipy.integrate import solve_ivp

from flatspin_jax import cli
from flatspin_jax.app.design_job import DesignConfig
from flatspin_jax.batch import zonemap
from flatspin_jax.batch.sweep import run_sweep
from flatspin_jax.batch.taylor import classify_batch, half_plane
from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.physics.states import explicit_state, flat_spin
from flatspin_jax.recovery.classify import MOTION_NAMES, UNFINISHED
from flatspin_jax.recovery.events import recovery_metrics

CRAFT = Spacecraft(*PAPER_INERTIA)
W0 = np.asarray(flat_spin(spin_rpm=5.0))
BUDGET = 50


def _grid16():
    T1, T2 = np.meshgrid(np.linspace(1.0, 40.0, 16), np.linspace(-40.0, 40.0, 16),
                         indexing="ij")
    return np.stack([T1.ravel(), T2.ravel(), np.zeros(T1.size)], axis=1)


G16 = _grid16()


@pytest.fixture(scope="module")
def full():
    """The 16 x 16 grid on the default step budget (nothing unfinished)."""
    return classify_batch(CRAFT, W0, G16)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A finished sweep folder of the grid on the 50-step budget."""
    out = tmp_path_factory.mktemp("sweep")
    r = run_sweep(CRAFT, W0, G16, out_dir=out, max_steps=BUDGET)
    return out, r


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _write_lock(out, pid, host=None):
    with open(os.path.join(out, "sweep.lock"), "w") as f:
        json.dump({"host": host or socket.gethostname(), "pid": pid, "settings_hash": "x"}, f)


# -- the table ---------------------------------------------------------------------------------
# Each case: (id, action(ctx) -> result, expected) with expected either
# ("raises", exception type, regex the message must match) or ("flag", check(result, ctx)).


def _unfinished_batch(ctx):
    return classify_batch(CRAFT, W0, G16, max_steps=BUDGET)


def _check_unfinished_batch(r, ctx):
    full = ctx["full"]
    cut = ~r.ok
    assert 0 < cut.sum() < G16.shape[0]  # a real mix
    assert np.all(r.motion[cut] == UNFINISHED) and np.all(np.isnan(r.t_sep[cut]))
    assert np.all(r.n_steps[cut] == BUDGET)
    # The cells that finished have the class and crossing of the full-budget run.
    np.testing.assert_array_equal(r.motion[~cut], full.motion[~cut])
    np.testing.assert_array_equal(r.t_sep[~cut], full.t_sep[~cut])


def _check_unfinished_zones(z, ctx):
    cut = ~z.ok
    assert cut.any()
    assert [z.names()[i] for i in np.nonzero(cut)[0]] == ["unfinished"] * int(cut.sum())
    assert z.counts()["unfinished"] == int(cut.sum())
    assert sum(z.counts().values()) == G16.shape[0]  # counted once, apart from the zones


def _check_unfinished_folder(r, ctx):
    out, res = ctx["folder"]
    cut = ~res.ok
    assert cut.any() and res.counts()["unfinished"] == int(cut.sum())
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [row["motion"] == "unfinished" for row in rows] == cut.tolist()
    assert [row["ok"] for row in rows] == ["0" if c else "1" for c in cut]
    s = json.loads((out / "settings.json").read_text())
    assert s["n_unfinished"] == int(cut.sum()) and s["counts"]["unfinished"] == int(cut.sum())
    assert s["max_steps"] == BUDGET


def _resume(ctx, **kw):
    out, _ = ctx["folder"]
    return run_sweep(CRAFT, W0, G16, out_dir=out, max_steps=kw.pop("max_steps", BUDGET), **kw)


def _stale_lock(ctx):
    out, _ = ctx["folder"]
    _write_lock(out, _dead_pid())
    return _resume(ctx)


def _check_stale_taken(r, ctx):
    out, res = ctx["folder"]
    assert r.n_computed == 0 and not (out / "sweep.lock").exists()
    np.testing.assert_array_equal(r.motion, res.motion)


def _live_lock(ctx, host=None):
    out, _ = ctx["folder"]
    _write_lock(out, os.getppid(), host)  # the test runner's parent: alive
    try:
        return _resume(ctx)
    finally:
        os.remove(out / "sweep.lock")


def _damaged_settings(ctx):
    out, _ = ctx["folder"]
    (out / "settings.json").write_text('{"craft": {"A": 2')  # truncated
    return _resume(ctx)


def _check_resumed(r, ctx):
    _, res = ctx["folder"]
    assert r.n_computed == 0
    np.testing.assert_array_equal(r.motion, res.motion)
    json.loads((ctx["folder"][0] / "settings.json").read_text())  # rewritten, valid


def _mirror_points(ctx):
    pts = np.array([[-10.0, -10.0], [10.0, 10.0], [-10.0, 10.0], [10.0, -10.0],
                    [-5.0, 0.0], [5.0, 0.0], [-20.0, 0.0], [20.0, 0.0], [-0.0, 12.0]])
    return zonemap.classify_points(CRAFT, W0, pts)


def _check_mirror(z, ctx):
    names = z.names()
    # (T1, T2) and (-T1, -T2) from a flat spin: the same zone, motion and crossing.
    for i in (0, 2, 4, 6):
        assert names[i] == names[i + 1], (z.torques[i], names[i], names[i + 1])
        assert z.motion[i] == z.motion[i + 1]
        np.testing.assert_array_equal(z.t_sep[i], z.t_sep[i + 1])  # NaN == NaN here
    assert names[:4] == ["no_recovery_divergent"] * 2 + ["fast_recovery"] * 2
    assert names[4:8] == ["no_recovery_periodic"] * 2 + ["fast_recovery"] * 2
    assert names[8] == "no_recovery_periodic"  # -0.0 is on the T2 axis, not mirrored


def _assert(ok):
    assert ok


TABLE = [
    ("nan torque", lambda c: classify_batch(CRAFT, W0, [[1.0, 0, 0], [math.nan, 0, 0]]),
     ("raises", ValueError, r"torques must be finite, got nan at row 1")),
    ("inf state", lambda c: classify_batch(CRAFT, [0.0, 0.0, math.inf], G16[:4]),
     ("raises", ValueError, r"omega0 must be finite, got inf")),
    ("nan inertia", lambda c: classify_batch(Spacecraft(200.0, math.nan, 400.0), W0, G16[:4]),
     ("raises", ValueError, r"inertia.*finite, got nan")),
    ("zero budget", lambda c: classify_batch(CRAFT, W0, G16[:4], max_steps=0),
     ("raises", ValueError, r"max_steps must be an int.*got 0")),
    ("float budget", lambda c: run_sweep(CRAFT, W0, G16[:4], max_steps=2.5),
     ("raises", ValueError, r"max_steps must be an int.*got 2.5")),
    ("budget spent: batch", _unfinished_batch, ("flag", _check_unfinished_batch)),
    ("budget spent: zones",
     lambda c: zonemap.classify_points(CRAFT, W0, G16, max_steps=BUDGET),
     ("flag", _check_unfinished_zones)),
    ("budget spent: csv/json", lambda c: None, ("flag", _check_unfinished_folder)),
    ("grid too large", lambda c: zonemap.torque_grid((1.0, 40.0), (-40.0, 40.0), 10**5, 10**5),
     ("raises", ValueError, r"grid 100000 x 100000: 10,000,000,000 cells would need about "
                            r"3725\.3 GiB")),
    ("list too large", lambda c: zonemap.classify_points(
        CRAFT, W0, np.broadcast_to([1.0, 1.0], (11_000_000, 2))),
     ("raises", ValueError, r"11000000 torques: 11,000,000 cells would need about 4\.1 GiB")),
    ("T1 < 0 mirrored", _mirror_points, ("flag", _check_mirror)),
    ("settings differ: t_end", lambda c: _resume(c, t_end=150.0),
     ("raises", ValueError, r"t_end: 200\.0 in the folder vs 150\.0 now")),
    ("settings differ: budget", lambda c: _resume(c, max_steps=60),
     ("raises", ValueError, r"max_steps: 50 in the folder vs 60 now")),
    ("folder in use", _live_lock,
     ("raises", RuntimeError, rf"out_dir '.*sweep\d*' is in use by another sweep \(pid "
                              rf"{os.getppid()} ")),
    ("folder in use, other host", lambda c: _live_lock(c, host="elsewhere"),
     ("raises", RuntimeError, r"in use by another sweep .* on host 'elsewhere'")),
    ("stale lock of a dead pid", _stale_lock, ("flag", _check_stale_taken)),
    ("damaged settings.json", _damaged_settings, ("flag", _check_resumed)),
    # -- the Python API: types, finiteness and representable magnitudes, before any work --
    ("DesignConfig force_n=True", lambda c: DesignConfig(force_n=True),
     ("raises", ValueError, r"force_n must be a number, got True \(bool\)")),
    ("DesignConfig spin_rpm=True", lambda c: DesignConfig(spin_rpm=True),
     ("raises", ValueError, r"spin_rpm must be a number, got True")),
    ("DesignConfig cone_deg='30'", lambda c: DesignConfig(cone_deg="30"),
     ("raises", ValueError, r"cone_deg must be a number, got '30' \(str\)")),
    ("DesignConfig cone_deg=None", lambda c: DesignConfig(cone_deg=None),
     ("raises", ValueError, r"cone_deg must be a number, got None")),
    ("DesignConfig inertia=5", lambda c: DesignConfig(inertia=5),
     ("raises", ValueError, r"inertia needs 3 finite numbers, got 5")),
    ("DesignConfig inertia with a bool", lambda c: DesignConfig(inertia=(200.0, True, 400.0)),
     ("raises", ValueError, r"inertia needs 3 finite numbers, got \(200\.0, True, 400\.0\)")),
    ("DesignConfig position nan", lambda c: DesignConfig(position_m=(0.0, 0.0, math.nan)),
     ("raises", ValueError, r"position_m needs 3 finite numbers")),
    ("DesignConfig t_end inf", lambda c: DesignConfig(t_end_s=math.inf),
     ("raises", ValueError, r"t_end_s must be finite, got inf")),
    ("DesignConfig robust_samples=True", lambda c: DesignConfig(robust_samples=True),
     ("raises", ValueError, r"robust_samples must be an integer, got True")),
    ("DesignConfig robust_samples=2.5", lambda c: DesignConfig(robust_samples=2.5),
     ("raises", ValueError, r"robust_samples must be an integer, got 2\.5")),
    ("DesignConfig landscape_n=True", lambda c: DesignConfig(landscape_n=True),
     ("raises", ValueError, r"landscape_n must be an integer, got True")),
    ("DesignConfig seed=-1", lambda c: DesignConfig(seed=-1),
     ("raises", ValueError, r"seed must be an integer >= 0, got -1")),
    ("DesignConfig pareto=1", lambda c: DesignConfig(pareto=1),
     ("raises", ValueError, r"pareto must be true or false, got 1")),
    ("DesignConfig zero direction", lambda c: DesignConfig(nominal_direction=(0, 0, 0)),
     ("raises", ValueError, r"nominal_direction is the zero vector")),
    ("DesignConfig numpy numbers accepted",
     lambda c: DesignConfig(force_n=np.float64(20.0), robust_samples=np.int64(4)),
     ("flag", lambda cfg, c: _assert(cfg.robust_samples == 4 and cfg.force_n == 20.0))),
    ("Spacecraft 1e300", lambda c: Spacecraft(1e300, 2e300, 2.5e300),
     ("raises", ValueError, r"inertia A = 1e\+300 kg m\^2 is outside the range "
                            r"\[1\.2e-77, 1\.2e\+77\]")),
    ("Spacecraft 1e-300", lambda c: Spacecraft(1e-300, 2e-300, 2.5e-300),
     ("raises", ValueError, r"inertia A = 1e-300 kg m\^2 is outside the range")),
    ("Spacecraft float32 1e10", lambda c: Spacecraft(*np.float32([1e10, 2e10, 2.5e10])),
     ("raises", ValueError, r"inertia A = .* outside the range \[3\.3e-10, 4\.3e\+09\] "
                            r"that float32 can carry")),
    ("Spacecraft bool", lambda c: Spacecraft(True, 300.0, 400.0),
     ("raises", ValueError, r"inertia must be a real number .* got True")),
    ("flat_spin spin_rpm=True", lambda c: flat_spin(spin_rpm=True),
     ("raises", ValueError, r"spin_rpm must be a number, got True")),
    ("flat_spin spin_rpm='5'", lambda c: flat_spin(spin_rpm="5"),
     ("raises", ValueError, r"spin_rpm must be a number, got '5'")),
    ("explicit_state bools", lambda c: explicit_state([True, False, True]),
     ("raises", ValueError, r"omega0 must be three numbers \[rad/s\], got \[True, False, True\]")),
]


# -- the command line: every bad input is one line on stderr, exit 2, before any work -------
# Each case: (id, argv with {tmp} for a fresh folder, files {name: text} to write there,
# the text that the one stderr line must contain). None of them may start a solve: the
# refusals come from argument, path and magnitude checks (cli.py) that run first.

CLI_TABLE = [
    # Torques too small for the solver (cli.NOISE_FACTOR) or absurdly large (cli.MU_MAX).
    ("simulate 1e-12 N m is noise", ["simulate", "--torque", "1e-12", "0"], {},
     "--torque (1e-12, 0, 0) N m: too small to resolve"),
    ("simulate 1e-7 N m is noise", ["simulate", "--torque", "1e-7", "0"], {},
     "too small to resolve"),
    ("simulate zero torque, pure spin", ["simulate", "--torque", "0", "0"], {},
     "mu Omega0 t_end = 0 of Omega0"),
    ("simulate 1e9 N m", ["simulate", "--torque", "1e9", "0"], {}, "= 1.82e+07 is above 1e+06"),
    ("simulate 1e308 N m", ["simulate", "--torque", "1e308", "-10"], {}, "1.82e+306"),
    ("simulate T3 huge", ["simulate", "--torque", "1", "1", "1e12"], {}, "is above 1e+06"),
    ("simulate t_end 1e6", ["simulate", "--torque", "10", "-10", "--t-end", "1e6"], {},
     "--t-end 1e+06 s: above 3125 s one solve needs more than 2,000,000 steps"),
    # Output paths, checked before the work.
    ("simulate --plot missing folder", ["simulate", "--torque", "10", "-10", "--plot",
                                        "{tmp}/no/such/f.png"], {}, "does not exist"),
    ("simulate --plot is a folder", ["simulate", "--torque", "10", "-10", "--plot", "{tmp}"],
     {}, "is a folder, not a file name"),
    ("simulate --plot unknown format", ["simulate", "--torque", "10", "-10", "--plot",
                                        "{tmp}/f.xyz"], {}, "unknown figure format '.xyz'"),
    ("simulate --plot under a file", ["simulate", "--torque", "10", "-10", "--plot",
                                      "{tmp}/afile/f.png"], {"afile": ""}, "does not exist"),
    ("optimize --plot missing folder", ["optimize", "--plot", "{tmp}/no/f.png"], {},
     "does not exist"),
    ("optimize --magnitude 1e9", ["optimize", "--magnitude", "1e9"], {},
     "--magnitude 1e+09 N m: normalised torque"),
    ("design --out is a file", ["design", "--out", "{tmp}/afile"], {"afile": ""},
     "is a file, not a folder"),
    ("design --out under a file", ["design", "--out", "{tmp}/afile/sub"], {"afile": ""},
     "cannot create the folder"),
    ("design --out read-only (procfs)", ["design", "--out", "/proc/flatspin_out"], {},
     "cannot create the folder"),
    ("reproduce --out is a file", ["reproduce", "--out", "{tmp}/afile"], {"afile": ""},
     "is a file"),
    ("demo --out is a file", ["demo", "--out", "{tmp}/afile"], {"afile": ""}, "is a file"),
    ("zones --out is a file", ["zones", "--grid", "2", "--out", "{tmp}/afile"], {"afile": ""},
     "is a file"),
    ("zones --plot missing folder", ["zones", "--grid", "4", "--plot", "{tmp}/no/z.png"], {},
     "does not exist"),
    ("zones --plot read-only (procfs)", ["zones", "--grid", "4", "--plot", "/proc/z.png"], {},
     "cannot write there"),
    # Inertias and rates outside what float64 carries, named.
    ("critical inertia 1e300", ["critical", "--inertia", "1e300", "2e300", "2.5e300"], {},
     "--inertia: inertia A = 1e+300 kg m^2 is outside the range"),
    ("critical inertia 1e-300", ["critical", "--inertia", "1e-300", "2e-300", "2.5e-300"], {},
     "inertia A = 1e-300 kg m^2 is outside the range"),
    ("critical inertia inf", ["critical", "--inertia", "200", "300", "inf"], {}, "'inf'"),
    ("critical inertia negative", ["critical", "--inertia", "-200", "300", "400"], {},
     "positive"),
    ("critical spin 1e200 rpm", ["critical", "--spin-rpm", "1e200"], {}, "H^2 = inf"),
    ("critical omega0 1e-200", ["critical", "--omega0", "0", "0", "1e-200"], {}, "H^2 = 0"),
    ("simulate omega0 1e200", ["simulate", "--torque", "1", "0", "--omega0", "0", "0",
                               "1e200"], {}, "H^2 = inf"),
    # design --config: the field and the file named.
    ("config cone '30'", ["design", "--config", "{tmp}/c.json"], {"c.json": '{"cone_deg": "30"}'},
     "c.json: cone_deg must be a number, got '30'"),
    ("config cone null", ["design", "--config", "{tmp}/c.json"], {"c.json": '{"cone_deg": null}'},
     "cone_deg must be a number, got None"),
    ("config inertia 5", ["design", "--config", "{tmp}/c.json"], {"c.json": '{"inertia": 5}'},
     "inertia needs 3 finite numbers, got 5"),
    ("config force true", ["design", "--config", "{tmp}/c.json"], {"c.json": '{"force_n": true}'},
     "force_n must be a number, got True"),
    ("config spin true", ["design", "--config", "{tmp}/c.json"],
     {"c.json": '{"spin_rpm": true}'}, "spin_rpm must be a number, got True"),
    ("config samples 2.5", ["design", "--config", "{tmp}/c.json"],
     {"c.json": '{"robust_samples": 2.5}'}, "robust_samples must be an integer"),
    ("config malformed", ["design", "--config", "{tmp}/c.json"], {"c.json": '{"cone_deg": 3'},
     "c.json: not valid JSON"),
    ("config not an object", ["design", "--config", "{tmp}/c.json"], {"c.json": "[1, 2]"},
     "c.json: the config must be a JSON object, got list"),
    ("config unknown key", ["design", "--config", "{tmp}/c.json"], {"c.json": '{"thrust": 3}'},
     "unknown config keys ['thrust']"),
    ("config missing", ["design", "--config", "{tmp}/none.json"], {},
     "none.json: cannot read"),
    ("design --force 0", ["design", "--force", "0"], {}, "force_n must be positive"),
    ("design --cone 95", ["design", "--cone", "95"], {}, "cone_deg must be in [0, 90)"),
    ("design --direction 0 0 0", ["design", "--direction", "0", "0", "0"], {}, "zero vector"),
    ("design --samples 0", ["design", "--samples", "0"], {}, "robust_samples"),
    # zones: rows, magnitudes and the step budget.
    ("zones row 1e308", ["zones", "--points", "{tmp}/p.csv"],
     {"p.csv": "T1,T2\n10,-10\n1e308,-10\n"}, "--points: line 3 (T = 1e+308, -10, 0 N m)"),
    ("zones row -1e9", ["zones", "--points", "{tmp}/p.csv"], {"p.csv": "T1,T2,T3\n-1e9,0,0\n"},
     "line 2"),
    ("zones row short", ["zones", "--points", "{tmp}/p.csv"], {"p.csv": "T1,T2\n10\n"},
     "line 2 has 1 values, expected 2"),
    ("zones row inf", ["zones", "--points", "{tmp}/p.csv"], {"p.csv": "T1,T2\n10,inf\n"},
     "line 2: not a finite number: 'inf'"),
    ("zones points missing", ["zones", "--points", "{tmp}/none.csv"], {}, "cannot read"),
    ("zones points empty", ["zones", "--points", "{tmp}/p.csv"], {"p.csv": ""}, "is empty"),
    ("zones 1e6 rpm", ["zones", "--grid", "4", "--spin-rpm", "1e6"], {},
     "more than the budget --max-steps 1000000"),
    ("zones t_end 1e9", ["zones", "--grid", "4", "--t-end", "1e9"], {}, "Taylor steps per cell"),
    ("zones budget below the cheapest cell", ["zones", "--grid", "4", "--max-steps", "10"], {},
     "--max-steps 10"),
    ("zones t1 range 1e9", ["zones", "--grid", "4", "--t1-range", "1", "1e9"], {},
     "corner T = (1e+09, -40) N m"),
    ("zones --max-steps 0", ["zones", "--max-steps", "0"], {}, "must be a positive integer"),
    ("zones --max-steps 2.5", ["zones", "--max-steps", "2.5"], {}, "not an integer: '2.5'"),
]


@pytest.mark.parametrize("argv, files, needle", [t[1:] for t in CLI_TABLE],
                         ids=[t[0] for t in CLI_TABLE])
def test_cli_refuses_before_work(capsys, tmp_path, argv, files, needle):
    if any(a.startswith("/proc/") for a in argv) and not os.path.isdir("/proc/self"):
        pytest.skip("needs a Linux procfs for a folder no one can write")
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    rc = cli.main(["--no-cache"] + [a.replace("{tmp}", str(tmp_path)) for a in argv])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "", (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert needle in lines[0], lines[0]
    # Refused before any work: nothing written besides the inputs and a created --out.
    assert not list(tmp_path.glob("*.png")) and not list(tmp_path.glob("**/design.json"))


def test_cli_zones_reports_unfinished_cells(capsys, tmp_path):
    """A budget of 50 steps (the table's BUDGET: the same 256-lane compile) cuts off the
    cells that need hundreds: the summary says so on its own line, the JSON counts them."""
    pts = tmp_path / "p.csv"
    pts.write_text("T1,T2\n10,-10\n5,0\n10,10\n")  # fast; below T*; divergent
    assert cli.main(["--no-cache", "zones", "--points", str(pts), "--max-steps",
                     str(BUDGET)]) == 0
    out = capsys.readouterr().out
    line = [x for x in out.splitlines() if x.strip().startswith("UNFINISHED")]
    assert len(line) == 1 and "cells spent their step budget (--max-steps 50)" in line[0]
    n = int(line[0].split()[1])
    assert n == 2  # the two that do not recover need > 50 steps (119 and 247 measured)
    assert cli.main(["--no-cache", "zones", "--points", str(pts), "--max-steps", str(BUDGET),
                     "--json"]) == 0
    p = json.loads(capsys.readouterr().out)
    assert p["counts"]["unfinished"] == n and p["max_steps"] == BUDGET
    assert p["cells"][0]["motion"] == "fast_recovery"


def test_float32_run_is_announced_not_silent():
    """Without jax_enable_x64, recovery_metrics warns (Float32Warning, naming the flag)
    before it compiles anything, and does not turn the flag on itself. The warning is made
    an error here so that the child stops before the float32 solve (seconds to compile)."""
    code = (
        "import warnings, jax, flatspin_jax as fs\n"
        "from flatspin_jax.recovery.events import Float32Warning\n"
        "warnings.simplefilter('error', Float32Warning)\n"
        "try:\n"
        "    fs.recovery_metrics(fs.Spacecraft(200., 300., 400.), fs.flat_spin(spin_rpm=5.0),"
        " [10., -10., 0.])\n"
        "except Float32Warning as w:\n"
        "    print('WARNED', w)\n"
        "print('X64', jax.config.jax_enable_x64)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "JAX_ENABLE_X64": "0"})
    assert proc.returncode == 0, proc.stderr
    assert "WARNED recovery_metrics runs in float32: jax_enable_x64 is off" in proc.stdout
    assert "X64 False" in proc.stdout


@pytest.mark.parametrize("action, expected", [t[1:] for t in TABLE], ids=[t[0] for t in TABLE])
def test_failure_table(action, expected, full, folder):
    ctx = {"full": full, "folder": folder}
    if expected[0] == "raises":
        with pytest.raises(expected[1], match=expected[2]):
            action(ctx)
    else:
        expected[1](action(ctx), ctx)


# -- T1 < 0: the mirror against an independent reference -----------------------------------------


def test_half_plane_mirror_against_dop853():
    """The symmetry (w1, w2, w3, T1, T2, T3) -> (-w1, -w2, w3, -T1, -T2, T3) of the Euler
    equations (batch/taylor.py) checked on the scipy reference, then the engine's mapped
    t_sep against the reference crossing of the unmapped torque. Tolerances: the two
    DOP853 solves (rtol 1e-12) agree to ~1e-10 relative in the rates over 60 s; the
    engine's t_sep against DOP853 agrees to ~1e-9 s (tests/test_border.py); 1e-7 s leaves
    two orders of margin and fails on any sign slip (which moves t_sep by seconds)."""
    w0 = np.array([0.01, -0.02, 0.5])
    T = np.array([-10.0, 10.0, 0.3])
    Tm, wm, flip = half_plane(T[None], w0)
    assert flip.tolist() == [True]
    np.testing.assert_array_equal(Tm[0], [10.0, -10.0, 0.3])
    np.testing.assert_array_equal(wm[0], [-0.01, 0.02, 0.5])
    ts = np.linspace(0.0, 60.0, 241)
    kw = dict(method="DOP853", rtol=1e-12, atol=1e-14, t_eval=ts)
    a = solve_ivp(euler_rhs, (0, 60), w0, args=(*PAPER_INERTIA, *T), **kw).y
    b = solve_ivp(euler_rhs, (0, 60), wm[0], args=(*PAPER_INERTIA, *Tm[0]), **kw).y
    np.testing.assert_allclose(a, np.array([-b[0], -b[1], b[2]]), rtol=0, atol=1e-9)
    ref = reference_events(PAPER_INERTIA, w0, T)  # the unmapped torque, its own events
    # Row 0 the original, row 1 its mirror written out (torque and state).
    r = classify_batch(CRAFT, np.stack([w0, wm[0]]), np.stack([T, Tm[0]]), minima_times=False)
    assert np.isfinite(ref.t_sep)
    assert abs(r.t_sep[0] - ref.t_sep) < 1e-7
    assert r.t_sep[0] == r.t_sep[1] and r.motion[0] == r.motion[1]


# -- gradients where the event does not occur ----------------------------------------------------

T_NONE = [(5.0, 0.0, 0.0), (10.0, 10.0, 0.0)]  # below T* on the axis; divergent quadrant
T_FOUND = (10.0, -10.0, 0.0)  # fast recovery (001 sec. 4)


def _grads(T):
    def f(name):
        return jax.grad(lambda t: getattr(recovery_metrics(CRAFT, W0, t), name))(T)

    return jnp.stack([f("t_sep"), f("dE_max_final"), f("dE_max_end"), f("t_first_min_w1")])


_lane_grads = jax.jit(jax.vmap(_grads))


@pytest.fixture(scope="module")
def lane_grads():
    """Per-lane gradients [d/dT1, d/dT2, d/dT3] of t_sep, dE_max_final, dE_max_end and
    t_first_min_w1 for the three torques, one vmapped batch (one compile)."""
    return np.asarray(_lane_grads(jnp.asarray(T_NONE + [T_FOUND])))


def test_grad_is_nan_where_the_event_does_not_occur(lane_grads):
    for lane in range(len(T_NONE)):
        g = lane_grads[lane]
        assert np.all(np.isnan(g[0])) and np.all(np.isnan(g[1])), (T_NONE[lane], g)
        # Always-defined fields and events that did occur keep finite derivatives.
        assert np.all(np.isfinite(g[2])) and np.all(np.isfinite(g[3])), (T_NONE[lane], g)
    # The lane with a crossing in the same batch: finite (no NaN across lanes).
    assert np.all(np.isfinite(lane_grads[-1]))


def test_grad_where_found_equals_central_differences(lane_grads):
    """Central differences at h = 1e-4 N m: the step of tests/test_gradients.py (1e-5 x
    10 N m), whose measured error there is <= 2e-5 relative; rtol 1e-4 as there."""
    h = 1e-4

    def value(T):
        m = recovery_metrics(CRAFT, W0, jnp.asarray(T, dtype=jnp.float64))
        return np.array([float(m.t_sep), float(m.dE_max_final)])

    T0 = np.asarray(T_FOUND)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        fd = (value(T0 + e) - value(T0 - e)) / (2 * h)
        np.testing.assert_allclose(lane_grads[-1][:2, j], fd, rtol=1e-4, atol=1e-6,
                                   err_msg=f"d/dT{j + 1}")


def test_motion_names_keep_the_class_codes():
    assert MOTION_NAMES[0] == "no_recovery" and MOTION_NAMES[1] == "fast_recovery"
    assert MOTION_NAMES[2] == "slow_recovery" and MOTION_NAMES[UNFINISHED] == "unfinished"
    assert UNFINISHED not in (0, 1, 2) and zonemap.ZONE_NAMES[UNFINISHED] == "unfinished"


def test_a_failed_solve_is_unfinished_not_a_class():
    # The diffrax path under the same rule as the batch engine: 16 steps cannot reach 200 s,
    # so the solve fails (ok False) and the result has no class (was "no_recovery").
    import flatspin_jax as fs

    m = recovery_metrics(Spacecraft(*PAPER_INERTIA), flat_spin(spin_rpm=5.0),
                         jnp.array([10.0, -10.0, 0.0]),
                         options=fs.SolverOptions(max_steps=16))
    assert not bool(m.ok)
    assert int(fs.motion_code(m)) == UNFINISHED and fs.motion_name(m) == "unfinished"
    assert not bool(fs.recovery.classify.is_fast(m))


def test_grid_5000_is_refused_with_its_memory():
    # 5000 x 5000 cells at ~400 B each is ~9.3 GiB, above the 4 GiB guard: refused before work.
    with pytest.raises(ValueError, match="GiB"):
        zonemap.zone_map(Spacecraft(*PAPER_INERTIA), flat_spin(spin_rpm=5.0), grid=(5000, 5000))


def test_cli_settings_mismatch_names_the_flag(tmp_path, capsys):
    # A second zones run into the same --out with another horizon is refused, and the
    # message says what differs and which flag to change (not the library's keywords).
    out = str(tmp_path / "z")
    assert cli.main(["zones", "--grid", "2", "--out", out, "--json"]) == 0
    capsys.readouterr()
    assert cli.main(["zones", "--grid", "2", "--t-end", "150", "--out", out, "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "t_end: 200.0 in the folder vs 150.0 now" in err[0]
    assert "use another --out folder" in err[0] and "resume=False" not in err[0]
