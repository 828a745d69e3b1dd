"""The reproduction report: a reduced run (quick mode: small grids, short horizons, shared
with test_reproduce_000/001 through conftest.quick_reproduction) whose report.json numbers
are checked against the papers' printed values (flatspin_jax.analytic.published), whose
statuses say what each number is (flatspin_jax.reproduce.common: reproduced, input,
derived, chosen, explained, computed-only), whose counts are of distinct numbers, and whose
report.md shows every figure and resolves every errata link."""

import json
import math
import os

import pytest

from flatspin_jax.analytic.published import (
    TABLE1_000,
    TABLE1_000_COLUMNS,
    TABLE1_001,
    TABLE1_001_EVENTS,
    TABLE2_001,
)
from flatspin_jax.reproduce.common import AGREES, STATUSES, Item, Number, printed_tolerance
from flatspin_jax.reproduce.report import count_numbers

_T1 = dict(zip(TABLE1_000_COLUMNS, range(len(TABLE1_000_COLUMNS)), strict=True))
_EV = {key: i for i, (key, _) in enumerate(TABLE1_001_EVENTS)}


def _t000(case, col):
    return TABLE1_000[case][_T1[col]]


def _t001(col, event):
    return TABLE1_001[col]["times"][_EV[event]]


# Published values (analytic.published, typed from the papers): (item id, number key) ->
# (printed, status): "reproduced" means the paper's digits reproduce to half a unit,
# "explained" that an ERRATA.md entry says why not, "input"/"derived" that the number is an
# echo or closed-form arithmetic of given values.
PUBLISHED = {
    ("000-table1", "flat.T1*"): (_t000("flat", "T1*"), "reproduced"),
    ("000-table1", "1A.T1*"): (_t000("1A", "T1*"), "reproduced"),
    ("000-table1", "1B.T1*"): (_t000("1B", "T1*"), "reproduced"),
    ("000-table1", "2B.T1*"): (_t000("2B", "T1*"), "reproduced"),
    ("000-table1", "flat.u*"): (_t000("flat", "u*"), "reproduced"),
    ("000-table1", "2C.T1*"): (_t000("2C", "T1*"), "explained"),  # E-000-T1-CD: 3.6924
    ("000-table1", "H0"): ("209.44", "derived"),
    ("000-table1", "flat.w10"): ("0", "input"),
    ("000-table1", "flat.u0"): ("90", "input"),
    ("000-table1", "1A.w20"): (_t000("1A", "w20"), "derived"),
    ("000-figA1", "x_paper"): ("0.5", "derived"),
    ("001-table1", "10,-10/t_first_min_w1"): (_t001("10,-10", "t_first_min_w1"), "reproduced"),
    ("001-table1", "10,-10/t_sep"): (_t001("10,-10", "t_sep"), "reproduced"),
    ("001-table1", "10,-10/t_w3_zero"): (_t001("10,-10", "t_w3_zero"), "reproduced"),
    ("001-table1", "10,-10/dE_final"): (TABLE1_001["10,-10"]["dE"][1], "reproduced"),
    ("001-table1", "10,-10/dE_initial"): (TABLE1_001["10,-10"]["dE"][0], "derived"),
    ("001-table1", "T*/t_sep"): (_t001("T*", "t_sep"), "reproduced"),  # at 16.2203 N m
    ("001-table2", "50.5/t_sep"): (TABLE2_001[50.5][2], "reproduced"),
    ("001-table2", "50.5/t_min"): (TABLE2_001[50.5][1], "reproduced"),
    ("001-table2", "50.5/T1"): (TABLE2_001[50.5][0][0], "derived"),
    ("001-table2", "70/t_sep"): (TABLE2_001[70.0][2], "explained"),  # E-001-T2-times
    ("001-fig3", "T2"): ("100", "input"),
    ("001-fig4", "4a/t_w3_zero"): ("105", "chosen"),  # the torque is not printed
    ("001-fig9", "9a/mean_abs_diff"): ("7.0", "chosen"),  # the sampling is not printed
    ("001-fig10", "10b/mean_abs_diff"): ("16.4", "explained"),  # E-001-F10: cut, not rounded
}


@pytest.fixture(scope="module")
def report(quick_reproduction):
    path = os.path.join(quick_reproduction["out"], "report.json")
    with open(path) as fh:
        return json.load(fh)


def _numbers(report):
    return [(i["id"], n) for i in report["items"] for n in i["numbers"]]


def _number(report, item_id, key):
    item = next(i for i in report["items"] if i["id"] == item_id)
    return next(n for n in item["numbers"] if n["key"] == key)


@pytest.mark.parametrize("where", sorted(PUBLISHED))
def test_report_numbers_against_the_papers(report, where):
    printed, status = PUBLISHED[where]
    n = _number(report, *where)
    assert n["published"] == printed
    assert n["status"] == status, n
    if status == "explained":
        assert n["errata"] in report["errata"], n
    else:
        assert abs(n["computed"] - float(printed)) <= n["tolerance"] * (1 + 1e-9), n


