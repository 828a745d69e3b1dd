"""Programs kept on disk across processes (flatspin_jax/programs.py): the same numbers as
equinox.filter_jit, one exported program and one executable per program, a damaged file
made again, no file where the key could not tell two programs apart, executables that load
in another process (also after JAX's cache served the compilation); the CLI's simulate
through it."""

import os
import pickle
import subprocess
import sys

import jax
import numpy as np
import pytest

from flatspin_jax import cli, programs
from flatspin_jax.physics.body import Spacecraft
from flatspin_jax.physics.states import flat_spin


def _poly(x, y, power):
    return {"s": x * y + 1.0, "pair": (x.sum(), y[::-1] ** power)}


def _with_callback(x):  # a host callback: jax.export refuses it
    return jax.pure_callback(lambda v: np.asarray(v) * 2.0,
                             jax.ShapeDtypeStruct(x.shape, x.dtype), x)


def _craft_of(x):
    return Spacecraft(x[0], x[1], x[2])  # an equinox module: its tree does not pickle


def _exported(store):
    """The exported programs' files (not the executables beside them)."""
    return sorted(p for p in store.iterdir() if "-x" not in p.name)


def _executables(store):
    return sorted(p for p in store.iterdir() if "-x" in p.name)


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setattr(programs, "_LOADED", {})
    programs.use_folder(str(tmp_path))
    yield tmp_path
    programs.use_folder(None)


def test_call_matches_filter_jit_and_reuses_its_file(store, monkeypatch):
    x, y = np.arange(4.0), np.linspace(0.0, 1.0, 4)
    first = programs.call("poly", _poly, x, y, 2)
    files = [p.name for p in _exported(store)]
    assert len(files) == 1 and files[0].startswith("program-poly-")
    (exe,) = _executables(store)
    assert exe.name.startswith(files[0][:-len(".bin")] + "-x")
    monkeypatch.setattr(programs, "_LOADED", {})  # as a new process: from the file
    second = programs.call("poly", _poly, x, y, 2)
    assert isinstance(programs._LOADED[str(store / files[0])][0], jax.stages.Compiled)
    programs.use_folder(None)
    plain = programs.call("poly", _poly, x, y, 2)
    programs.use_folder(str(store))
    for got in (first, second):
        # elementwise arithmetic of one program: equal to the rounding of float64
        np.testing.assert_allclose(got["s"], plain["s"], rtol=1e-15)
        np.testing.assert_allclose(got["pair"][0], plain["pair"][0], rtol=1e-15)
        np.testing.assert_allclose(got["pair"][1], plain["pair"][1], rtol=1e-15)
    # other shapes, another static value: other files
    programs.call("poly", _poly, np.arange(3.0), np.ones(3), 2)
    programs.call("poly", _poly, x, y, 3)
    assert len(_exported(store)) == 3 and len(_executables(store)) == 3
    # damaged files are made again (by a new process)
    (store / files[0]).write_bytes(b"not a program")
    exe.write_bytes(b"not an executable")
    monkeypatch.setattr(programs, "_LOADED", {})
    again = programs.call("poly", _poly, x, y, 2)
    np.testing.assert_allclose(again["s"], plain["s"], rtol=1e-15)
    assert (store / files[0]).stat().st_size > 100 and exe.stat().st_size > 100


def test_no_file_where_the_key_is_not_enough(store):
    x = np.arange(3.0) + 1.0
    scale = 2.0

    def local(v):  # a closure: its captured value is not in its name
        return v * scale

    np.testing.assert_array_equal(programs.call("local", local, x), 2.0 * x)
    # an equinox module as output: its tree structure does not survive pickling
    c = programs.call("craft", _craft_of, x)
    assert isinstance(c, Spacecraft) and float(c.B) == 2.0
    # a program jax.export refuses: compiled as without a folder
    np.testing.assert_array_equal(programs.call("callback", _with_callback, x), 2.0 * x)
    assert list(store.iterdir()) == []


