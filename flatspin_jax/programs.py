"""Compiled programs kept on disk across processes, for the commands.

JAX's persistent compilation cache spares a second ``flatspin`` call the XLA compilation,
but not the tracing of Python to a jaxpr and its lowering to StableHLO: in a warm
``flatspin design`` those were 14 s and 4 s of 58 s (experiments/bench_cli.py, 2 cores),
most of them in a few large programs (the Adam steps through the diffrax solve, the
sensitivities' Jacobian, the evaluator and the Taylor lanes). :func:`call` runs such a
program through two files in a folder: the first process traces and lowers it once
(``jax.export``), compiles it and writes the lowered program and the compiled executable
(``jax.experimental.serialize_executable``); later processes load the executable and run
it, with no tracing, lowering or cache lookup (a program reached through the lowered file
and JAX's cache spent 0.05-0.4 s per program lowering it again and hashing it; measured
on the warm design job, 2 cores: 2.3 s of its threads' time for the eleven programs). The
executable file is per kind of machine (:func:`_machine`); where it is missing, cannot be
loaded or fails its first run, the lowered program is compiled again and the executable
rewritten.

By default no folder is set and :func:`call` is ``equinox.filter_jit`` of the function
(arrays traced, every other leaf static), compiled with the same XLA options as a kept
program (:data:`EMITTERS`, options of that one compilation): the library flips no global
setting. A command that owns its process sets a folder with :func:`use_folder`
(the command line does, beside the compilation cache; ``--no-cache`` or
``FLATSPIN_NO_CACHE=1`` turns both off).

**What makes a program's file.** Its name holds a key of everything the program depends
on: the caller's ``name`` and ``emitters`` (the XLA options it compiles with,
:data:`EMITTERS`), the function (module and qualified name), the tree structure
of the arguments and the shapes and dtypes of their arrays, every non-array leaf (the
static ones: described by their ``repr``, functions by module and qualified name), the
JAX and jaxlib versions, the backend, the precision flag and a hash of this package's
source files (an edited package never runs a stale program); the executable's name adds
the machine's. Where the key cannot
describe the program, :func:`call` does not store it and compiles as without a folder:
a static function that is a closure or defined inside a function (its captured values
are not in its name), a leaf whose ``repr`` holds a memory address; so it does for a
function that ``jax.export`` refuses (host callbacks). Outputs whose tree structure does
not survive pickling (equinox modules: return their fields instead) are exported and used
in the process but not kept. A file that cannot be read is made again; files are
written atomically. Threads may share the folder: the first thread that needs a program
exports and compiles it, the others wait for it (the design job runs two threads), and
:func:`prefetch` starts a program that a caller will need later in a background thread (the
searches' Adam steps before their grids, the engine's event refinement before its lanes).

Layer: below every other (it imports nothing from the package), so that any layer may
route a program through it (tests/test_layout.py).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import threading
import time
from typing import Any, Callable

import numpy as np

__all__ = ["call", "prefetch", "keeping", "use_folder", "source_hash", "waited_seconds",
           "device_array", "EMITTERS", "EXECUTABLE_LOAD_EVENT"]

#: XLA:CPU compile options of a program of :func:`call` (kept or not), by its ``emitters``.
#: "elemental": XLA:CPU's elemental IR emitters instead of its newer MLIR fusion emitters,
#: for the diffrax programs (the solves, the Adam steps, the Jacobians): measured on a cold
#: ``flatspin design`` (2 cores), 125 -> 112 s of CPU time and 76 -> 69 s of wall, the warm
#: run as fast (18.7 against 18.8 s), design.json the same to 1e-8 relative (one derivative
#: at the optimum, itself ~0, to 2e-6). "fusion":
#: XLA's default, for the Taylor engine, whose lock-step loop runs 1.6x faster with it (the
#: 256^2 zone map 0.62 against 1.01 s, the 10^4 Monte-Carlo tails 3.0 against 4.6 s).
#: Both with 512-bit vectors where the host has them (XLA:CPU prefers 256 by default;
#: LLVM uses no wider vectors than the host's): every lane-parallel loop is compute-bound,
#: measured on an AVX-512 host (2 cores) with the design job's programs on their own
#: inputs, outputs bit for bit the same: the Monte-Carlo's engine program 0.122 -> 0.092 s,
#: the grids' 0.41 -> 0.36 s, the burn search's Adam step 0.27 -> 0.17 s, the burn kernel
#: 0.49 -> 0.41 s; compile times within +-10 %.
_WIDE = {"xla_cpu_prefer_vector_width": 512}
EMITTERS = {"elemental": {"xla_cpu_use_fusion_emitters": False, **_WIDE}, "fusion": _WIDE}

_FOLDER: str | None = None
_SOURCE_HASH: str | None = None
#: In this process: the jitted callables by function (no folder) and by file (folder).
_JITTED: dict = {}
_LOADED: dict = {}
#: The files whose program has run once in this process (compiled), and a lock per file.
_RAN: set = set()
#: The files whose program was loaded from its kept executable and has not run to the end
#: yet: a first run is waited for, and one that fails is compiled again (_call).
_UNTRIED: set = set()
_LOCKS: dict = {}
_LOCKS_LOCK = threading.Lock()
#: Held while a thread traces or lowers a program it needs now (Python, under the GIL):
#: such threads take turns instead of tracing side by side, so that the first program
#: traced starts compiling (outside the GIL) while the next is traced. Side by side, the
#: GIL's turns had every program finish its tracing at about the same time, one core idle
#: until then (measured on a cold design job, 2 cores: 1.1 cores busy over its first 10 s;
#: with the turns 65.5/64.8 -> 59.0/60.1 s). A :func:`prefetch` thread traces beside them
#: without the lock: its program is needed later, and a caller that waited for it
#: instead took longer (cold ``flatspin optimize --magnitude 16``: 11.4/11.7 s with
#: prefetches in the turns, 10.9/10.6 s beside them; the design job the same within noise).
_TRACING = threading.Lock()
#: ``on`` in a :func:`prefetch` thread.
_PREFETCHING = threading.local()
#: Seconds each thread waited for a program that another thread was compiling.
_WAITED: dict = {}


def use_folder(path: str | None) -> None:
    """Keep the programs routed through :func:`call` in ``path`` (None: do not)."""
    global _FOLDER
    _FOLDER = None if path is None else os.fspath(path)


def keeping() -> bool:
    """Whether a folder is set (:func:`use_folder`): only then does :func:`prefetch` start
    anything, so a caller may skip building a prefetch's inputs otherwise."""
    return _FOLDER is not None


