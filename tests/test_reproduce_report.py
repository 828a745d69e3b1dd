"""The reproduction report (issue 5): a reduced run (quick mode: small grids, short horizons,
shared with test_reproduce_000/001 through conftest.quick_reproduction) whose report.json
numbers are checked against published values transcribed here from the papers' text
(independently of the transcriptions in flatspin_jax/reproduce/), and whose report.md shows
every figure, counts no unexplained deviation and resolves every errata link."""

import json
import os

import pytest

# Published values, typed from ../shared/seeds/: (item id, number key) -> (printed, status)
# where status "ok" means the paper's digits reproduce and "explained" names the ERRATA.md
# entry that says why not.
PUBLISHED = {
    ("000-table1", "flat.T1*"): ("16.22", "ok"),
    ("000-table1", "1A.T1*"): ("18.98", "ok"),
    ("000-table1", "1B.T1*"): ("11.47", "ok"),
    ("000-table1", "2B.T1*"): ("2.245", "ok"),
    ("000-table1", "flat.u*"): ("23.22", "ok"),
    ("000-table1", "2C.T1*"): ("3.701", "explained"),  # E-000-T1-CD: 3.6924 by DOP853 too
    ("001-table1", "10,-10/t_first_min_w1"): ("20.133", "ok"),
    ("001-table1", "10,-10/t_sep"): ("35.6", "ok"),
    ("001-table1", "10,-10/t_w3_zero"): ("43.242", "ok"),
    ("001-table1", "10,-10/dE_final"): ("4.875", "ok"),
    ("001-table1", "T*/t_sep"): ("53.188", "explained"),  # E-001-T1-Tstar (T* digits)
    ("001-table2", "50.5/t_sep"): ("29.10", "ok"),
    ("001-table2", "50.5/t_min"): ("19.23", "ok"),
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
