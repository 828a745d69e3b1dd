"""The flatspin command: JSON keys and values, summaries, figures, and bad input."""

import json
import os
import subprocess
import sys

import pytest

from flatspin_jax.cli import main

SIM_KEYS = {"motion", "t_first_min_w1", "w1_first_min", "t_sep", "w1_at_sep", "t_w3_zero",
            "t_w2_zero", "t_s", "dE_max_initial", "dE_max_final"}
CRIT_KEYS = {"T1_star", "u_star_deg", "delta_E_max", "Omega_c2", "I_ref", "u_sep_deg",
             "mu1_star"}


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_simulate_json_matches_001_table1(capsys):
    rc, out, err = run(capsys, "simulate", "--torque", "10", "-10", "--json")
    assert rc == 0 and err == ""
    p = json.loads(out)
    assert SIM_KEYS <= set(p)
    assert p["motion"] == "fast_recovery"
    # 001 Table 1, column T = {10, -10}.
    assert p["t_first_min_w1"] == pytest.approx(20.133, abs=0.01)
    assert p["t_sep"] == pytest.approx(35.6, abs=0.01)
    assert p["t_w3_zero"] == pytest.approx(43.242, abs=0.01)
    assert p["t_w2_zero"] == pytest.approx(47.317, abs=0.01)
    assert p["t_s"] == pytest.approx(31.365, abs=0.01)
    assert p["dE_max_initial"] == pytest.approx(54.831, abs=1e-3)
    assert p["dE_max_final"] == pytest.approx(4.875, rel=0.01)


def test_simulate_no_recovery_gives_nulls(capsys):
    rc, out, _ = run(capsys, "simulate", "--torque", "10", "10", "0", "--json")
    p = json.loads(out)
    assert rc == 0 and p["motion"] == "no_recovery"
    for key in ("t_sep", "w1_at_sep", "t_w3_zero", "t_w2_zero", "t_s", "dE_max_final"):
        assert p[key] is None


def test_simulate_summary_and_plot(capsys, tmp_path):
    png = tmp_path / "rec.png"
    rc, out, _ = run(capsys, "simulate", "--torque", "10", "-10", "--plot", str(png))
    assert rc == 0
    assert "fast_recovery" in out and "separatrix" in out
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_critical_json_matches_000_table1(capsys):
    rc, out, _ = run(capsys, "critical", "--json")
    p = json.loads(out)
    assert rc == 0 and CRIT_KEYS <= set(p)
    assert p["T1_star"] == pytest.approx(16.22, abs=0.005)
    assert p["u_star_deg"] == pytest.approx(23.22, abs=0.005)
    assert p["u_sep_deg"] == pytest.approx(10.93, abs=0.005)
    assert p["Omega_c2"] == pytest.approx(0.05832, abs=5e-6)
    assert p["delta_E_max"] == pytest.approx(54.831, abs=5e-4)


def test_critical_nutated_state_has_no_u_sep(capsys):
    # 000 Table 1 case 1C (nu_MAX = 20 deg): w = (0.2068, 0, 0.5133) rad/s, T1* = 14.12 N m.
    rc, out, _ = run(capsys, "critical", "--omega0", "0.20679", "0", "0.51329", "--json")
    p = json.loads(out)
    assert rc == 0 and p["u_sep_deg"] is None
    assert p["T1_star"] == pytest.approx(14.12, abs=0.01)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--torque", "10", "nan"], "nan"),
        (["simulate", "--torque", "10", "inf"], "inf"),
        (["simulate", "--torque", "10", "x"], "'x'"),
        (["simulate", "--torque", "1", "2", "3", "4"], "got 4"),
        (["simulate", "--torque", "1"], "got 1"),
        (["simulate"], "--torque"),
        (["simulate", "--torque", "1", "2", "--t-end", "0"], "--t-end"),
        (["simulate", "--torque", "1", "2", "--t-end", "-5"], "-5"),
        (["simulate", "--torque", "1", "2", "--inertia", "300", "200", "400"], "A=300"),
        (["simulate", "--torque", "1", "2", "--inertia", "100", "200", "400"], "triangle"),
        (["simulate", "--torque", "1", "2", "--inertia", "1", "2"], "--inertia"),
        (["simulate", "--torque", "1", "2", "--spin-rpm", "0"], "zero"),
        (["simulate", "--torque", "1", "2", "--omega0", "0", "0", "0"], "zero"),
        (["simulate", "--torque", "1", "2", "--omega0", "1", "0", "0"], "major axis"),
        (["simulate", "--torque", "1", "2", "--spin-rpm", "5", "--omega0", "0", "0", "1"],
         "not allowed"),
        (["critical", "--inertia", "200", "300", "nan"], "nan"),
        (["critical", "--spin-rpm", "abc"], "abc"),
        ([], "subcommand"),
        (["nonsense"], "nonsense"),
    ],
)
def test_bad_input_one_line_exit_2(capsys, argv, needle):
    rc, out, err = run(capsys, *argv)
    assert rc == 2
    assert out == ""  # no partial JSON
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0]
    assert "Traceback" not in err