def source_hash() -> str:
    """A hash of every ``.py`` file of the installed package (paths and contents)."""
    global _SOURCE_HASH
    if _SOURCE_HASH is None:
        root = os.path.dirname(os.path.abspath(__file__))
        h = hashlib.sha256()
        for dirpath, dirs, files in os.walk(root):
            dirs.sort()
            for f in sorted(files):
                if f.endswith(".py"):
                    path = os.path.join(dirpath, f)
                    h.update(os.path.relpath(path, root).encode())
                    with open(path, "rb") as fh:
                        h.update(fh.read())
        _SOURCE_HASH = h.hexdigest()[:20]
    return _SOURCE_HASH


def _jitted(fun: Callable, emitters: str) -> Callable:
    """``equinox.filter_jit(fun)`` compiled with the XLA options ``EMITTERS[emitters]``:
    a program compiles the same way with and without a folder."""
    key = (fun, emitters)
    if key not in _JITTED:
        import equinox as eqx

        _JITTED[key] = eqx.filter_jit(fun, compiler_options=EMITTERS[emitters])
    return _JITTED[key]


def device_array(x, dtype=None):
    """``jnp.asarray(x, dtype)`` without compiling a program for it: host values (Python
    numbers, lists, numpy arrays) are converted by numpy and placed by ``jax.device_put``
    (which, like ``jnp.asarray``, keeps float64 only under ``jax_enable_x64``); JAX arrays
    and traced values go through ``jnp.asarray``. Why: in jax 0.10 ``jnp.asarray`` of host
    values, like every eager ``jnp`` operation, compiles a small program per shape and
    dtype, which costs 20-40 ms even when JAX's persistent cache has it (measured in a warm
    ``flatspin design``, 2 cores: 94 such programs, 2.6 s of its threads' time)."""
    import jax
    import jax.numpy as jnp

    if isinstance(x, (jax.Array, jax.core.Tracer)):
        return jnp.asarray(x, dtype)
    try:
        host = np.asarray(x, dtype=dtype)
    except TypeError:  # e.g. a list holding traced values: jnp builds it
        return jnp.asarray(x, dtype)
    return jax.device_put(host)


