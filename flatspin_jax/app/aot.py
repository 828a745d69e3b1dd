"""Programs exported ahead of time (``jax.export``) and kept on disk, for the CLI.

JAX's persistent compilation cache spares a second ``flatspin`` call the XLA compilation,
but not the tracing of Python to a jaxpr and its lowering: for ``flatspin simulate`` those
were 1.8 s of a 3.5 s warm call (experiments/bench_cli.py, 2 cores), the solve itself
milliseconds. :func:`exported_call` traces and lowers a function once, serialises the
lowered program (StableHLO) into a folder, and later processes deserialise and call it,
so that a warm call costs the import, the cache load and the computation.

The file name holds a key of everything the program depends on: the function's name and
static settings (the caller's ``name``), the shapes and dtypes of the arguments, the JAX
and jaxlib versions, the backend and the precision flag, and a hash of this package's
source files (an edited package never runs a stale program). A file that cannot be read
or deserialised is exported again. The library itself never calls this: it is for
commands that own their process.
"""

from __future__ import annotations

import hashlib
import os
from typing import Callable

import numpy as np

__all__ = ["exported_call", "source_hash"]

_SOURCE_HASH: str | None = None
#: Callables already built in this process, by name (plain jit) or file (exported): a
#: second call with the same name does not trace or load again.
_CALLABLES: dict = {}


def source_hash() -> str:
    """A hash of every ``.py`` file of the installed package (paths and contents)."""
    global _SOURCE_HASH
    if _SOURCE_HASH is None:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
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


def _key(name: str, specs) -> str:
    import jax
    import jaxlib

    parts = [name, source_hash(), jax.__version__, jaxlib.__version__,
             jax.default_backend(), str(bool(jax.config.jax_enable_x64))]
    parts += [f"{s.shape}{s.dtype}" for s in specs]
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:24]


def exported_call(name: str, fun: Callable, args, folder: str | None):
    """``fun(*args)`` for arrays ``args``, through an exported program kept in ``folder``
    (module docstring); ``folder`` None: a plain ``jax.jit`` call. ``fun`` must return a
    pytree of tuples, lists and dicts of arrays; ``name`` must name ``fun`` and every
    setting it closes over (two functions with one name would share a file and, in one
    process, one compiled program)."""
    import jax
    from jax import export

    args = [np.asarray(a) for a in args]
    if folder is None:
        if name not in _CALLABLES:
            _CALLABLES[name] = jax.jit(fun)
        return _CALLABLES[name](*args)
    specs = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in args]
    path = os.path.join(folder, f"export-{name}-{_key(name, specs)}.bin")
    if path in _CALLABLES:
        return _CALLABLES[path](*args)
    exp = None
    if os.path.exists(path):
        try:
            with open(path, "rb") as fh:
                exp = export.deserialize(bytearray(fh.read()))
        except Exception:  # a truncated or foreign file: export it again
            exp = None
    if exp is None:
        exp = export.export(jax.jit(fun))(*specs)
        tmp = f"{path}.{os.getpid()}.tmp"
        try:
            data = exp.serialize()
            os.makedirs(folder, exist_ok=True)
            with open(tmp, "wb") as fh:
                fh.write(data)
            os.replace(tmp, path)  # atomic: a concurrent reader sees all or nothing
        except (OSError, ImportError):  # read-only folder, or no flatbuffers: not kept
            if os.path.exists(tmp):
                os.remove(tmp)
    _CALLABLES[path] = jax.jit(exp.call)
    return _CALLABLES[path](*args)
