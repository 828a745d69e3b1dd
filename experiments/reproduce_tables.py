"""Reproduce 000 Table 1 and 001 Tables 1-2 with the public API; print published vs computed.

    python experiments/reproduce_tables.py [--out DIR] [--json FILE]

The three table items of ``flatspin reproduce`` (the published values come from
flatspin_jax/analytic/published.py, the errata tags from flatspin_jax/reproduce/paper000.py
and paper001.py). Deviations beyond the printed precision are explained in ERRATA.md; the
exit status is 1 if one is not. Any other item: ``flatspin reproduce --only ID``.
"""

from __future__ import annotations

import argparse
import json
import sys

import jax

jax.config.update("jax_enable_x64", True)  # a script owns its process

from flatspin_jax.reproduce.report import build_items  # noqa: E402

TABLES = ("000-table1", "001-table1", "001-table2")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="docs/reproduce", help="folder for the table PNGs")
    ap.add_argument("--json", metavar="FILE", help="write every number as JSON")
    args = ap.parse_args(argv)
    items = build_items(("000", "001"), args.out, quick=False, progress=True, only=TABLES)
    bad = 0
    for it in items:
        print(f"\n{it.id}: {it.title}")
        print(f"  {'quantity':<46} {'published':>10} {'computed':>12}  status")
        for n in it.numbers:
            flag = "!" if n.status == "explained" else " "
            pub = "-" if n.published is None else n.published
            print(f"{flag} {n.label[:46]:<46} {pub:>10} {n.computed:>12.6g}  {n.status}"
                  + (f" ({n.errata})" if n.errata and n.status != "ok" else ""))
            bad += n.status == "UNEXPLAINED"
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({it.id: it.to_json() for it in items}, fh, indent=2)
    print("\n'!' = beyond the printed precision, explained in ERRATA.md")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
