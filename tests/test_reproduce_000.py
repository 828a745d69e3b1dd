"""Paper 000 reproduction items (flatspin_jax.reproduce.paper000), all built once in quick
mode: every PNG is written, no number deviates without an ERRATA.md tag, and Table 1 matches
the published values (analytic.published, as in tests/test_analytic_000.py; rows C/D and
2A's Omega_c^2 explained by E-000-T1-w10 and E-000-T1-CD)."""

import os
import re

import pytest

from flatspin_jax.analytic.published import TABLE1_000, TABLE1_001
from flatspin_jax.reproduce.common import AGREES, Item

ERRATA = os.path.join(os.path.dirname(__file__), os.pardir, "ERRATA.md")


@pytest.fixture(scope="module")
def items(quick_reproduction):
    """This paper's items of the shared quick reproduction (conftest.py)."""
    return {k: v for k, v in quick_reproduction["items"].items() if k.startswith("000-")}


def test_items_in_paper_order(items):
    assert list(items) == ["000-table1", "000-fig3", "000-fig4", "000-fig5", "000-fig6",
                           "000-fig8", "000-fig10", "000-fig11", "000-fig12", "000-fig13",
                           "000-fig14", "000-fig15", "000-figA1"]
    for key, item in items.items():
        assert isinstance(item, Item) and item.id == key
        assert item.seconds > 0 and item.caption


def test_pngs_written(items):
    for item in items.values():
        assert item.paths
        for p in item.paths:
            assert p.endswith(".png") and os.path.getsize(p) > 10_000, p


def test_no_unexplained_numbers(items):
    bad = [(i.id, n.key, n.published, n.computed) for i in items.values() for n in i.numbers
           if n.status == "UNEXPLAINED"]
    assert not bad
    for item in items.values():
        assert any(n.published is not None for n in item.numbers) or item.id == "000-fig3"


def test_errata_tags_exist(items):
    text = open(ERRATA, encoding="utf-8").read()
    known = set(re.findall(r"### (E-[0-9A-Za-z.-]*[0-9A-Za-z])", text))
    for item in items.values():
        for n in item.numbers:
            if n.status == "explained":
                assert n.errata in known, (item.id, n.key, n.errata)


#: 000 Table 1 as printed (analytic.published): case -> (u0 deg, Omega_c^2, T1* N m, u* deg).
TABLE1 = {case: tuple(float(v) for v in row[3:]) for case, row in TABLE1_000.items()}
# The values the equations give where the printed digits differ (ERRATA.md E-000-T1-CD).
DERIVED = {("1C", "Oc2"): 0.053765, ("1C", "u*"): 20.513, ("2A", "Oc2"): 0.051195,
           ("2C", "Oc2"): 0.035102, ("2C", "T1*"): 3.6924, ("2C", "u*"): 6.3527}


def test_table1_against_published(items):
    nums = {n.key: n for n in items["000-table1"].numbers}
    for case, values in TABLE1.items():
        for col, pub in zip(("u0", "Oc2", "T1*", "u*"), values, strict=True):
            n = nums[f"{case}.{col}"]
            assert float(n.published) == pub
            derived = DERIVED.get((case.replace("D", "C"), col))
            if derived is None:
                assert n.status in AGREES, (case, col, n.computed)
                # the printed initial states are given or closed forms of nu_MAX and H0
                want = "computed" if col in ("Oc2", "T1*", "u*") else n.kind
                assert n.kind == want and n.kind in ("computed", "input", "derived")
            else:
                assert n.status == "explained" and n.errata == "E-000-T1-CD"
                assert n.computed == pytest.approx(derived, abs=1.5e-6 if col == "Oc2" else 1e-3)
    for case in ("1C", "1D"):
        assert nums[f"{case}.w10"].errata == "E-000-T1-w10"
        assert abs(nums[f"{case}.w10"].computed) == pytest.approx(0.206785, abs=1e-6)
    # simulated thresholds bracket the analytic T1* (bisection, quick mode)
    for case in ("flat", "1C", "2C"):
        sim = nums[f"{case}.T1_sim"]
        assert sim.computed == pytest.approx(nums[f"{case}.T1*"].computed, abs=1e-3)


def test_key_figure_numbers(items):
    nums = {(i.id, n.key): n for i in items.values() for n in i.numbers}
    assert nums[("000-fig6", "u_sep")].status == "reproduced"  # 10.93 deg
    assert nums[("000-fig12", "t_w1_max")].status == "reproduced"  # about 5.6 s
    assert nums[("000-table1", "flat.u0")].status == "input"  # 90 deg, a definition
    assert nums[("000-fig4", "T_max")].status == "derived"  # A dE / I_ref, eq. 22
    # t_u0 is 001 Table 1's t(w3 = 0) of the same run (E-000-F11)
    t_w3_001 = float(TABLE1_001["T*"]["times"][2])
    assert nums[("000-fig11", "t_u0")].computed == pytest.approx(t_w3_001, abs=2e-3)
    assert nums[("000-fig8", "1D.u_max")].computed == pytest.approx(96.098, abs=5e-4)
    assert nums[("000-fig15", "nu_u0")].computed == pytest.approx(77.886, abs=5e-3)
    assert nums[("000-fig10", "max_dw1")].computed < 1e-9
