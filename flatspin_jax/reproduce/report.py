"""The reproduction report: every item of both papers, published beside computed.

:func:`run_reproduction` builds the items (paper000.ITEMS, paper001.ITEMS, beyond.ITEMS),
then writes ``report.md`` (the figures inline, one table of numbers per item with the
deviation and its status, the errata entries it cites) and ``report.json`` (every number)
to the output folder. A deviation beyond the printed precision without an errata entry is
flagged UNEXPLAINED; the summary counts them.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from pathlib import Path

__all__ = ["PAPERS", "build_items", "write_report", "run_reproduction", "errata_entries",
           "item_id"]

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


def write_report(items, out_dir, *, papers, quick, elapsed_s) -> dict:
    """Write report.md and report.json for built ``items``; returns the JSON dict."""
    errata = errata_entries()
    counts = {"ok": 0, "explained": 0, "UNEXPLAINED": 0, "computed": 0}
    cited = set()
    for it in items:
        for n in it.numbers:
            counts[n.status] += 1
            if n.errata:
                cited.add(n.errata)
    missing = sorted(t for t in cited if t not in errata)
    result = {
        "papers": list(papers), "quick": quick, "out": str(out_dir),
        "elapsed_s": round(elapsed_s, 1),
        "summary": counts, "errata_missing": missing,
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


def _write_markdown(result, items, errata, out_dir):
    c = result["summary"]
    L = ["# flatspin_jax: reproduction of the papers", "",
         f"Generated by `flatspin reproduce` ({'quick' if result['quick'] else 'full'} mode) in "
         f"{result['elapsed_s']:.0f} s. Papers: 000 = Janssens & van der Ha 2014, *Analytical "
         "Solution for Flat-Spin Recovery of Spinning Satellites*; 001 = Janssens & van der Ha, "
         "*Dynamical Modeling for Flat-Spin Recovery Applications*.", "",
         f"**Numbers compared: {c['ok']} within the printed precision, {c['explained']} beyond "
         f"it with an errata entry, {c['UNEXPLAINED']} unexplained**; {c['computed']} computed "
         "values without a published counterpart.", "",
         "Status: `ok` = within half a unit of the last printed digit (or the stated "
         "tolerance); `explained` = beyond it, see the errata entry; `UNEXPLAINED` = beyond it "
         "with no entry.", ""]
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
            L += ["| quantity | published | computed | deviation | status | errata |",
                  "|---|---|---|---|---|---|"]
            for n in it.numbers:
                pub = "—" if n.published is None else f"{n.published} {n.unit}".strip()
                dev = "—" if n.deviation is None else _fmt(n.deviation)
                tag = n.errata or ""
                if tag and tag in errata:
                    tag = f"[{tag}](#errata-{tag.lower()})"
                label = n.label + (f" ({n.note})" if n.note else "")
                L.append(f"| {label} | {pub} | {_fmt(n.computed, n.unit)} | {dev} | "
                         f"{n.status} | {tag} |")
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
