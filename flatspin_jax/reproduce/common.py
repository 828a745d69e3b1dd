"""What every reproduction item returns: its figures and its numbers, published beside
computed (issue 5). The report (report.py) collects the items of both papers.

A published number is *explained* when it agrees to its printed precision (half a unit of
its last printed digit, or a stated tolerance) or when an ERRATA.md entry (its tag, e.g.
``E-001-T2-dE``) says why it does not.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field

__all__ = ["Number", "Item", "printed_tolerance", "timed"]


def printed_tolerance(text: str) -> float:
    """Half a unit of the last printed digit of a number as printed, e.g. '16.22' -> 0.005,
    '3.701' -> 0.0005, '18' -> 0.5."""
    t = text.strip().lstrip("+-")
    if "e" in t.lower():
        mant, exp = t.lower().split("e")
        return printed_tolerance(mant) * 10 ** int(exp)
    decimals = len(t.split(".")[1]) if "." in t else 0
    return 0.5 * 10 ** (-decimals)


@dataclass
class Number:
    """One compared number. ``published`` is the text as printed (None for a value the
    paper does not print, e.g. read off a figure's description); ``tolerance`` defaults to
    half a unit of its last printed digit; ``errata`` the ERRATA.md tag that explains a
    deviation beyond it."""

    key: str
    label: str
    computed: float
    unit: str = ""
    published: str | None = None
    tolerance: float | None = None
    errata: str | None = None
    note: str = ""

    def __post_init__(self):
        self.computed = float(self.computed)
        if self.published is not None and self.tolerance is None:
            self.tolerance = printed_tolerance(self.published)

    @property
    def deviation(self) -> float | None:
        if self.published is None or not math.isfinite(self.computed):
            return None
        return self.computed - float(self.published)

    @property
    def within(self) -> bool | None:
        d = self.deviation
        return None if d is None else abs(d) <= self.tolerance * (1 + 1e-9)

    @property
    def status(self) -> str:
        """'ok' (within the printed precision), 'explained' (beyond it, with an errata
        entry), 'UNEXPLAINED' (beyond it without one), or 'computed' (nothing published)."""
        if self.published is None:
            return "computed"
        if self.within:
            return "ok"
        return "explained" if self.errata else "UNEXPLAINED"

    def to_json(self) -> dict:
        d = asdict(self)
        d.update(deviation=self.deviation, within=self.within, status=self.status)
        if not math.isfinite(d["computed"]):
            d["computed"] = None
        return d


@dataclass
class Item:
    """One reproduced table or figure: ``id`` like '000-fig3' or '001-table2', a title, the
    PNG paths written, the numbers compared, a short caption that says what it shows and
    how it was computed, and the run time [s]."""

    id: str
    title: str
    paths: list = field(default_factory=list)
    numbers: list = field(default_factory=list)
    caption: str = ""
    seconds: float = 0.0

    def to_json(self, base: str | None = None) -> dict:
        paths = [os.path.relpath(p, base) if base else p for p in self.paths]
        return {"id": self.id, "title": self.title, "paths": paths, "caption": self.caption,
                "seconds": round(self.seconds, 2),
                "numbers": [n.to_json() for n in self.numbers]}


def timed(fn):
    """Decorator for item builders: fills ``Item.seconds``."""
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        item = fn(*args, **kwargs)
        item.seconds = time.perf_counter() - t0
        return item

    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    wrapper.__wrapped__ = fn
    return wrapper
