"""001 reproduction builders (flatspin_jax.reproduce.paper001) in quick mode: every item
writes non-empty PNGs, every published number is within its printed precision or carries
an errata tag, and Tables 1-2 agree with the published values (analytic.published)."""

from __future__ import annotations

import math
import os

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from reference import PAPER_INERTIA, flat_spin_state, reference_events  # noqa: E402

from flatspin_jax.analytic.published import (  # noqa: E402
    MEAN_ABS_DIFF_001,  # noqa: E402
    TABLE1_001,
    TABLE1_001_EVENTS,
    TABLE2_001,
)
from flatspin_jax.recovery.evaluate import EVENT_FIELDS  # noqa: E402
from flatspin_jax.reproduce import paper001  # noqa: E402
from flatspin_jax.reproduce.common import AGREES  # noqa: E402

PAPER_ORDER = ["001-table1", "001-table2", "001-fig1", "001-fig2", "001-fig3", "001-fig4",
               "001-fig5", "001-fig6", "001-fig7", "001-fig8", "001-fig9", "001-fig10",
               "001-border"]


@pytest.fixture(scope="module")
def items(quick_reproduction):
    """This paper's items of the shared quick reproduction (conftest.py)."""
    return {k: v for k, v in quick_reproduction["items"].items() if k.startswith("001-")}


def test_items_in_paper_order():
    assert list(paper001.ITEMS) == PAPER_ORDER


def test_pngs_written(items):
    for k, item in items.items():
        assert item.id == k and item.paths, k
        for p in item.paths:
            assert p.endswith(".png") and os.path.getsize(p) > 5000, p


def test_no_unexplained_numbers(items):
    for item in items.values():
        bad = [(n.key, n.published, n.computed) for n in item.numbers
               if n.status == "UNEXPLAINED"]
        assert not bad, (item.id, bad)
        assert all(n.errata is None or n.errata.startswith("E-001-") for n in item.numbers)


def _by_key(item):
    return {n.key: n for n in item.numbers}


def test_table1_against_published(items):
    nums = _by_key(items["001-table1"])
    for col, spec in TABLE1_001.items():
        for (key, _), printed in zip(TABLE1_001_EVENTS, spec["times"], strict=True):
            n = nums[f"{col}/{key}"]
            assert n.published == printed and n.status == "reproduced", (col, key, n.computed)
        for key, _ in TABLE1_001_EVENTS:
            n = nums[f"{col}/w1@{key}"]
            if col == "T*" and key == "t_first_min_w1":
                # printed '~0': zero only at the exact T* (E-001-T1-Tstar)
                assert n.status == "explained" and n.errata == "E-001-T1-Tstar"
                assert 0.001 < n.computed < 0.002
            else:
                assert n.status == "reproduced", (col, key)
        assert nums[f"{col}/dE_initial"].status == "derived"
        assert nums[f"{col}/dE_final"].status == ("derived" if col == "T*" else "reproduced")
        # t_s: the asymptotic secular line misses the printed digit (E-001-T1-ts)
        assert abs(nums[f"{col}/t_s"].deviation) < 0.005


def test_table2_against_published(items):
    nums = _by_key(items["001-table2"])
    for a in paper001.QUICK_TABLE2_ROWS:
        (T1, T2), tmin, tsep, tw3, dE = TABLE2_001[a]
        for q, printed in (("T1", T1), ("T2", T2), ("t_min", tmin), ("t_sep", tsep),
                           ("t_w3", tw3), ("dE", dE)):
            n = nums[f"{a:g}/{q}"]
            assert n.published == printed
            tag = "E-001-T2-dE" if q == "dE" else paper001.TABLE2_ERRATA.get((a, q))
            assert n.errata == tag
            # half a unit of the printed digit, no wider: beyond it only with an entry
            assert n.tolerance == pytest.approx(0.5 * 10.0 ** -(
                len(printed.split(".")[1]) if "." in printed else 0))
            if tag is None:
                assert n.status == ("derived" if q in ("T1", "T2") else "reproduced"), (a, q)
            else:
                assert n.status in AGREES + ("explained",)
        assert nums[f"{a:g}/dE_short"].status == "computed-only"
    assert abs(nums["50.5/t_sep"].computed - float(TABLE2_001[50.5][2])) <= 0.005