def _describe(leaf: Any) -> str | None:
    """A leaf of the static part as text for the key; None where text cannot tell two
    different leaves apart."""
    if callable(leaf) and hasattr(leaf, "__qualname__"):
        if getattr(leaf, "__closure__", None) or "<locals>" in leaf.__qualname__ \
                or "<lambda>" in leaf.__qualname__:
            return None
        return f"{getattr(leaf, '__module__', '?')}.{leaf.__qualname__}"
    text = repr(leaf)
    return None if " at 0x" in text else f"{type(leaf).__name__}:{text}"


def _key(name: str, fun: Callable, in_tree, static, specs, emitters: str) -> str | None:
    import jax
    import jaxlib

    leaves = jax.tree.leaves(static)
    described = [_describe(x) for x in [fun, *leaves]]
    if any(d is None for d in described):
        return None
    tree = str(in_tree)
    if " at 0x" in tree:
        return None
    parts = [name, emitters, source_hash(), jax.__version__, jaxlib.__version__,
             jax.default_backend(), str(bool(jax.config.jax_enable_x64)), tree,
             str(jax.tree.structure(static)), *described, *(f"{s.shape}{s.dtype}" for s in specs)]
    return hashlib.sha256("\x1f".join(parts).encode()).hexdigest()[:24]


def _export(fun, in_tree, static, specs):
    """(exported program, output tree) of fun on arguments of these specs."""
    import equinox as eqx
    import jax
    from jax import export

    box = []

    def flat(*leaves):
        args = eqx.combine(jax.tree.unflatten(in_tree, leaves), static)
        out_leaves, out_tree = jax.tree.flatten(fun(*args))
        box.append(out_tree)
        return out_leaves

    exp = export.export(jax.jit(flat))(*specs)
    return _without_debug_info(exp), box[0]


def _without_debug_info(exp):
    """``exp`` with the source locations stripped from its module (MLIR's
    strip-debuginfo pass). XLA copies every location into the compiled program's HLO as
    metadata, about half of its text; without them the thruster search's Adam step
    compiles in 5.8 instead of 8.1 s and its cached executable is 4.4 instead of 6.7 MB,
    loaded in 0.68 instead of 0.83 s (measured, 2 cores), with the same outputs bit for
    bit. Uses JAX's internal MLIR bindings: where they are missing, ``exp`` as it is."""
    import dataclasses

    try:
        from jax._src import xla_bridge
        from jax._src.interpreters import mlir
        from jax._src.lib import _jax
        from jax._src.lib.mlir import ir, passmanager
        from jax._src.lib.mlir.dialects import hlo

        with mlir.make_ir_context():
            module = _jax.mlir.deserialize_portable_artifact(exp.mlir_module_serialized)
            if not isinstance(module, ir.Module):
                module = ir.Module.parse(module)
            passmanager.PassManager.parse("builtin.module(strip-debuginfo)").run(
                module.operation)
            # the version jax.export itself targets (its _module_to_bytecode)
            target = hlo.get_version_from_compatibility_requirement(
                hlo.StablehloCompatibilityRequirement.WEEK_4)
            data = _jax.mlir.serialize_portable_artifact(
                mlir.module_to_bytecode(module), target,
                xla_bridge.get_backend().serialize_with_sdy)
        return dataclasses.replace(exp, mlir_module_serialized=data)
    except Exception:  # another jax: keep the locations
        return exp


def _load(path):
    from jax import export

    try:
        with open(path, "rb") as fh:
            data, out_tree = pickle.load(fh)
        return export.deserialize(bytearray(data)), out_tree
    except Exception:  # missing, truncated or foreign: export it again
        return None


def _store(path, exp, out_tree) -> bool:
    """Write the program, unless its output tree does not survive pickling (then False)."""
    try:
        blob = pickle.dumps((exp.serialize(), out_tree))
        if pickle.loads(blob)[1] != out_tree:
            return False
    except Exception:  # no flatbuffers, or an output tree that cannot be pickled
        return False
    _write(path, blob)
    return True


def _write(path, blob) -> None:
    """Write ``blob`` to ``path`` atomically (a concurrent reader sees all or nothing);
    nothing in a read-only folder (the program is used, not kept)."""
    tmp = f"{path}.{os.getpid()}.{threading.get_ident()}.tmp"
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(tmp, "wb") as fh:
            fh.write(blob)
        os.replace(tmp, path)
    except OSError:
        if os.path.exists(tmp):
            os.remove(tmp)