def test_no_reproduced_number_beyond_half_a_unit(report):
    # A reproduced (or chosen) number lies within half a unit of its last printed digit,
    # or within a tolerance stated with its reason; anything beyond is explained by an
    # entry of ERRATA.md or it is UNEXPLAINED, which the report must not contain.
    for item_id, n in _numbers(report):
        if n["published"] is None:
            assert n["status"] == "computed-only"
            continue
        half = printed_tolerance(n["published"])
        if not math.isclose(n["tolerance"], half):
            assert n["tolerance_reason"], (item_id, n["key"])
        beyond = abs(n["computed"] - float(n["published"])) > n["tolerance"] * (1 + 1e-9)
        if n["status"] in AGREES:
            assert not beyond, (item_id, n["key"])
        if beyond:
            assert n["status"] == "explained" and n["errata"] in report["errata"], (
                item_id, n["key"])
        if n["status"] == "reproduced" and abs(n["computed"] - float(n["published"])) > half:
            # only a stated tolerance ("~", read off a figure) lets a number past half a unit
            assert n["tolerance_reason"], (item_id, n["key"])


def test_inputs_and_derived_values_are_not_counted_as_reproduced(report):
    for item_id, n in _numbers(report):
        if n["kind"] in ("input", "derived", "chosen"):
            assert n["status"] != "reproduced", (item_id, n["key"])
        if n["status"] == "reproduced":
            assert n["kind"] == "computed", (item_id, n["key"])


def test_counts_are_of_distinct_numbers(report):
    distinct = {s: set() for s in STATUSES}
    entries = dict.fromkeys(STATUSES, 0)
    for _, n in _numbers(report):
        computed = math.nan if n["computed"] is None else n["computed"]
        distinct[n["status"]].add((n["unit"], f"{computed:.10g}"))
        entries[n["status"]] += 1
    assert report["summary"] == {s: len(v) for s, v in distinct.items()}
    assert report["entries"] == entries
    assert report["summary"]["UNEXPLAINED"] == 0
    # T1* = 16.22 N m of the flat spin is printed six times (000 Table 1, its text, Figs.
    # 4, 5 and 10a-b) and counts once
    t1 = [n for _, n in _numbers(report) if n["published"] == "16.22"
          and n["status"] == "reproduced" and abs(n["computed"] - 16.2202203) < 1e-6]
    assert len(t1) >= 6
    assert report["summary"]["reproduced"] < report["entries"]["reproduced"]


def test_status_and_count_rules():
    # the rules on their own: a kind decides the status of a number within its tolerance
    def num(kind, computed, published="1.0", **kw):
        return Number("k", "label", computed, "s", published, kind=kind, **kw)

    assert num("computed", 1.04).status == "reproduced"
    assert num("computed", 1.06).status == "UNEXPLAINED"
    assert num("computed", 1.06, errata="E-x").status == "explained"
    assert num("input", 1.0).status == "input"
    assert num("derived", 1.0).status == "derived"
    assert num("chosen", 1.0).status == "chosen"
    assert num("derived", 1.2, errata="E-x").status == "explained"
    assert Number("k", "label", 3.0).status == "computed-only"
    with pytest.raises(ValueError, match="tolerance_reason"):
        num("computed", 1.0, tolerance=0.5)
    with pytest.raises(ValueError, match="kind"):
        num("measured", 1.0)
    items = [Item("a", "A", numbers=[num("computed", 1.01), num("computed", 1.01),
                                     num("input", 1.0)]),
             Item("b", "B", numbers=[num("computed", 1.01, published="1.01"),
                                     num("computed", 1.02)])]
    c = count_numbers(items)
    assert c["distinct"]["reproduced"] == 2 and c["entries"]["reproduced"] == 4
    assert c["distinct"]["input"] == 1


def test_report_items(report):
    assert report["errata_missing"] == []
    ids = [i["id"] for i in report["items"]]
    for expected in ("000-table1", "000-fig11", "000-figA1", "001-table2", "001-fig2",
                     "001-fig10", "001-border", "beyond-sphere", "beyond-inertial",
                     "beyond-frames"):
        assert expected in ids


def test_markdown_shows_every_figure(quick_reproduction, report):
    out = quick_reproduction["out"]
    md = open(os.path.join(out, "report.md"), encoding="utf-8").read()
    assert f"**{report['summary']['reproduced']} distinct published numbers reproduced**" in md
    assert f"{report['summary']['UNEXPLAINED']} unexplained" in md
    for item in report["items"]:
        for p in item["paths"]:
            assert f"]({p})" in md, p
            assert os.path.getsize(os.path.join(out, p)) > 5000, p
    for tag in report["errata"]:
        assert f'<a id="errata-{tag.lower()}"></a>' in md
    # every stated tolerance appears with its reason beside the value
    for _, n in _numbers(report):
        if n["tolerance_reason"]:
            assert n["tolerance_reason"] in md, n["key"]