def test_simulate_report_through_the_store(store):
    # The stored simulate program against scipy DOP853 (tests/reference.py): the solve
    # at rtol 1e-10 gives its event times within ~1e-8 s of it (recovery/simulate.py
    # SolverOptions); 1e-6 s leaves room for the event location's own tolerance.
    from reference import reference_events

    craft, w0, T = Spacecraft(200.0, 300.0, 400.0), flat_spin(spin_rpm=5.0), (10.0, -10.0, 0.0)
    ref = reference_events((200.0, 300.0, 400.0), np.asarray(w0), T, t_end=60.0)
    p, m, curve = cli.simulate_report(craft, w0, np.array(T), 60.0, samples=7)
    assert p["motion"] == "fast_recovery" and len(_exported(store)) == 1
    for k in ("t_first_min_w1", "t_sep", "t_w3_zero", "t_w2_zero"):
        assert p[k] == pytest.approx(getattr(ref, k), abs=1e-6), k
    ts, ys = curve
    assert ts.shape == (7,) and ys.shape == (7, 3) and ts[-1] == 60.0
    np.testing.assert_allclose(ys, ref.sol.sol(ts).T, rtol=0, atol=1e-8)


def test_feeding_outputs_back_runs_the_one_compiled_program(store):
    # A kept program's outputs are committed to a device; a loop that feeds them back (the
    # Adam step) mixes them with uncommitted inputs: the one compiled executable runs both
    # (it cannot compile again).
    x, y = np.arange(4.0), np.linspace(0.0, 1.0, 4)
    out = programs.call("poly", _poly, x, y, 2)
    assert out["s"].committed
    again = programs.call("poly", _poly, out["s"], y, 2)
    (run, _), = programs._LOADED.values()
    assert isinstance(run, jax.stages.Compiled)
    np.testing.assert_allclose(again["s"], out["s"] * y + 1.0, rtol=1e-15)


def test_prefetch_compiles_in_the_background_once(store, monkeypatch):
    # A prefetched program is exported and compiled by the background thread; the caller's
    # own call then runs it without a second compilation, and a second prefetch of a
    # program that has run starts nothing. Without a folder nothing happens.
    monkeypatch.setattr(programs, "_RAN", set())
    x, y = np.arange(5.0), np.linspace(0.0, 1.0, 5)
    thread = programs.prefetch("poly", _poly, x, y, 2)
    assert thread is not None
    thread.join()
    (run, _), = programs._LOADED.values()
    assert isinstance(run, jax.stages.Compiled)
    out = programs.call("poly", _poly, x + 1.0, y, 2)
    assert programs._LOADED[next(iter(programs._LOADED))][0] is run
    np.testing.assert_allclose(out["s"], (x + 1.0) * y + 1.0, rtol=1e-15)
    assert programs.prefetch("poly", _poly, x, y, 2) is None
    assert len(_exported(store)) == 1
    programs.use_folder(None)
    assert programs.prefetch("poly", _poly, x, y, 2) is None


def test_emitters_are_part_of_the_program(store, monkeypatch):
    # The two emitter choices are two programs (two files, two compilations) giving the
    # same numbers; an unknown choice is refused before anything is traced.
    monkeypatch.setattr(programs, "_RAN", set())
    x, y = np.arange(5.0), np.linspace(0.0, 1.0, 5)
    a = programs.call("poly", _poly, x, y, 2)
    b = programs.call("poly", _poly, x, y, 2, emitters="fusion")
    assert len(_exported(store)) == 2 and len(_executables(store)) == 2
    np.testing.assert_allclose(a["s"], b["s"], rtol=1e-15)
    with pytest.raises(ValueError, match="emitters"):
        programs.call("poly", _poly, x, y, 2, emitters="llvm")


def test_kept_programs_carry_no_source_locations(store):
    # The store strips the module's locations (XLA would copy them into the compiled
    # program as metadata, about half of its HLO): the file's module has none left, and
    # the program's numbers are those of the jitted function, bit for bit.
    from jax import export

    x, y = np.arange(4.0), np.linspace(0.0, 1.0, 4)
    out = programs.call("poly", _poly, x, y, 3)
    (path,) = _exported(store)
    data, _ = pickle.loads(path.read_bytes())
    text = export.deserialize(bytearray(data)).mlir_module()
    assert 'loc("' not in text and "test_programs.py" not in text  # no named location
    assert "loc(unknown)" in text
    plain = jax.jit(_poly, static_argnums=2)(x, y, 3)
    assert jax.tree.structure(out) == jax.tree.structure(plain)
    for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(plain), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


_PROCESS = """
import sys, numpy as np, jax
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", sys.argv[2])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
sys.path.insert(0, sys.argv[3])
from flatspin_jax import programs
from test_programs import _poly
programs.use_folder(sys.argv[1])
out = programs.call("poly", _poly, np.arange(6.0), np.linspace(0.0, 1.0, 6), 2)
(run, _), = programs._LOADED.values()
print(type(run).__name__, repr(float(out["s"].sum())), repr(float(out["pair"][0])))
"""


