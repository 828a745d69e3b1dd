"""What every reproduction item returns: its figures and its numbers, published beside
computed. The report (report.py) collects the items of both papers.

Each published number has a *kind* (what the code does to get it) and, from that and the
comparison, a *status*:

================  ==========================================================================
status            meaning
================  ==========================================================================
reproduced        the code computes it (a simulation, a root, a fit) and the paper prints it;
                  within the tolerance
input             an echo of a given value or a definition (a caption's torque, u0 = 90 deg)
derived           closed-form arithmetic of inputs (H0 = C Omega0, 16 cos alpha, A/C)
chosen            within the tolerance, but it depends on a parameter the paper does not print
                  and the reproduction picked (a figure's torque, a sampling)
explained         beyond the tolerance, with an ERRATA.md entry (its tag, e.g.
                  ``E-001-T2-dE``) that says why
UNEXPLAINED       beyond the tolerance without one
computed-only     the paper prints nothing to compare with
================  ==========================================================================

The tolerance is half a unit of the last printed digit (:func:`printed_tolerance`). A
number printed as approximate ("~18", "about 5.6 s") or read off a figure may carry
another tolerance, and then ``tolerance_reason`` says why, beside the value in the report.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field

import equinox as eqx
import jax.numpy as jnp

from ..physics.body import delta_E_max
from ..physics.dynamics import euler_rates
from ..recovery.events import find_event

__all__ = ["KINDS", "STATUSES", "AGREES", "Number", "Item", "printed_tolerance", "timed",
           "builder", "save_figure", "next_event", "event_times"]

#: What the code does to get a number (module docstring).
KINDS = ("computed", "input", "derived", "chosen")
#: Every status a number can have, in the report's order (module docstring).
STATUSES = ("reproduced", "chosen", "explained", "UNEXPLAINED", "derived", "input",
            "computed-only")
#: The statuses of a published number that agrees within its tolerance.
AGREES = ("reproduced", "chosen", "derived", "input")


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
    paper does not print); ``kind`` one of :data:`KINDS` (module docstring); ``tolerance``
    defaults to half a unit of its last printed digit, and any other tolerance needs its
    ``tolerance_reason``; ``errata`` the ERRATA.md tag that explains a deviation beyond it
    (or that a number within it relies on)."""

    key: str
    label: str
    computed: float
    unit: str = ""
    published: str | None = None
    tolerance: float | None = None
    errata: str | None = None
    note: str = ""
    kind: str = "computed"
    tolerance_reason: str = ""

    def __post_init__(self):
        self.computed = float(self.computed)
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r} ({self.key})")
        if self.published is not None:
            half = printed_tolerance(self.published)
            if self.tolerance is None:
                self.tolerance = half
            elif not math.isclose(self.tolerance, half) and not self.tolerance_reason:
                raise ValueError(f"{self.key}: tolerance {self.tolerance} is not half a unit "
                                 f"of the printed {self.published!r} ({half}); give its "
                                 "tolerance_reason")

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
        """One of :data:`STATUSES` (module docstring): the kind where the number agrees
        within its tolerance ('reproduced' for a computed one), 'explained' or
        'UNEXPLAINED' where it does not, 'computed-only' where nothing is published."""
        if self.published is None:
            return "computed-only"
        if self.within:
            return "reproduced" if self.kind == "computed" else self.kind
        return "explained" if self.errata else "UNEXPLAINED"

    @property
    def identity(self) -> tuple:
        """What makes two entries one number for the counts: the status, the unit and the
        computed value to 10 significant digits (T1* = 16.22 N m printed in six places is
        one reproduced number; its slip '14.13' beside the reproduced '14.12' is one
        explained and one reproduced)."""
        return (self.status, self.unit, f"{self.computed:.10g}")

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


def builder(fn):
    """Decorator for the item builders ``build(out_dir, *, quick=False, progress=False)``:
    makes ``out_dir`` and fills ``Item.seconds`` (:func:`timed`)."""
    t = timed(fn)

    def wrapper(out_dir, *, quick=False, progress=False):
        os.makedirs(out_dir, exist_ok=True)
        return t(out_dir, quick=quick, progress=progress)

    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    wrapper.__wrapped__ = fn
    return wrapper


def save_figure(fig, out_dir, name, dpi=120) -> str:
    """Write ``fig`` as ``out_dir/name`` (PNG) and close it; returns the path."""
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(os.fspath(out_dir), name)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


# -- events along one run, by the library's event locator ------------------------------------


@eqx.filter_jit
def _find(craft, traj, kind, p, direction, after_index):
    conds = {
        "w1": lambda y: y[0],
        # an extremum of w1: w1' of the Euler equations (000 eq. 4a, 001 eq. 4a)
        "w1_rate": lambda y: euler_rates(traj.inertia, traj.torque, y)[0],
        # u = u_l on the (w2, w3) ellipse of 000 eq. (13), p = (sin u_l / a, cos u_l / b):
        # p0 w2 - p1 w3 = sin(u_l - u) turns from - to + as u falls through u_l
        "u_level": lambda y: p[0] * y[1] - p[1] * y[2],
        # dE_max(t) = p0 (001 eq. 20a)
        "dE_max_level": lambda y: delta_E_max(craft, y) - p[0],
    }
    return find_event(traj, conds[kind], direction, after_index=after_index)


def next_event(craft, traj, kind, direction, *, p=(0.0, 0.0), after=None):
    """The first event ``kind`` ('w1': w1 = 0, 'w1_rate': an extremum of w1, 'u_level':
    u = u_l with ``p`` = (sin u_l / a, cos u_l / b), 'dE_max_level': dE_max = ``p[0]`` [N m])
    with sign change ``direction`` ('up', 'down', 'either') along the solved ``traj``, found
    by :func:`flatspin_jax.recovery.events.find_event` (an
    :class:`~flatspin_jax.recovery.events.EventTime`, NaN time if none); ``after``: an
    earlier EventTime, to search from the step after its step on."""
    after_index = jnp.asarray(0 if after is None else after.index + 1)
    return _find(craft, traj, kind, jnp.asarray(p, dtype=float), direction, after_index)


def event_times(craft, traj, kind, direction, *, n=1, p=(0.0, 0.0)) -> list:
    """The first ``n`` times [s] of an event of :func:`next_event`, each searched from the
    step after the previous one's (NaN where not found)."""
    out, ev = [], None
    for _ in range(n):
        ev = next_event(craft, traj, kind, direction, p=p, after=ev)
        out.append(float(ev.t))
    return out
