"""The reproduction report: every item of both papers, published beside computed.

:func:`run_reproduction` builds the items (paper000.ITEMS, paper001.ITEMS, beyond.ITEMS),
then writes ``report.md`` (the figures inline, one table of numbers per item with the
tolerance, the deviation and its status, the errata entries it cites) and ``report.json``
(every number) to the output folder. The statuses are those of
:class:`~.common.Number`; the summary counts *distinct* numbers per status
(:func:`count_numbers`: a value printed in several places counts once), the headline the
reproduced ones.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from pathlib import Path

from .common import STATUSES

__all__ = ["PAPERS", "build_items", "write_report", "run_reproduction", "errata_entries",
           "item_id", "count_numbers"]

PAPERS = ("000", "001", "beyond")


def _items(paper):
    if paper == "000":
        from .paper000 import ITEMS
    elif paper == "001":
        from .paper001 import ITEMS
    elif paper == "beyond":
        from .beyond import ITEMS
    else:
        raise ValueError(f"paper must be one of {PAPERS}, got {paper!r}")
    return ITEMS


def item_id(name: str) -> str:
    """The id of a reproduction item as the builders spell it ('001-table1', '000-fig3')
    from a name as a user may type it: '_' for '-' and zero-padded figure numbers
    ('001_table1', '000_fig03') are accepted."""
    head, sep, tail = name.strip().replace("_", "-").partition("-")
    return head + sep + re.sub(r"^(fig)0+(?=\d)", r"\1", tail)


def _errata_path() -> Path | None:
    here = Path(__file__).resolve()
    for parent in here.parents:
        p = parent / "ERRATA.md"
        if p.is_file():
            return p
    return None


def errata_entries(path: Path | None = None) -> dict:
    """Tag -> (title, text) of the ``### TAG — title`` sections of ERRATA.md."""
    path = _errata_path() if path is None else Path(path)
    if path is None or not path.is_file():
        return {}
    out, tag, title, body = {}, None, "", []
    for line in path.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^###\s+(\S+)\s+[—-]+\s+(.*)$", line)
        if m or line.startswith("## "):
            if tag:
                out[tag] = (title, "\n".join(body).strip())
            tag, title, body = (m.group(1), m.group(2), []) if m else (None, "", [])
        elif tag:
            body.append(line)
    if tag:
        out[tag] = (title, "\n".join(body).strip())
    return out


def _fmt(x, unit=""):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    a = abs(x)
    s = f"{x:.4g}" if (a >= 1e4 or (0 < a < 1e-3)) else f"{x:.6g}"
    return s + (f" {unit}" if unit else "")


def build_items(papers=("000", "001", "beyond"), out_dir="flatspin_reproduce", *,
                quick: bool = False, progress: bool = True, only=None) -> list:
    """Build the items (:class:`~.common.Item`) of ``papers`` into ``out_dir``, in paper
    order; ``only``: an optional collection of item ids (spelled as :func:`item_id`
    accepts)."""
    os.makedirs(out_dir, exist_ok=True)
    if only is not None:
        only = {item_id(name) for name in only}
    t0 = time.perf_counter()
    items = []
    for paper in papers:
        for key, build in _items(paper).items():
            if only is not None and key not in only:
                continue
            if progress:
                print(f"[{time.perf_counter() - t0:6.1f} s] {key} ...", flush=True)
            item = build(out_dir, quick=quick, progress=False)
            items.append(item)
            if progress:
                bad = sum(n.status == "UNEXPLAINED" for n in item.numbers)
                print(f"           {len(item.numbers)} numbers, {bad} unexplained, "
                      f"{item.seconds:.1f} s", flush=True)
    return items


def count_numbers(items) -> dict:
    """Counts per status (:data:`~.common.STATUSES`) of the numbers of ``items``:
    ``distinct`` counts each :attr:`~.common.Number.identity` once (T1* printed six times
    is one reproduced number), ``entries`` counts the table rows."""
    distinct = {s: set() for s in STATUSES}
    entries = dict.fromkeys(STATUSES, 0)
    for it in items:
        for n in it.numbers:
            entries[n.status] += 1
            distinct[n.status].add(n.identity)
    return {"distinct": {s: len(v) for s, v in distinct.items()}, "entries": entries}


def write_report(items, out_dir, *, papers, quick, elapsed_s) -> dict:
    """Write report.md and report.json for built ``items``; returns the JSON dict
    (``summary``: distinct numbers per status, ``entries``: table rows per status)."""
    errata = errata_entries()
    counts = count_numbers(items)
    cited = set()
    for it in items:
        for n in it.numbers:
            if n.errata:
                cited.add(n.errata)
    missing = sorted(t for t in cited if t not in errata)
    result = {
        "papers": list(papers), "quick": quick, "out": str(out_dir),
        "elapsed_s": round(elapsed_s, 1),
        "summary": counts["distinct"], "entries": counts["entries"],
        "errata_missing": missing,
        "items": [it.to_json(out_dir) for it in items],
        "errata": {t: {"title": errata[t][0]} for t in sorted(cited) if t in errata},
    }
    with open(os.path.join(out_dir, "report.json"), "w") as fh:
        json.dump(result, fh, indent=1, allow_nan=False, default=float)
    _write_markdown(result, items, errata, out_dir)
    return result