def _place(name, fun, args, emitters):
    """(file path or None where the key cannot describe the program, array leaves, their
    tree, the static part, the leaves' specs) of ``fun(*args)``."""
    import equinox as eqx
    import jax

    dynamic, static = eqx.partition(args, eqx.is_array)
    leaves, in_tree = jax.tree.flatten(dynamic)
    specs = [jax.ShapeDtypeStruct(np.shape(x), x.dtype) for x in leaves]
    key = _key(name, fun, in_tree, static, specs, emitters)
    path = None if key is None else os.path.join(_FOLDER, f"program-{name}-{key}.bin")
    return path, leaves, in_tree, static, specs


def call(name: str, fun: Callable, *args, emitters: str = "elemental"):
    """``fun(*args)`` compiled as by ``equinox.filter_jit`` (arrays traced, the other
    leaves static), through a program file in the folder of :func:`use_folder` where one
    is set (module docstring), compiled with the XLA options ``EMITTERS[emitters]``.
    ``name`` names the program in its file name; the key holds ``fun`` and the arguments'
    structure, so one name may serve several functions. Where no folder is set (the
    default, and every library use), this is ``equinox.filter_jit(fun)(*args)`` with the
    same options."""
    return _call(name, fun, args, emitters, run=True)


def _call(name, fun, args, emitters, *, run):
    """:func:`call`; with ``run`` False (:func:`prefetch`) the program is only made
    ready: loaded or compiled, run once only where it compiles at its first call (a
    jitted fallback), and nothing is returned."""
    if emitters not in EMITTERS:
        raise ValueError(f"emitters must be one of {sorted(EMITTERS)}, got {emitters!r}")
    if _FOLDER is None:
        return _jitted(fun, emitters)(*args) if run else None
    path, leaves, in_tree, static, specs = _place(name, fun, args, emitters)
    if path is None:
        return _jitted(fun, emitters)(*args) if run else None
    if path not in _LOADED or path not in _RAN:
        # One thread loads, or exports and compiles, a program; a thread that needs the
        # same program meanwhile waits for it instead of compiling it a second time (the
        # design job runs two threads). A program that compiles at its first call (a
        # jitted fallback of _compile) makes that call under the lock too.
        lock = _lock(path)
        if not lock.acquire(blocking=False):  # another thread prepares it: wait, counted
            t0 = time.perf_counter()
            lock.acquire()
            key = threading.get_ident()
            _WAITED[key] = _WAITED.get(key, 0.0) + time.perf_counter() - t0
        try:
            if path not in _LOADED:
                _RAN.discard(path)
                _prepare(path, fun, in_tree, static, specs, emitters)
            if _LOADED[path] is not None and path not in _RAN:
                if path in _UNTRIED or _is_compiled(_LOADED[path][0]):
                    _RAN.add(path)
                else:
                    out = _run(path, leaves)
                    _RAN.add(path)
                    return out if run else None
        finally:
            lock.release()
    if not run:
        return None
    if _LOADED[path] is None:
        return _jitted(fun, emitters)(*args)
    if path in _UNTRIED:
        # XLA:CPU resolves a loaded executable's kernels when it first runs: that run is
        # waited for (outside the lock: another thread may run the program meanwhile),
        # and a kept executable that cannot run is dropped and compiled again.
        try:
            out = _run(path, leaves)
            _block(out)
            _UNTRIED.discard(path)
            return out
        except Exception:
            with _lock(path):
                if path in _UNTRIED:  # the first thread to fail compiles it again
                    _UNTRIED.discard(path)
                    _remove(_executable_path(path))
                    _prepare(path, fun, in_tree, static, specs, emitters, again=True)
            if _LOADED[path] is None:
                return _jitted(fun, emitters)(*args)
    return _run(path, leaves)


def _block(tree) -> None:
    import jax

    jax.block_until_ready(tree)


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass


def _is_compiled(program) -> bool:
    import jax

    return isinstance(program, jax.stages.Compiled)


