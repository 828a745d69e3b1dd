"""Reproduce paper 000 item 000-table1: build its PNG and print published vs computed numbers.

    python experiments/repro_000_table1.py [--out DIR] [--quick]
"""

import sys

import jax

jax.config.update("jax_enable_x64", True)  # a script owns its process

from flatspin_jax.reproduce.report import run_item_cli  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_item_cli("000-table1", sys.argv[1:]))