def test_sec_5_5_averages_to_their_printed_digits(items):
    # 001 sec. 5.5: sampled every 5 N m of T2 (Figs. 9) and every 5 deg of alpha (Figs.
    # 10), averaged over every point (ERRATA E-001-F9, E-001-F10); the printed values are
    # the averages cut to one decimal (Fig. 9's also round to them). The 200 s estimates
    # move each average by less than 0.01 N m (E-001-F10), inside every margin below
    # (the least: 7.025 is 0.025 from both 7.0 and 7.05).
    assert paper001.FIG9_STEP_NM == 5.0 and paper001.FIG10_STEP_DEG == 5.0
    got = {}
    for fig in ("001-fig9", "001-fig10"):
        for n in items[fig].numbers:
            got[n.key.split("/")[0]] = n
    for sub, label in (("9a", "T1=20"), ("9b", "T1=30"), ("10a", "|T|=30"),
                       ("10b", "|T|=16")):
        n, printed = got[sub], MEAN_ABS_DIFF_001[label]
        assert n.published == printed
        assert math.floor(n.computed * 10) / 10 == float(printed), (sub, n.computed)
        if sub in ("9a", "9b"):
            assert n.status == "chosen" and abs(n.computed - float(printed)) < 0.05
        else:
            assert n.status == "explained" and n.errata == "E-001-F10"
    assert got["10b"].computed == pytest.approx(16.46, abs=0.01)


def test_border_item(items):
    nums = _by_key(items["001-border"])
    b = nums["border_table2"]
    # tests/test_border.py: the rule's border at 16 N m lies between 63.78 and 63.79 deg
    assert 63.78 <= b.computed <= 63.79
    assert b.status == "chosen" and b.tolerance_reason
    assert nums["border_5_5"].status == "explained"
    assert nums["border_5_5"].errata == "E-001-fastslow"
    assert items["001-border"].caption.startswith("**The fast/slow rule is the package's")


@pytest.mark.parametrize("T, t_end", [((10.0, -10.0), 200.0), ((10.0, 100.0), 150.0)])
def test_run_samples_against_scipy(items, T, t_end):
    """The time histories every figure draws (paper001.runs: the batch evaluator's dense
    samples, here cached by the quick reproduction: Table 1's green column, Fig. 3) against
    scipy DOP853 at rtol 1e-12, on the sample grid and at the events (rows of w_ev)."""
    r = paper001.run(T, t_end)
    ref = reference_events(PAPER_INERTIA, flat_spin_state(5.0), T, t_end=t_end)
    w_ref = ref.sol.sol(r["t"]).T
    # Local errors of at most rtol = 1e-10 of |w| per step (simulate's float64 default),
    # accumulated linearly over n_steps (no instability on these recoveries), bound the
    # global error of the solve and of its dense interpolant; scipy's is 100x smaller.
    tol = r["m"]["n_steps"] * 1e-10 * float(np.max(np.abs(w_ref)))
    np.testing.assert_allclose(r["w"], w_ref, rtol=0, atol=tol)
    for k, name in enumerate(EVENT_FIELDS):
        t = getattr(ref, name)
        if np.isnan(t):
            assert np.isnan(r["m"][name]) and np.all(np.isnan(r["w_ev"][k])), name
        else:
            # event times agree to ~1e-8 s (simulate's docstring); |w'| < 2 rad/s^2 at
            # these events (|w| < 2 rad/s, |T| / A <= 0.5 rad/s^2) adds < 2e-8 rad/s
            np.testing.assert_allclose(r["w_ev"][k], ref.sol.sol(t), rtol=0, atol=tol + 2e-8,
                                       err_msg=name)
    assert np.isnan(r["m"]["t_sep"]) == (T == (10.0, 100.0))  # Fig. 3: no crossing