def run_reproduction(papers=("000", "001", "beyond"), out_dir="flatspin_reproduce", *,
                     quick: bool = False, progress: bool = True, only=None) -> dict:
    """Build the items of ``papers`` into ``out_dir`` and write report.md / report.json.
    ``only``: an optional collection of item ids to build. Returns the JSON dict."""
    t0 = time.perf_counter()
    items = build_items(papers, out_dir, quick=quick, progress=progress, only=only)
    return write_report(items, out_dir, papers=papers, quick=quick,
                        elapsed_s=time.perf_counter() - t0)


_STATUS_TEXT = {
    "reproduced": "the package computes it (a simulation, a root, a fit) and it agrees with "
                  "the printed value within the tolerance",
    "chosen": "agrees, but depends on a parameter the paper does not print and this "
              "reproduction picked (a figure's torque, a sampling): a consistency check, not "
              "a reproduction",
    "explained": "beyond the tolerance; the errata entry says why",
    "UNEXPLAINED": "beyond the tolerance with no errata entry",
    "derived": "closed-form arithmetic of given values (H0 = C Omega0, 16 cos alpha, A/C): "
               "agrees, but reproduces nothing",
    "input": "an echo of a given value or a definition (a caption's torque, u0 = 90 deg)",
    "computed-only": "computed, nothing printed to compare with",
}


def _cell(text):
    """``text`` for a Markdown table cell: a '|' (as in '|T|') would end the cell."""
    return str(text).replace("|", "\\|")


def _tolerance_cell(n):
    if n.published is None:
        return "—"
    cell = f"±{_fmt(n.tolerance)}"
    return cell + (f" ({n.tolerance_reason})" if n.tolerance_reason else "")


def _write_markdown(result, items, errata, out_dir):
    c, e = result["summary"], result["entries"]
    L = ["# flatspin_jax: reproduction of the papers", "",
         f"Generated by `flatspin reproduce` ({'quick' if result['quick'] else 'full'} mode) in "
         f"{result['elapsed_s']:.0f} s. Papers: 000 = Janssens & van der Ha 2014, *Analytical "
         "Solution for Flat-Spin Recovery of Spinning Satellites*; 001 = Janssens & van der Ha, "
         "*Dynamical Modeling for Flat-Spin Recovery Applications*.", "",
         f"**{c['reproduced']} distinct published numbers reproduced** (computed by the "
         "package, within half a unit of the last printed digit or the stated tolerance); "
         f"{c['explained']} beyond it with an errata entry, {c['UNEXPLAINED']} unexplained; "
         f"{c['chosen']} agree only through a parameter we chose; {c['derived']} derived "
         f"and {c['input']} input values agree but reproduce nothing; "
         f"{c['computed-only']} computed values have no published counterpart.", "",
         "A value printed in several places counts once (T1* = 16.22 N m appears six "
         "times): the counts are of distinct numbers (same status, unit and computed value "
         "to 10 digits); the tables below list every entry.", "",
         "| status | distinct numbers | table entries | meaning |", "|---|---|---|---|"]
    L += [f"| `{s}` | {c[s]} | {e[s]} | {_STATUS_TEXT[s]} |" for s in STATUSES]
    L += ["", "Tolerance: half a unit of the last printed digit ('16.22' ± 0.005); an "
          "approximate value ('~18', 'about 5.6 s') or one read off a figure carries the "
          "tolerance stated beside it, with its reason.", ""]
    if result["errata_missing"]:
        L += [f"Errata tags cited but missing from ERRATA.md: {result['errata_missing']}", ""]
    L += ["## Contents", ""]
    L += [f"- [{it.id}: {it.title}](#{it.id})" for it in items]
    for it in items:
        L += ["", f'<a id="{it.id}"></a>', f"## {it.id}: {it.title}", ""]
        if it.caption:
            L += [it.caption, ""]
        for p in it.paths:
            rel = os.path.relpath(p, out_dir)
            L += [f"![{it.id}]({rel})", ""]
        if it.numbers:
            L += ["| quantity | published | tolerance | computed | deviation | status | errata |",
                  "|---|---|---|---|---|---|---|"]
            for n in it.numbers:
                pub = "—" if n.published is None else f"{n.published} {n.unit}".strip()
                dev = "—" if n.deviation is None else _fmt(n.deviation)
                tag = n.errata or ""
                if tag and tag in errata:
                    tag = f"[{tag}](#errata-{tag.lower()})"
                label = _cell(n.label + (f" ({n.note})" if n.note else ""))
                L.append(f"| {label} | {_cell(pub)} | {_cell(_tolerance_cell(n))} | "
                         f"{_fmt(n.computed, n.unit)} | {dev} | {n.status} | {tag} |")
        L.append(f"\n*{it.seconds:.1f} s*")
    cited = sorted(result["errata"])
    if cited:
        L += ["", "## Errata cited", "", "From the project's ERRATA.md (what is printed, what "
              "is right, how we know).", ""]
        for t in cited:
            title, body = errata[t]
            L += [f'<a id="errata-{t.lower()}"></a>', f"### {t} — {title}", "", body, ""]
    with open(os.path.join(out_dir, "report.md"), "w", encoding="utf-8") as fh:
        fh.write("\n".join(L) + "\n")