def prefetch(name: str, fun: Callable, *args,
             emitters: str = "elemental") -> threading.Thread | None:
    """Make the program of :func:`call` ``(name, fun, *args, emitters=emitters)`` ready in
    a background thread (load its executable, or export and compile it) and return the
    thread (None where no folder is set: the library compiles nothing ahead; None where
    the program is not kept, is ready already or is being prepared): a caller that knows
    the shapes of a program it will need later (an Adam step, whose starts come from an
    engine grid) lets XLA compile or load it while the caller's own thread works. When
    the caller reaches the same call it waits for that thread instead of doing the work a
    second time (the lock of :func:`call`). The program does not run, except where it
    compiles at its first call (a jitted fallback): ``args`` must be valid inputs of the
    right shapes. An error in the thread is dropped, the caller's own call then meets it
    again."""
    if _FOLDER is None:
        return None
    path = _place(name, fun, args, emitters)[0]
    if path is None or path in _RAN or _lock(path).locked():
        return None  # not kept, already compiled, or being compiled

    def run():
        _PREFETCHING.on = True
        try:
            _call(name, fun, args, emitters, run=False)
        except Exception:  # the caller's own call reports it
            pass

    # Not a daemon: the interpreter waits for the compilation at exit instead of killing
    # a thread inside XLA (which aborts the process).
    thread = threading.Thread(target=run, name=f"prefetch-{name}")
    thread.start()
    return thread


def _run(path, leaves):
    import jax

    run, out_tree = _LOADED[path]
    # Every argument committed to one device: the outputs of an exported program are
    # committed, so a loop that feeds them back (an Adam step) would otherwise call it
    # first with uncommitted and then with committed arrays, and jit compiles the same
    # program once for each (measured: 9 s twice for the thruster search's step).
    device = next((next(iter(x.devices())) for x in leaves
                   if getattr(x, "committed", False) and len(x.devices()) == 1),
                  None) or jax.local_devices()[0]
    leaves = [x if getattr(x, "committed", False) else jax.device_put(x, device)
              for x in leaves]
    return jax.tree.unflatten(out_tree, run(*leaves))


def waited_seconds() -> float:
    """Seconds the calling thread has waited in :func:`call` for a program that another
    thread (e.g. a :func:`prefetch`) was exporting or compiling."""
    return _WAITED.get(threading.get_ident(), 0.0)


def _lock(path: str) -> threading.Lock:
    with _LOCKS_LOCK:
        return _LOCKS.setdefault(path, threading.Lock())


def _prepare(path, fun, in_tree, static, specs, emitters, again=False) -> None:
    """Load, or export and compile, the program of ``path`` into ``_LOADED`` (None: not
    exportable): its compiled executable from the file beside it where a machine of this
    kind wrote one (:func:`_executable_path`), else the exported program (read from
    ``path`` or exported and written there) compiled here and its executable written.
    Exporting and lowering hold :data:`_TRACING` together (one thread's program goes on to
    compile while the next is traced), except in a :func:`prefetch` thread. ``again``: a
    loaded program is replaced (its entry stays usable meanwhile) and its executable file
    is not read."""
    import jax

    if path in _LOADED and not again:
        return
    xpath = _executable_path(path)
    exe = _load_executable(xpath) if os.path.exists(xpath) and not again else None
    if exe is not None:
        _LOADED[path] = exe
        _UNTRIED.add(path)
        return
    with _TRACING if not getattr(_PREFETCHING, "on", False) else contextlib.nullcontext():
        got = _load(path) if os.path.exists(path) else None
        if got is None:
            try:
                got = _export(fun, in_tree, static, specs)
            except Exception:  # not exportable (e.g. a host callback): compiled as usual
                _LOADED[path] = None
                return
            # An output tree that does not survive pickling: used in this process only.
            if not _store(path, *got):
                _LOADED[path] = (jax.jit(got[0].call,
                                         compiler_options=EMITTERS[emitters]), got[1])
                return
        exp, out_tree = got
        lowered = _lower(exp, emitters, specs, xpath, "")
    _LOADED[path] = _compile(lowered, exp, out_tree, emitters, specs, xpath)


def _lower(exp, emitters, specs, xpath, attempt):
    """(the jitted ``exp`` under a name of its own (:func:`_compile`), its lowering or
    None where it cannot be lowered ahead: it then compiles at its first call, as jit
    does)."""
    import jax

    def program(*leaves):
        return exp.call(*leaves)

    # The name: the program's and a hash of its file's. It is written into the op_name of
    # every HLO instruction (28k in the thruster search's step), so it is kept short:
    # "flatspin_" + the whole file stem made the kept executables 27 % larger (7.5 against
    # 5.5 MB, measured; loading 4 % slower).
    stem = os.path.basename(xpath)[:-len(".bin")]
    tag = hashlib.sha256(stem.encode()).hexdigest()[:12]
    program.__name__ = program.__qualname__ = f"{stem.split('-')[1]}_{tag}{attempt}"
    jitted = jax.jit(program, compiler_options=EMITTERS[emitters])
    try:
        return jitted, jitted.lower(*specs)
    except Exception:
        return jitted, None


