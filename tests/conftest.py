"""Test-wide precision: the library never flips global JAX flags; the tests do (STYLE 6)."""

import jax

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402

from flatspin_jax.body import Spacecraft  # noqa: E402


@pytest.fixture(scope="session")
def paper_craft():
    """A, B, C = 200, 300, 400 kg m^2 (000 eq. 23)."""
    return Spacecraft(200.0, 300.0, 400.0)
