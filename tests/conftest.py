"""Test-wide precision: the library never flips global JAX flags; the tests do."""

import jax

jax.config.update("jax_enable_x64", True)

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
