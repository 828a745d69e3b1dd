"""Test-wide settings: the library never flips global JAX flags; the tests do.

Precision: float64, to compare with the papers.

Compilation cache: the CLI turns on JAX's persistent compilation cache in the user's
cache folder; tests that call ``flatspin_jax.cli.main`` in-process would turn it on for
the rest of their worker and write into that folder, so the CLI's cache is off here
(``FLATSPIN_NO_CACHE``; it is tested in a subprocess of its own, tests/test_cli.py).
Instead every test run has a cache folder of its own, shared by its xdist workers (named
after the run's ``--testrunuid``, which the controller sets where it is not given; a new
temporary folder without xdist): a program that both workers need, or that two test
files build from different closures, is compiled once per run. It starts empty, so a
run still pays every compilation once, as a fresh clone does, and the process that made
it (the controller, or the one process) removes it at the end.
"""

import os
import shutil
import tempfile
import uuid

os.environ.setdefault("FLATSPIN_NO_CACHE", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
# Only programs that take a while to compile: the small ones cost more to store and load.
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def _run_folder(uid: str) -> str:
    return os.path.join(tempfile.gettempdir(), f"flatspin_jax_tests_{uid}")


_OWNED: list = []  # the folder this process made and removes


def pytest_configure(config):
    uid = os.environ.get("PYTEST_XDIST_TESTRUNUID")  # set in an xdist worker
    if uid is not None:
        folder = _run_folder(uid)
    elif getattr(config.option, "numprocesses", None):  # the xdist controller
        if not getattr(config.option, "testrunuid", None):
            config.option.testrunuid = uuid.uuid4().hex
        folder = _run_folder(config.option.testrunuid)
        _OWNED.append(folder)
    else:  # one process
        folder = tempfile.mkdtemp(prefix="flatspin_jax_tests_")
        _OWNED.append(folder)
    os.makedirs(folder, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", folder)


def pytest_unconfigure(config):
    for folder in _OWNED:
        shutil.rmtree(folder, ignore_errors=True)


import pytest  # noqa: E402

from flatspin_jax.physics.body import Spacecraft  # noqa: E402


@pytest.fixture(scope="session")
def paper_craft():
    """A, B, C = 200, 300, 400 kg m^2 (000 eq. 23)."""
    return Spacecraft(200.0, 300.0, 400.0)


@pytest.fixture(scope="session")
def quick_reproduction(tmp_path_factory):
    """The whole reproduction (both papers and the pictures beyond them) in quick mode,
    built once and shared by the reproduction tests: {"items": {id: Item}, "report": the
    report.json dict, "out": the folder}."""
    import time

    from flatspin_jax.reproduce.report import build_items, write_report

    out = str(tmp_path_factory.mktemp("reproduce"))
    t0 = time.perf_counter()
    items = build_items(("000", "001", "beyond"), out, quick=True, progress=False)
    report = write_report(items, out, papers=("000", "001", "beyond"), quick=True,
                          elapsed_s=time.perf_counter() - t0)
    return {"items": {it.id: it for it in items}, "report": report, "out": out}


def pytest_xdist_make_scheduler(config, log):
    """With ``--dist loadfile`` (the README's test command) the three reproduction test
    files share one work unit: they all read the session fixture ``quick_reproduction``,
    whose build is the longest single setup of the suite, and in one worker it is built
    once instead of once per worker that draws one of the files."""
    if config.getoption("dist", None) != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class _ReproductionTogether(LoadFileScheduling):
        def _split_scope(self, nodeid):
            scope = super()._split_scope(nodeid)
            return "reproduction" if "/test_reproduce_" in "/" + scope else scope

    return _ReproductionTogether(config, log)
