"""`flatspin design`, the main job: a reduced run (few starts and steps, small
landscape, a robust search over two Monte-Carlo samples, no Pareto front) through the
CLI, checked against what numpy and the definitions give independently: T = r x F d,
|d| = 1 inside the mounting cone, the propellant F t_off / (Isp g0), the JSON keys the
README documents; bad configs exit 2 with one line."""

import json
import math

import numpy as np
import pytest

from flatspin_jax import cli
from flatspin_jax.design.monte_carlo import P_FAST_TOLERANCE

G0 = 9.80665


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    out = tmp_path_factory.mktemp("design")
    cfg = out / "config.json"
    cfg.write_text(json.dumps({"landscape_n": 5, "robust_samples": 2, "search_starts": 1,
                               "search_steps": 25, "pareto": False,
                               "mc_samples": 64}))
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["design", "--config", str(cfg), "--out", str(out), "--json"])
    assert rc == 0
    return json.loads(buf.getvalue()), out


def test_recommended_direction_and_torque(design):
    r, _ = design
    rec, c = r["recommended"], r["config"]
    d = np.asarray(rec["direction"])
    assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-12)
    d0 = np.asarray(c["nominal_direction"]) / np.linalg.norm(c["nominal_direction"])
    assert math.degrees(math.acos(np.clip(d @ d0, -1, 1))) <= c["cone_deg"] + 1e-9
    T = np.cross(np.asarray(c["position_m"]), c["force_n"] * d)
    np.testing.assert_allclose(rec["torque"], T, atol=1e-9)
    assert rec["motion"] == "fast_recovery"
    # The default thruster (r along z, thrust in the x-y plane) reduces to the equatorial
    # residual problem at |T| = 16 N m: 001 Table 2's best rows, -alpha ~ 50.5-51 deg
    # (the reduced search stops within 0.5 deg of the converged -50.80 deg).
    assert rec["torque_magnitude"] == pytest.approx(16.0, abs=1e-6)
    assert abs(rec["alpha_deg"] + 50.8) < 0.5
    assert rec["dE_max_final"] == pytest.approx(1.1251, rel=0.01)
    ev = rec["events"]
    assert ev["t_first_min_w1"] < ev["t_sep"] < ev["t_w3_zero"]


def test_burn_and_propellant(design):
    r, _ = design
    b, c = r["recommended"]["burn"], r["config"]
    assert b["found"] and b["t_off"] > r["recommended"]["events"]["t_sep"]
    assert b["propellant_kg"] == pytest.approx(c["force_n"] * b["t_off"] / (c["isp_s"] * G0),
                                               rel=1e-12)
    assert b["nu_final_deg"] == pytest.approx(c["nu_max_deg"], abs=1e-6)
    # Recovery margin at cut-off = cos^2 of the final nutation (body.coast_nutation_angle).
    assert b["sep_margin"] == pytest.approx(math.cos(math.radians(b["nu_final_deg"])) ** 2,
                                            abs=1e-9)
    lp = r["least_propellant"]
    assert lp["t_off"] <= b["t_off"] + 1e-9  # least propellant never costs more


def test_robustness_sensitivity_figures(design):
    r, out = design
    rob = r["robust"]
    assert rob["samples"]["n"] == 2
    rd, ro = rob["recommended_under_uncertainty"], rob["robust_optimum"]
    assert rd["fast_fraction"] in (0.0, 0.5, 1.0)  # two samples
    # The robust tilt reaches the best fast fraction of the cone (within the tolerance:
    # the cap) and, among directions with it, the least mean residual over the fast
    # samples: never worse than the recommended direction by these keys.
    cap = rob["fraction_cap"]
    assert cap == pytest.approx(rob["best_fast_fraction"] - P_FAST_TOLERANCE)
    assert ro["fast_fraction"] >= cap
    if rd["fast_fraction"] >= cap:
        assert ro["dE_mean_fast"] <= rd["dE_mean_fast"] + 1e-9
    mc = rob["monte_carlo"]
    assert mc["spec"]["n"] == 64 and "recommended" in mc["candidates"]
    for j in mc["candidates"].values():
        lo, hi = j["p_fast_interval"]
        assert lo <= j["p_fast"] <= hi and j["n_fast"] == round(64 * j["p_fast"])
    # The ranking: P(fast) within the tolerance of the best, then the mean residual.
    p_best = max(j["p_fast"] for j in mc["candidates"].values())
    first = mc["candidates"][mc["ranking"][0]]
    assert first["p_fast"] >= p_best - P_FAST_TOLERANCE
    for j in mc["candidates"].values():
        if j["p_fast"] >= p_best - P_FAST_TOLERANCE:
            assert first["dE_mean"] <= j["dE_mean"]
    assert len(r["top_sensitivities"]) == 6
    assert {"metric", "parameter", "elasticity"} <= set(r["top_sensitivities"][0])
    for name in ("trajectory", "landscape"):
        p = out / f"{name}.png"
        assert p.stat().st_size > 10_000
    saved = json.loads((out / "design.json").read_text())
    assert saved["recommended"]["torque"] == r["recommended"]["torque"]


@pytest.mark.parametrize("argv, needle", [
    (["design", "--force", "-3"], "force_n"),
    (["design", "--cone", "95"], "cone"),
    (["design", "--inertia", "300", "200", "400"], "A < B < C"),
    (["design", "--config", "/nonexistent/cfg.json"], "No such file"),
    # |T| = 0.16 N m, far below T1* = 16.2 N m: nothing in the cone recovers fast
    (["design", "--force", "0.2", "--no-pareto"], "no fast recovery"),
])
def test_bad_design_input_exits_2(argv, needle, capsys, tmp_path):
    assert cli.main(argv + ["--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flatspin: error:") and needle in err and err.count("\n") == 1