def test_executables_load_in_another_process(tmp_path):
    # The executable written by one process runs in the next (XLA:CPU resolves its
    # kernels by name there, so an executable that lacked them would fail at its first
    # run); where the executable file is lost, JAX's persistent cache holds the program
    # (under its own name) and the process must not write a copy of that cached
    # executable (XLA:CPU cannot serialise one loaded from a cache: it would fail in the
    # next process), but one it compiled itself.
    folder, cache = tmp_path / "store", tmp_path / "jax_cache"

    def run():
        done = subprocess.run([sys.executable, "-c", _PROCESS, str(folder), str(cache),
                               os.path.dirname(__file__)],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout.split()

    x, y = np.arange(6.0), np.linspace(0.0, 1.0, 6)
    expect = [repr(float((x * y + 1.0).sum())), repr(float(x.sum()))]
    first = run()  # compiles, writes both files (tests/test_cli.py: a second process
    assert first[1:] == expect  # loads them and writes nothing)
    (exe,) = _executables(folder)
    exe.unlink()  # lost: the next process meets the program in JAX's cache
    assert run()[1:] == expect
    third = run()  # whatever the second wrote loads and runs here
    assert third == ["Compiled", *expect] and len(_executables(folder)) == 1


def test_an_executable_that_fails_its_first_run_is_compiled_again(store, monkeypatch):
    # XLA:CPU resolves a loaded executable's kernels only when it first runs (a broken one
    # fails there, "NOT_FOUND: Function ... not found"): that first run is waited for, and
    # a failure drops the file and compiles the program again, with the right numbers.
    x, y = np.arange(4.0), np.linspace(0.0, 1.0, 4)
    programs.call("poly", _poly, x, y, 2)
    (exe,) = _executables(store)
    good = programs._load_executable

    def broken(xpath):
        _, out_tree = good(xpath)

        def run(*leaves):
            raise RuntimeError("NOT_FOUND: Function fusion not found")

        return run, out_tree

    monkeypatch.setattr(programs, "_LOADED", {})  # as a new process
    monkeypatch.setattr(programs, "_load_executable", broken)
    out = programs.call("poly", _poly, x, y, 2)
    np.testing.assert_allclose(out["s"], x * y + 1.0, rtol=1e-15)
    (run, _), = programs._LOADED.values()
    assert isinstance(run, jax.stages.Compiled) and exe.exists()  # compiled and kept again
    monkeypatch.setattr(programs, "_load_executable", good)
    monkeypatch.setattr(programs, "_LOADED", {})
    again = programs.call("poly", _poly, x, y, 2)
    np.testing.assert_allclose(again["s"], x * y + 1.0, rtol=1e-15)


def _compiles(fn):
    """How many XLA compilations (or persistent-cache loads) ``fn()`` started."""
    from jax import monitoring

    seen = []

    def count(event, duration, **_):
        if event == "/jax/core/compile/backend_compile_duration":
            seen.append(duration)

    monitoring.register_event_duration_secs_listener(count)
    try:
        fn()
    finally:
        monitoring.unregister_event_duration_listener(count)
    return len(seen)


def test_device_array_is_jnp_asarray_without_a_program():
    import jax.numpy as jnp

    # shapes no other test has converted: jnp.asarray would compile one program each
    cases = [(2.5, None), (7, jnp.float64), ([1.0, 2.0, 3.0, 4.0, 5.0], None),
             (np.arange(13.0), jnp.float64), (np.arange(6).reshape(2, 3), jnp.float64)]
    for value, dtype in cases:
        got = []
        assert _compiles(lambda g=got, v=value, d=dtype: g.append(
            programs.device_array(v, d))) == 0
        want = jnp.asarray(value, dtype)
        assert got[0].dtype == want.dtype and got[0].shape == want.shape
        assert not got[0].weak_type and not got[0].committed
        np.testing.assert_array_equal(np.asarray(got[0]), np.asarray(want))
    # traced values (alone or in a list) go through jnp.asarray
    f = jax.jit(lambda x: programs.device_array([x, 0.0], jnp.float64))
    np.testing.assert_array_equal(np.asarray(f(3.0)), [3.0, 0.0])


def test_building_the_papers_craft_and_state_compiles_nothing():
    # Built from host numbers in numpy: no compiled program per operation
    # (programs.device_array).
    n = _compiles(lambda: (Spacecraft(210.0, 310.0, 410.0), flat_spin(spin_rpm=4.5),
                           flat_spin(spin_rad_s=0.3, axis=-1)))
    assert n == 0
