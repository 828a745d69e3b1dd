"""Reproduce item 001-fig1: writes its PNG(s), prints published vs computed numbers.

    python experiments/repro_001_fig01.py [--out DIR] [--quick]
"""

import sys

import jax

jax.config.update("jax_enable_x64", True)  # a script owns its process

from flatspin_jax.reproduce.paper001 import cli_main  # noqa: E402

if __name__ == "__main__":
    sys.exit(cli_main("001-fig1", sys.argv[1:]))
