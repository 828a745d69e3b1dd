"""The CLI's exported programs (flatspin_jax/app/aot.py): the same numbers as a plain jit,
one file per program, and a damaged file exported again."""

import numpy as np
import pytest

from flatspin_jax import cli
from flatspin_jax.app.aot import exported_call
from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.physics.states import flat_spin


def _poly(x, y):
    return {"s": x * y + 1.0, "pair": (x.sum(), y[::-1])}


def test_exported_call_matches_jit_and_reuses_its_file(tmp_path, monkeypatch):
    from flatspin_jax.app import aot

    x, y = np.arange(4.0), np.linspace(0.0, 1.0, 4)
    plain = exported_call("poly", _poly, (x, y), None)
    first = exported_call("poly", _poly, (x, y), str(tmp_path))
    files = sorted(p.name for p in tmp_path.iterdir())
    assert len(files) == 1 and files[0].startswith("export-poly-")
    monkeypatch.setattr(aot, "_CALLABLES", {})  # as a new process: from the file
    second = exported_call("poly", _poly, (x, y), str(tmp_path))
    for got in (first, second):
        # elementwise arithmetic of one program: equal to the rounding of float64
        np.testing.assert_allclose(got["s"], plain["s"], rtol=1e-15)
        np.testing.assert_allclose(got["pair"][0], plain["pair"][0], rtol=1e-15)
        np.testing.assert_array_equal(got["pair"][1], plain["pair"][1])
    # other shapes: another file
    exported_call("poly", _poly, (np.arange(3.0), np.ones(3)), str(tmp_path))
    assert len(list(tmp_path.iterdir())) == 2
    # a damaged file is exported again (by a new process)
    (tmp_path / files[0]).write_bytes(b"not a program")
    monkeypatch.setattr(aot, "_CALLABLES", {})
    again = exported_call("poly", _poly, (x, y), str(tmp_path))
    np.testing.assert_allclose(again["s"], plain["s"], rtol=1e-15)
    assert (tmp_path / files[0]).stat().st_size > 100


def test_simulate_report_through_the_export(tmp_path, monkeypatch):
    # The exported simulate program against scipy DOP853 (tests/reference.py): the solve
    # at rtol 1e-10 gives its event times within ~1e-8 s of it (recovery/simulate.py
    # SolverOptions); 1e-6 s leaves room for the event location's own tolerance.
    from reference import reference_events

    craft, w0, T = Spacecraft(200.0, 300.0, 400.0), flat_spin(spin_rpm=5.0), (10.0, -10.0, 0.0)
    ref = reference_events((200.0, 300.0, 400.0), np.asarray(w0), T, t_end=60.0)
    monkeypatch.setattr(cli, "_EXPORT_DIR", str(tmp_path))
    p, m, curve = cli.simulate_report(craft, w0, np.array(T), 60.0, samples=7)
    assert p["motion"] == "fast_recovery" and len(list(tmp_path.iterdir())) == 1
    for k in ("t_first_min_w1", "t_sep", "t_w3_zero", "t_w2_zero"):
        assert p[k] == pytest.approx(getattr(ref, k), abs=1e-6), k
    ts, ys = curve
    assert ts.shape == (7,) and ys.shape == (7, 3) and ts[-1] == 60.0
    np.testing.assert_allclose(ys, ref.sol.sol(ts).T, rtol=0, atol=1e-8)
