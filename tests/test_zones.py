"""The zone map of 001 Fig. 2: the paper's zone descriptions, a DOP853 reference, the CLI.

Every engine call here has 256 cells (a 16 x 16 grid, or a point list padded to 256 by
:mod:`flatspin_jax.batch.zonemap`), so the lane loop compiles once for the whole file.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from reference import PAPER_INERTIA, RTOL, dE_sep, euler_rhs, flat_spin_state
from scipy.integrate import solve_ivp

from flatspin_jax.analytic import equatorial, minor_axis
from flatspin_jax.batch import zonemap
from flatspin_jax.cli import main
from flatspin_jax.physics.states import flat_spin

W0 = flat_spin(spin_rpm=5.0)


def polar(mag, minus_alpha_deg):
    a = math.radians(minus_alpha_deg)
    return (mag * math.cos(a), -mag * math.sin(a), 0.0)


@pytest.fixture(scope="module")
def small_map(paper_craft):
    return zonemap.zone_map(paper_craft, W0, grid=16)


# -- the normalized plane and T* -------------------------------------------------------


def test_t_star_and_mu_plane(paper_craft):
    ts = zonemap.t_star(paper_craft, W0)
    assert ts == pytest.approx(16.22, abs=0.005)  # 001 sec. 4: 16.2203 N m
    assert ts == pytest.approx(float(minor_axis.critical_torque(paper_craft, W0)[0]), rel=1e-6)
    assert zonemap.spin_rate(paper_craft, W0) == pytest.approx(5 * 2 * math.pi / 60)
    mu = zonemap.torque_to_mu(paper_craft, W0, [[ts, 0.0, 0.0], [10.0, -10.0, 0.0]])
    assert mu[0, 0] == pytest.approx(float(equatorial.mu1_star(paper_craft)), rel=1e-9)
    assert mu[1, 1] == pytest.approx(-10.0 / (300.0 * (math.pi / 6) ** 2))
    back = zonemap.mu_to_torque(paper_craft, W0, mu[:, :2])
    np.testing.assert_allclose(back, [[ts, 0.0], [10.0, -10.0]], rtol=1e-14, atol=1e-14)


def test_torque_grid_layout_and_errors():
    g = zonemap.torque_grid((1, 40), (-40, 40), 4, 5)
    assert g.torques.shape == (20, 3) and np.all(g.torques[:, 2] == 0)
    assert g.t1[0] == 1 and g.t1[-1] == 40 and g.t2[0] == -40 and g.t2[-1] == 40
    np.testing.assert_array_equal(g.torques[1 * 5 + 3, :2], [g.t1[1], g.t2[3]])  # row i n2 + j
    with pytest.raises(ValueError):
        zonemap.torque_grid((1, 40), (-40, 40), 1, 5)
    with pytest.raises(ValueError):
        zonemap.torque_grid((40, 1), (-40, 40), 4, 5)


# -- the paper's zone descriptions -------------------------------------------------------


def test_paper_zone_descriptions(paper_craft):
    ts = zonemap.t_star(paper_craft, W0)
    cases = [
        ((0.99 * ts, 0.0, 0.0), "no_recovery_periodic"),  # T1 axis below T* (001 sec. 3.2)
        ((1.01 * ts, 0.0, 0.0), "fast_recovery"),  # just above T*
        ((10.0, -10.0, 0.0), "fast_recovery"),  # the green dot, |T| < T* (001 sec. 4)
        (polar(16.0, 60.0), "fast_recovery"),  # 001 Table 2: fast up to -alpha = 60 deg
        (polar(16.0, 65.0), "slow_recovery"),  # 001 Table 2: slow from 65 deg on
        (polar(16.0, 70.0), "slow_recovery"),
        ((10.0, 10.0, 0.0), "no_recovery_divergent"),  # first quadrant (001 sec. 3.3)
        ((0.0, 10.0, 0.0), "no_recovery_periodic"),  # T2 axis (001 sec. 3.2)
        ((0.0, -10.0, 0.0), "no_recovery_periodic"),
        ((2.0, -3.0, 0.0), "slow_recovery"),  # crosses after 200 s (001 sec. 3.4): 637 s
    ]
    r = zonemap.classify_points(paper_craft, W0, [T for T, _ in cases])
    assert r.names() == [name for _, name in cases]
    assert r.ok.all()
    # Only the fourth-quadrant cell without a crossing by t_end ran on (to t_cap).
    np.testing.assert_array_equal(r.extended, [False] * 9 + [True])
    assert r.t_cap == zonemap.T_CAP and r.t_sep[-1] > r.t_end
    # t_sep of 001 Tables 1 and 2 (T = (10, -10): 35.6 s; |T| = 16 at 65, 70 deg).
    assert r.t_sep[2] == pytest.approx(35.6, abs=0.01)
    assert r.t_sep[4] == pytest.approx(39.91, abs=0.01)
    assert r.t_sep[5] == pytest.approx(50.87, abs=0.01)
    assert np.isnan(r.t_sep[0]) and np.isnan(r.t_sep[6])


# -- the DOP853 reference -----------------------------------------------------------------


def _reference_class(torque, t_end=200.0):
    """(class name, t_sep) by scipy DOP853 rtol 1e-12, stopped at the separatrix crossing
    (the class is fixed there): crossing before the 2nd w1 minimum = fast."""
    A, B, C = PAPER_INERTIA
    args = (A, B, C, *torque)

    def w1_rate(t, w, *a):
        return euler_rhs(t, w, *a)[0]

    w1_rate.direction = 1.0

    def sep(t, w, *a):
        return dE_sep(PAPER_INERTIA, w)

    sep.direction = -1.0
    sep.terminal = True
    sol = solve_ivp(euler_rhs, (0.0, t_end), flat_spin_state(5.0), method="DOP853",
                    rtol=RTOL, atol=1e-14, args=args, events=[w1_rate, sep])
    assert sol.status in (0, 1), sol.message
    mins = [t for t in sol.t_events[0] if t > 0]
    if not len(sol.t_events[1]):
        return "no_recovery", math.nan
    t_sep = float(sol.t_events[1][0])
    slow = len(mins) >= 2 and mins[1] < t_sep
    return ("slow_recovery" if slow else "fast_recovery"), t_sep


def test_zone_map_matches_dop853_reference(small_map):
    m = small_map
    assert sum(m.counts().values()) == 256 and m.ok.all()
    rng = np.random.default_rng(3)
    cells = rng.choice(256, size=40, replace=False)
    agree = 0
    for i in cells:
        name, t_sep = _reference_class(tuple(m.torques[i]), t_end=m.horizon()[i])
        got = zonemap.ZONE_NAMES[int(m.zone[i])]
        got = "no_recovery" if got.startswith("no_recovery") else got
        agree += got == name
        if got == name and math.isfinite(t_sep):
            assert m.t_sep[i] == pytest.approx(t_sep, rel=1e-6)
    assert agree / len(cells) >= 0.995


def test_fourth_quadrant_cells_run_on_to_their_crossing(small_map):
    """No cell of the map is left without a class: the six fourth-quadrant cells without a
    crossing by 200 s ran on (to T_CAP) and cross between 206 and 1447 s, after at least
    two w1 minima, so the one rule (recovery/classify.motion_code_of) makes them slow
    recoveries; each agrees with DOP853 (rtol 1e-12) on the class and on t_sep.

    t_sep tolerance: a bound on the two global errors, which on this near-periodic flow
    grow at most linearly with the steps taken: Taylor local tol 1e-13 over <= 520 steps
    (5e-11 of the rates), DOP853 rtol 1e-12 over <= 1700 steps (2e-9). At a transversal
    zero of dE_sep the crossing moves by that relative error of dE_sep's nutation
    amplitude divided by its rate there, about 1/(2 pi) of the nutation period (21 s):
    dt <~ 2e-9 x 3.3 s, i.e. < 4e-11 of t_sep >= 206 s. Asserted 1e-9 (25x margin);
    measured 4e-13 at most."""
    m = small_map
    ext = np.nonzero(m.extended)[0]
    assert ext.size == 6 and m.counts()["unresolved"] == 0
    assert np.all(m.zone[ext] == zonemap.SLOW_RECOVERY)
    assert np.all(m.t_sep[ext] > m.t_end) and np.all(m.horizon()[ext] == zonemap.T_CAP)
    # Those cells are all in the fourth quadrant, off the axes.
    assert np.all(m.torques[ext, 1] < 0) and np.all(m.torques[ext, 0] > 0)
    for i in ext:
        name, t_sep = _reference_class(tuple(m.torques[i]), t_end=zonemap.T_CAP)
        assert name == "slow_recovery"
        assert m.t_sep[i] == pytest.approx(t_sep, rel=1e-9), m.torques[i]


def test_unresolved_only_where_the_cap_is_reached(paper_craft):
    """T = (1, -0.5) N m crosses only at 7597 s: with the default cap it is a slow
    recovery; with t_cap = 1000 s it is ``unresolved`` (no class, counted apart), and
    with t_cap=None nothing runs on, so (1, -0.5) and (2, -3) (637 s) are unresolved at
    t_end; (10, -10) N m crosses at 35.6 s and is untouched by the cap."""
    pts = [(1.0, -0.5), (2.0, -3.0), (10.0, -10.0)]
    full = zonemap.classify_points(paper_craft, W0, pts)
    assert full.names() == ["slow_recovery"] * 2 + ["fast_recovery"]
    assert full.counts()["unresolved"] == 0
    assert full.t_sep[0] == pytest.approx(7596.95, abs=0.01)  # DOP853: 7596.9457 s
    capped = zonemap.classify_points(paper_craft, W0, pts, t_cap=1000.0)
    assert capped.names() == ["unresolved", "slow_recovery", "fast_recovery"]
    assert capped.counts()["unresolved"] == 1 and np.isnan(capped.t_sep[0])
    np.testing.assert_array_equal(capped.extended, [True, True, False])
    assert capped.t_sep[1] == full.t_sep[1]  # the same run, whatever the cap beyond it
    none = zonemap.classify_points(paper_craft, W0, pts, t_cap=None)
    assert none.names() == ["unresolved", "unresolved", "fast_recovery"]
    assert not none.extended.any() and none.t_cap is None
    with pytest.raises(ValueError, match="t_cap"):
        zonemap.classify_points(paper_craft, W0, pts, t_cap=-5.0)


def test_divergent_cells_grow_periodic_cells_do_not(small_map, paper_craft):
    """no_recovery_divergent: the rates grow (001 sec. 3.3, Fig. 3); on the axes they are
    periodic (001 sec. 3.2). The max of |w| over the windows [0, 50], ..., [150, 200] s
    rises window by window in every divergent cell checked (slowest for the smallest
    |T|: ~1 % per 50 s at T = (1, 2.7) N m) and is the same in each window on the axes."""
    A, B, C = PAPER_INERTIA

    def window_max(T):
        sol = solve_ivp(euler_rhs, (0.0, 200.0), flat_spin_state(5.0), method="DOP853",
                        rtol=1e-10, atol=1e-12, args=(A, B, C, *T), dense_output=True)
        ts = np.linspace(0.0, 200.0, 16001)
        w = np.linalg.norm(sol.sol(ts), axis=0)
        return np.array([w[(ts >= a) & (ts <= a + 50)].max() for a in (0, 50, 100, 150)])

    div = np.nonzero(small_map.zone == zonemap.NO_RECOVERY_DIVERGENT)[0]
    assert div.size > 0
    # A few cells spread over the zone by |T|, the smallest (slowest growth) included.
    order = div[np.argsort(np.linalg.norm(small_map.torques[div], axis=1))]
    for i in order[:: max(1, order.size // 4)]:
        m = window_max(small_map.torques[i])
        assert np.all(np.diff(m) > 0) and m[-1] / m[0] > 1.02, (small_map.torques[i], m)
    ts = zonemap.t_star(paper_craft, W0)
    for T in ((0.9 * ts, 0.0, 0.0), (0.0, 20.0, 0.0)):
        m = window_max(T)
        assert m.max() / m.min() < 1.005, (T, m)


# -- the CLI ------------------------------------------------------------------------------


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_grid_json_out_dir(capsys, tmp_path):
    out_dir = tmp_path / "sweep"
    rc, out, err = run(capsys, "zones", "--grid", "16", "--json", "--out", str(out_dir))
    assert rc == 0
    p = json.loads(out)
    assert sum(p["counts"].values()) == 256
    assert set(p["counts"]) == set(zonemap.ZONE_NAMES.values())
    for key in ("compile_s", "elapsed_s", "inertia", "spin_rpm", "grid", "t1_range",
                "t2_range", "t_end"):
        assert key in p
    assert p["grid"] == [16, 16] and p["t1_range"] == [1.0, 40.0] and p["t_end"] == 200.0
    assert (out_dir / "zones.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out_dir / "results.csv").exists() and (out_dir / "settings.json").exists()
    # The fourth-quadrant cells that ran on to --t-cap: their own sweep, and zones.csv.
    assert p["n_extended"] == 6 and p["counts"]["unresolved"] == 0
    assert p["t_cap"] == zonemap.T_CAP  # the CLI default is the library's
    # exactly those cells (the engine pads its batches itself, without running the padding)
    assert len((out_dir / "extended" / "results.csv").read_text().splitlines()) == 1 + 6
    import csv

    with open(out_dir / "zones.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 256
    late = [r for r in rows if float(r["horizon"]) == zonemap.T_CAP]
    assert len(late) == 6 and all(r["zone"] == "slow_recovery" for r in late)
    assert all(float(r["t_sep"]) > 200.0 for r in late)
    # The rerun resumes from the folder.
    rc, out2, _ = run(capsys, "zones", "--grid", "16", "--json", "--out", str(out_dir))
    assert rc == 0 and json.loads(out2)["counts"] == p["counts"]


def test_cli_points_in_input_order(capsys, tmp_path):
    csv = tmp_path / "pts.csv"
    csv.write_text("T1,T2,T3\n10,10,0\n10,-10,0\n6.7615,-14.5009,0\n16.5,0,0\n")
    rc, out, _ = run(capsys, "zones", "--points", str(csv), "--json")
    assert rc == 0
    p = json.loads(out)
    assert [c["motion"] for c in p["cells"]] == ["no_recovery_divergent", "fast_recovery",
                                                 "slow_recovery", "fast_recovery"]
    assert [c["torque"] for c in p["cells"]][:2] == [[10.0, 10.0, 0.0], [10.0, -10.0, 0.0]]
    assert p["cells"][0]["t_sep"] is None
    assert p["cells"][1]["t_sep"] == pytest.approx(35.6, abs=0.01)
    assert sum(p["counts"].values()) == 4
    # T3 is optional; the summary lists the cells.
    csv2 = tmp_path / "pts2.csv"
    csv2.write_text("T1,T2\n10,-10\n")
    rc, out, _ = run(capsys, "zones", "--points", str(csv2))
    assert rc == 0 and "fast_recovery" in out and "T = (10, -10, 0) N m" in out


def test_cli_plot_file_and_summary(capsys, tmp_path):
    png = tmp_path / "map.png"
    rc, out, _ = run(capsys, "zones", "--grid", "16", "--plot", str(png))
    assert rc == 0
    assert png.stat().st_size > 20_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "fast_recovery" in out and "%" in out and str(png) in out and "16.2202" in out


@pytest.mark.parametrize(
    "argv, csv_text, needle",
    [
        (["--points", "{csv}"], "T1,T3\n1,2\n", "header"),
        (["--points", "{csv}"], "T1,T2,T3\n1,x,0\n", "'x'"),
        (["--points", "{csv}"], "T1,T2,T3\n1,nan,0\n", "nan"),
        (["--points", "{csv}"], "T1,T2,T3\n", "no torques"),
        (["--t1-range", "5", "5"], None, "LO < HI"),
        (["--t2-range", "3", "-3"], None, "LO < HI"),
        (["--t1-range", "0", "40"], None, "positive"),
        (["--t1-range", "-2", "40"], None, "positive"),
        (["--grid", "1"], None, "at least 2"),
        (["--grid", "4", "5", "6"], None, "N1 N2"),
        (["--grid", "x"], None, "'x'"),
        (["--t-end", "nan"], None, "nan"),
        (["--t-end", "-1"], None, "positive"),
        (["--t-cap", "-1"], None, "--t-cap must be positive"),
        (["--num-processes", "2", "--process-id", "2"], None, "--process-id must be in [0, 2)"),
        (["--num-processes", "0"], None, "positive integer"),
        (["--spin-rpm", "0"], None, "zero"),
        (["--points", "{csv}", "--plot", "a.png"], "T1,T2\n1,2\n", "--points"),
    ],
)
def test_cli_bad_input_exits_2(capsys, tmp_path, argv, csv_text, needle):
    csv = tmp_path / "bad.csv"
    if csv_text is not None:
        csv.write_text(csv_text)
    rc, out, err = run(capsys, "zones", *[a.replace("{csv}", str(csv)) for a in argv])
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and needle in err


def test_unfinished_cells_are_counted_apart_and_drawn(paper_craft):
    """A 50-step budget cuts off part of the map: those cells are ``unfinished`` in the
    zones, the counts and the picture (its own colour), never a zone of motion."""
    from flatspin_jax.app.plots import plot_zone_map

    m = zonemap.zone_map(paper_craft, W0, grid=16, max_steps=50)
    cut = ~m.ok
    assert cut.any() and (~cut).any()
    assert np.all(m.zone[cut] == zonemap.UNFINISHED)
    assert m.counts()["unfinished"] == int(cut.sum())
    assert sum(m.counts().values()) == 256
    fig = plot_zone_map(m)
    drawn = np.asarray(fig.axes[0].collections[0].get_array()).reshape(16, 16).T
    codes = sorted(zonemap.ZONE_NAMES)
    np.testing.assert_array_equal(np.asarray(codes)[drawn], m.grid())
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_points_with_negative_T1_take_their_mirror_zone(capsys, tmp_path):
    """`zones --points` with T1 < 0: (-10, -10) N m is the mirror of (10, 10) N m (rotation
    by pi about z, batch/taylor.py) and divergent like it, not run on to t_cap."""
    pts = tmp_path / "pts.csv"
    pts.write_text("T1,T2\n-10,-10\n10,10\n-10,10\n10,-10\n")
    assert main(["zones", "--points", str(pts), "--json"]) == 0
    cells = json.loads(capsys.readouterr().out)["cells"]
    assert [c["motion"] for c in cells] == ["no_recovery_divergent"] * 2 + ["fast_recovery"] * 2
    assert cells[2]["t_sep"] == cells[3]["t_sep"]
