"""The reproduction report: a reduced run (quick mode: small grids, short horizons, shared
with test_reproduce_000/001 through conftest.quick_reproduction) whose report.json numbers
are checked against the papers' printed values (flatspin_jax.analytic.published), and whose
report.md shows every figure, counts no unexplained deviation and resolves every errata
link."""

import json
import os

import pytest

from flatspin_jax.analytic.published import (
    TABLE1_000,
    TABLE1_000_COLUMNS,
    TABLE1_001,
    TABLE1_001_EVENTS,
    TABLE2_001,
)

_T1 = dict(zip(TABLE1_000_COLUMNS, range(len(TABLE1_000_COLUMNS)), strict=True))
_EV = {key: i for i, (key, _) in enumerate(TABLE1_001_EVENTS)}


def _t000(case, col):
    return TABLE1_000[case][_T1[col]]


def _t001(col, event):
    return TABLE1_001[col]["times"][_EV[event]]


# Published values (analytic.published, typed from the papers): (item id, number key) ->
# (printed, status) where status "ok" means the paper's digits reproduce and "explained"
# names the ERRATA.md entry that says why not.
PUBLISHED = {
    ("000-table1", "flat.T1*"): (_t000("flat", "T1*"), "ok"),
    ("000-table1", "1A.T1*"): (_t000("1A", "T1*"), "ok"),
    ("000-table1", "1B.T1*"): (_t000("1B", "T1*"), "ok"),
    ("000-table1", "2B.T1*"): (_t000("2B", "T1*"), "ok"),
    ("000-table1", "flat.u*"): (_t000("flat", "u*"), "ok"),
    ("000-table1", "2C.T1*"): (_t000("2C", "T1*"), "explained"),  # E-000-T1-CD: 3.6924
    ("001-table1", "10,-10/t_first_min_w1"): (_t001("10,-10", "t_first_min_w1"), "ok"),
    ("001-table1", "10,-10/t_sep"): (_t001("10,-10", "t_sep"), "ok"),
    ("001-table1", "10,-10/t_w3_zero"): (_t001("10,-10", "t_w3_zero"), "ok"),
    ("001-table1", "10,-10/dE_final"): (TABLE1_001["10,-10"]["dE"][1], "ok"),
    ("001-table1", "T*/t_sep"): (_t001("T*", "t_sep"), "explained"),  # E-001-T1-Tstar
    ("001-table2", "50.5/t_sep"): (TABLE2_001[50.5][2], "ok"),
    ("001-table2", "50.5/t_min"): (TABLE2_001[50.5][1], "ok"),
}


@pytest.fixture(scope="module")
def report(quick_reproduction):
    path = os.path.join(quick_reproduction["out"], "report.json")
    with open(path) as fh:
        return json.load(fh)


def _number(report, item_id, key):
    item = next(i for i in report["items"] if i["id"] == item_id)
    return next(n for n in item["numbers"] if n["key"] == key)


@pytest.mark.parametrize("where", sorted(PUBLISHED))
def test_report_numbers_against_the_papers(report, where):
    printed, status = PUBLISHED[where]
    n = _number(report, *where)
    assert n["published"] == printed
    assert n["status"] in ("ok", "explained")
    if status == "ok":
        # Within half a unit of the last printed digit (Table 2 times: one unit, the
        # convention of tests/test_paper_001.py).
        digits = len(printed.split(".")[1]) if "." in printed else 0
        assert abs(n["computed"] - float(printed)) <= 10.0 ** -digits * 1.0001, n
    else:
        assert n["errata"] in report["errata"], n


def test_report_has_no_unexplained_deviation(report):
    assert report["summary"]["UNEXPLAINED"] == 0
    assert report["summary"]["ok"] > 100
    assert report["errata_missing"] == []
    ids = [i["id"] for i in report["items"]]
    for expected in ("000-table1", "000-fig11", "000-figA1", "001-table2", "001-fig2",
                     "001-fig10", "beyond-sphere", "beyond-inertial", "beyond-frames"):
        assert expected in ids


def test_markdown_shows_every_figure(quick_reproduction, report):
    out = quick_reproduction["out"]
    md = open(os.path.join(out, "report.md"), encoding="utf-8").read()
    assert "0 unexplained" in md
    for item in report["items"]:
        for p in item["paths"]:
            assert f"]({p})" in md, p
            assert os.path.getsize(os.path.join(out, p)) > 5000, p
    for tag in report["errata"]:
        assert f'<a id="errata-{tag.lower()}"></a>' in md