def _compile(lowered, exp, out_tree, emitters, specs, xpath):
    """(compiled program, output tree) of ``lowered`` (:func:`_lower`'s pair), its
    executable written to ``xpath``. XLA:CPU cannot serialise an executable that JAX's
    persistent cache loaded (its kernels are not kept: in a second process it fails with
    "NOT_FOUND: Function ... not found"), so the program is compiled under a name of its
    own, made from its file's (the cache key holds the module's name): only a process that
    compiled it would find it in JAX's cache, and one that does (its executable file
    lost) compiles it once more under another name rather than keep a copy that cannot
    be loaded."""
    for attempt in ("", "_again"):
        if attempt:
            with _TRACING:
                lowered = _lower(exp, emitters, specs, xpath, attempt)
        jitted, low = lowered
        if low is None:
            return jitted, out_tree
        hits = _cache_hits()
        try:
            compiled = low.compile()
        except Exception:  # compiled at its first call instead, as jit does
            return jitted, out_tree
        if _cache_hits() == hits:
            _store_executable(xpath, compiled, out_tree)
            break
    return compiled, out_tree


_HITS = threading.local()


def _cache_hits() -> int:
    """JAX persistent-cache hits of the calling thread so far (a listener on JAX's
    monitoring events, registered once)."""
    global _LISTENING
    with _LOCKS_LOCK:
        if not _LISTENING:
            from jax import monitoring

            def count(event, **_):
                if event == "/jax/compilation_cache/cache_hits":
                    _HITS.n = getattr(_HITS, "n", 0) + 1

            monitoring.register_event_listener(count)
            _LISTENING = True
    return getattr(_HITS, "n", 0)


_LISTENING = False


def _machine() -> str:
    """A hash of what a compiled executable depends on beyond the program's key: the
    backend's platform, its version and its devices' topology, the XLA_FLAGS of the
    environment and, on CPU, the host's instruction-set flags (XLA:CPU compiles for the
    host it runs on, so a folder shared by different machines keeps one executable per
    kind of machine)."""
    global _MACHINE
    if _MACHINE is None:
        import platform

        import jax

        backend = jax.local_devices()[0].client
        parts = [backend.platform, backend.platform_version, platform.machine(),
                 os.environ.get("XLA_FLAGS", "")]
        try:
            from jaxlib import xla_client

            parts.append(str(xla_client.get_topology_for_devices(
                jax.local_devices()).fingerprint()))
        except Exception:  # no topology fingerprint on this backend or version
            parts.append(str([d.device_kind for d in jax.local_devices()]))
        if backend.platform == "cpu":
            try:
                with open("/proc/cpuinfo") as fh:
                    parts.append(next((line for line in fh if line.startswith("flags")), ""))
            except OSError:
                parts.append(platform.processor())
        _MACHINE = hashlib.sha256("\x1f".join(parts).encode()).hexdigest()[:12]
    return _MACHINE


_MACHINE: str | None = None
#: The ``jax.monitoring`` time span of loading a kept executable (:func:`_load_executable`).
EXECUTABLE_LOAD_EVENT = "/flatspin_jax/programs/executable_load"


def _executable_path(path: str) -> str:
    """The file of the compiled executable of the program file ``path`` on this kind of
    machine (:func:`_machine`)."""
    return f"{path[:-len('.bin')]}-x{_machine()}.bin"


def _store_executable(xpath, compiled, out_tree) -> None:
    """Write the compiled executable (``jax.experimental.serialize_executable``); nothing
    where it cannot be serialised or written."""
    try:
        from jax.experimental import serialize_executable

        blob = pickle.dumps((*serialize_executable.serialize(compiled), out_tree))
    except Exception:
        return
    _write(xpath, blob)


def _load_executable(xpath):
    """(compiled executable, output tree) from its file, or None where it cannot be read
    or loaded (then the program is compiled again and the file rewritten)."""
    try:
        from jax import monitoring
        from jax.experimental import serialize_executable

        start = time.time()
        with open(xpath, "rb") as fh:
            data, in_tree, exe_tree, out_tree = pickle.load(fh)
        exe = serialize_executable.deserialize_and_load(data, in_tree, exe_tree)
        # reported as JAX reports its cache's loads (experiments/bench_cli.py counts it)
        monitoring.record_event_time_span(EXECUTABLE_LOAD_EVENT, start, time.time())
        return exe, out_tree
    except Exception:
        return None