def test_bad_input_in_a_real_process_has_no_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "flatspin_jax.cli", "simulate", "--torque", "1", "nan", "--json"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["optimize", "--magnitude", "-1"], "--magnitude"),
        (["optimize", "--objective", "fastest"], "fastest"),
        (["optimize", "--magnitude", "nan"], "nan"),
        (["sensitivity", "--torque", "1", "2", "3", "4"], "got 4"),
        (["sensitivity", "--omega0", "0.1", "0", "0.5"], "pure flat spin"),
    ],
)
def test_bad_input_optimize_sensitivity(capsys, argv, needle):
    rc, out, err = run(capsys, *argv)
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and needle in err


def test_optimize_without_a_fast_direction_exits_2(capsys):
    # 5 N m is below the least fast |T| of the paper craft (12.4 N m, min_torque.py).
    rc, out, err = run(capsys, "optimize", "--magnitude", "5", "--quiet")
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "no fast-recovery direction" in err


def test_optimize_residual_json(capsys):
    rc, out, _ = run(capsys, "optimize", "--magnitude", "16", "--json", "--quiet")
    p = json.loads(out)
    assert rc == 0 and {"alpha_deg", "torque", "dE_max_final", "t_sep", "motion"} <= set(p)
    assert -51.0 <= p["alpha_deg"] <= -50.5 and p["motion"] == "fast_recovery"
    assert p["dE_max_final"] == pytest.approx(1.1251, rel=1e-3)


def test_reproduce_cli_one_item(tmp_path, capsys):
    # One cheap item through the command: report.md / report.json written, counts printed.
    rc = main(["reproduce", "--paper", "beyond", "--only", "beyond-inertial", "--out",
               str(tmp_path), "--json"])
    assert rc == 0
    r = json.loads(capsys.readouterr().out)
    assert [i["id"] for i in r["items"]] == ["beyond-inertial"]
    assert r["summary"]["UNEXPLAINED"] == 0
    assert (tmp_path / "report.md").stat().st_size > 500
    assert (tmp_path / "beyond_inertial_attitude.png").stat().st_size > 10_000


def test_reproduce_cli_unknown_item_exits_2(tmp_path, capsys):
    assert main(["reproduce", "--paper", "beyond", "--only", "no-such-item", "--out",
                 str(tmp_path)]) == 2
    assert "no item named" in capsys.readouterr().err


def test_compilation_cache_folder_and_opt_out(tmp_path):
    # The CLI (not the library) turns on JAX's persistent cache in $XDG_CACHE_HOME/
    # flatspin_jax; --no-cache and FLATSPIN_NO_CACHE=1 leave the folder untouched.
    def run_critical(home, *extra, env_extra=None):
        env = {k: v for k, v in os.environ.items() if k != "FLATSPIN_NO_CACHE"}
        env.update({"XDG_CACHE_HOME": str(home), **(env_extra or {})})
        proc = subprocess.run([sys.executable, "-m", "flatspin_jax.cli", *extra, "critical",
                               "--json"], capture_output=True, text=True, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr
        folder = home / "flatspin_jax"
        return sorted(p.name for p in folder.iterdir()) if folder.exists() else []

    assert run_critical(tmp_path / "on")  # entries written
    assert run_critical(tmp_path / "flag", "--no-cache") == []
    assert run_critical(tmp_path / "env", env_extra={"FLATSPIN_NO_CACHE": "1"}) == []


def test_a_kept_program_is_found_again_by_a_new_process(tmp_path):
    # flatspin_jax/programs.py keys a program by what it depends on; a key that moved
    # between processes (a memory address, an unordered set in it) would write a new file
    # on every run instead of reading the first.
    env = {k: v for k, v in os.environ.items() if k != "FLATSPIN_NO_CACHE"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    folder = tmp_path / "flatspin_jax"

    def simulate():
        proc = subprocess.run([sys.executable, "-m", "flatspin_jax.cli", "simulate", "--torque",
                               "10", "-10", "--t-end", "60", "--json"], capture_output=True,
                              text=True, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr
        kept = {p.name: p.stat().st_mtime_ns for p in folder.glob("program-*.bin")}
        return json.loads(proc.stdout), kept

    first, kept = simulate()
    # the exported program and its executable (programs.py)
    assert len(kept) == 2 and all(k.startswith("program-simulate-") for k in kept)
    second, kept_again = simulate()
    assert kept_again == kept  # read (the executable loaded), not written again
    for key in ("motion", "t_sep", "t_w3_zero", "dE_max_final", "t_s"):
        assert second[key] == first[key], key  # the same program on the same inputs
