"""Reproduce item 001-fig6: writes its PNG(s), prints published vs computed numbers.

    python experiments/repro_001_fig06.py [--out DIR] [--quick]
"""

import sys

import jax

jax.config.update("jax_enable_x64", True)  # a script owns its process

from flatspin_jax.reproduce.report import run_item_cli  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_item_cli("001-fig6", sys.argv[1:]))
