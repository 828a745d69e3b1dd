"""The thruster-design job behind ``flatspin design``: one call from a spacecraft and a
thruster to a recommended firing direction, with the evidence an engineer needs to trust it.

Steps (each reported, each with its figure or table):

1. the critical torque T1* on the minor axis (000 eqs. 25-27), for scale;
2. the recommended thruster direction: least residual dE_max(inf) with a fast recovery
   over the mounting cone (design.thruster), and its recovery timeline (events.py) from
   the search's own solve of its answer;
3. the burn for that direction: the earliest cut-off after which the free motion keeps
   its nutation <= nu_max (design.burn), with the propellant it costs; beside it the
   direction that needs the least propellant;
4. robustness: the robust direction (design.robust's one robust search, over Monte-Carlo
   samples of the inertias, the initial nutation, the thrust error and the misalignment:
   the best fraction of fast recoveries, then the least residual), and both it and the
   recommended direction judged over 10^4 independent samples (design.monte_carlo);
5. the largest normalised sensitivities (sensitivity.py);
6. the Pareto front |T| vs dE_max(inf) and t_sep (design.pareto) with this thruster marked.

Steps 2, 3 (its burn), 5 and 4 run in order; the least-propellant direction, the
landscape and step 6, which do not need the recommended direction, and then their figures
and the Monte-Carlo of the recommended direction run in a second thread beside them (on a
cold cache the two compile side by side; the numbers are those of a run in sequence; the
two threads draw their figures one at a time). Figures go to the output folder;
:func:`run_design` returns a JSON-ready dict. The grids, bisections and samples of every
step run on the Taylor batch engine (batch.grid, batch.taylor), the gradient searches
and the answers' margins on the diffrax evaluator (recovery.evaluate), so the job
compiles each kind of solve once per batch-size bucket; results pass from step to step
instead of being solved again.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

__all__ = ["DesignConfig", "run_design", "design_lines"]


@dataclass(frozen=True)
class DesignConfig:
    """Inputs of the design job, SI units. Defaults: the papers' spacecraft (A, B, C =
    200, 300, 400 kg m^2) in a 5 rpm flat spin about +z, a 20 N thruster 0.8 m up the
    major axis firing in the x-y plane (|T| = 16 N m, 001 Table 2's magnitude), a 30 deg
    mounting cone around the direction that makes alpha = -45 deg, hydrazine Isp 220 s,
    a 5 deg bound on the final nutation."""

    inertia: tuple = (200.0, 300.0, 400.0)  # A < B < C [kg m^2]
    spin_rpm: float = 5.0  # flat spin about +z [rpm]; negative: about -z
    position_m: tuple = (0.0, 0.0, 0.8)  # thruster position r in the body frame [m]
    force_n: float = 20.0  # thrust F [N]
    nominal_direction: tuple = (-0.70710678, -0.70710678, 0.0)  # unit d0 (normalised)
    cone_deg: float = 30.0  # mounting cone half-angle around d0 [deg]
    isp_s: float = 220.0  # specific impulse [s]
    nu_max_deg: float = 5.0  # bound on the nutation after cut-off [deg]
    t_end_s: float = 200.0  # simulation horizon [s]
    robust_spread: float = 0.05  # +- relative inertia uncertainty per axis
    robust_samples: int = 256  # Monte-Carlo samples of the robust search, per direction
    robust_nutation_deg: float = 1.0  # largest initial nutation of the samples [deg]
    seed: int = 0  # of the Monte-Carlo samples (the robust search's: seed + 1)
    mc_samples: int = 10_000  # Monte-Carlo samples judging both candidates (0: none)
    mc_thrust_sigma: float = 0.02  # 1-sigma relative thrust error of the Monte-Carlo
    mc_misalignment_deg: float = 0.5  # 1-sigma misalignment per axis [deg]
    landscape_n: int = 21  # landscape grid per tilt axis
    search_starts: int = 4  # Adam starts of the direction searches
    search_steps: int = 100  # at most this many Adam steps per search
    search_tol_deg: float = 0.01  # converged when no start moves more in one step [deg]
    pareto: bool = True  # compute the Pareto front

    @classmethod
    def from_file(cls, path: str, **overrides) -> "DesignConfig":
        """Read a JSON object whose keys are field names of this class. Every error names
        the file (and the field, from :meth:`__post_init__`)."""
        try:
            with open(path) as fh:
                data = json.load(fh)
        except OSError as err:
            raise ValueError(f"config {path}: cannot read: {err.strerror}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"config {path}: not valid JSON: {err}") from None
        if not isinstance(data, dict):
            raise ValueError(f"config {path}: the config must be a JSON object, got "
                             f"{type(data).__name__}")
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"config {path}: unknown config keys {unknown}")
        data.update({k: v for k, v in overrides.items() if v is not None})
        try:
            return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
        except ValueError as err:
            raise ValueError(f"config {path}: {err}") from None

    def __post_init__(self):
        # JSON and Python both hand over bools as numbers (True == 1) and strings or None
        # where a number was meant: each field is checked for its type first, so the
        # message names the field instead of a comparison failing deep in the job.
        def number(name):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise ValueError(f"{name} must be a number, got {v!r} ({type(v).__name__})")
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")
            return float(v)

        def integer(name, lo, hi=None):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral):
                raise ValueError(f"{name} must be an integer, got {v!r} ({type(v).__name__})")
            if v < lo or (hi is not None and v > hi):
                span = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
                raise ValueError(f"{name} must be an integer {span}, got {v!r}")

        def within(name, lo, hi, *, open_below=False, unit=""):
            """``name`` in [lo, hi) (in (lo, hi) when ``open_below``)."""
            v = number(name)
            if not ((lo < v if open_below else lo <= v) and v < hi):
                raise ValueError(f"{name} must be in {'(' if open_below else '['}{lo:g}, "
                                 f"{hi:g}){unit}, got {getattr(self, name)!r}")

        def vec(name, n):
            v = getattr(self, name)
            if not isinstance(v, (tuple, list)) or len(v) != n or any(
                    isinstance(x, bool) or not isinstance(x, numbers.Real)
                    or not math.isfinite(x) for x in v):
                raise ValueError(f"{name} needs {n} finite numbers, got {v!r}")

        vec("inertia", 3)
        vec("position_m", 3)
        vec("nominal_direction", 3)
        if not any(self.nominal_direction):
            raise ValueError("nominal_direction is the zero vector: no direction to fire in")
        for name in ("force_n", "isp_s", "t_end_s"):
            if not number(name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if number("spin_rpm") == 0:
            raise ValueError("spin_rpm must be nonzero [rpm] (there is no flat spin at 0), "
                             "got 0")
        within("cone_deg", 0, 90)
        within("nu_max_deg", 0, 90, open_below=True)
        within("robust_spread", 0, 0.5)
        within("robust_nutation_deg", 0, 90)
        integer("robust_samples", 1)
        integer("mc_samples", 0, 1_000_000)
        within("mc_thrust_sigma", 0, 0.3)
        within("mc_misalignment_deg", 0, 10, unit=" deg")
        integer("seed", 0)
        integer("search_starts", 1)
        integer("search_steps", 1)
        integer("landscape_n", 3, 201)
        if not number("search_tol_deg") > 0:
            raise ValueError(f"search_tol_deg must be positive, got {self.search_tol_deg!r}")
        if not isinstance(self.pareto, bool):
            raise ValueError(f"pareto must be true or false, got {self.pareto!r}")


#: Adam steps of the least-propellant search. Its best start settles within ~10 steps and
#: the others creep along a valley towards it (the paper craft's defaults: t_off after
#: 20, 30 and 60 steps 36.990870, 36.990870 and 36.990866 s, tilt -2.5314, -2.5314 and
#: -2.5303 deg), so 30 steps cost half of 60 for 4e-6 s of the cut-off.
_BURN_STEPS = 30


def _f(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _vec(v):
    return [float(x) for x in np.asarray(v)]


class _Log:
    def __init__(self, progress):
        self.progress = progress
        self.t0 = time.perf_counter()

    def __call__(self, msg):
        if self.progress:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {msg}", flush=True)


def run_design(cfg: DesignConfig, out_dir: str, *, progress: bool = True) -> dict:
    """Run the design job (module docstring) and write its figures to ``out_dir``."""

    from ..analytic.minor_axis import critical_torque
    from ..design.sensitivity import top_sensitivities
    from ..physics.body import Spacecraft
    from ..physics.states import flat_spin
    from ..physics.torque import Thruster

    log = _Log(progress)
    os.makedirs(out_dir, exist_ok=True)
    craft = Spacecraft(*cfg.inertia)
    omega0 = flat_spin(spin_rpm=abs(cfg.spin_rpm), axis=1 if cfg.spin_rpm > 0 else -1)
    thruster = Thruster(cfg.position_m, cfg.force_n, cfg.nominal_direction,
                        cone_half_angle_deg=cfg.cone_deg, isp=cfg.isp_s)
    nu_max = math.radians(cfg.nu_max_deg)
    figures = {}
    report = {"config": dataclasses.asdict(cfg), "out": out_dir, "figures": figures}

    t_star, u_star = critical_torque(craft, omega0)
    T0 = thruster.torque()
    report["critical"] = {"T1_star": _f(t_star), "u_star_deg": _f(np.degrees(float(u_star))),
                          "thruster_torque_magnitude_max": _f(
                              cfg.force_n * np.linalg.norm(cfg.position_m))}
    report["nominal"] = {"direction": _vec(thruster.direction()), "torque": _vec(T0)}
    log(f"T1* = {float(t_star):.3f} N m; nominal thruster torque |T| = "
        f"{float(np.linalg.norm(np.asarray(T0))):.3f} N m")

    # The least-propellant search, the landscape and the Pareto front do not depend on
    # the recommended direction: they run in a second thread beside the main line of
    # steps 2-5, followed there by the recommended direction's Monte-Carlo once the main
    # line has the direction (XLA compiles and runs outside
    # Python's lock, so the two threads compile and compute side by side; one thread
    # compiles a program both need: flatspin_jax/programs.py). Each step's numbers are
    # those of a run in sequence; only the progress lines interleave.
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="flatspin-design")
    # The recommended answer (report["recommended"], its tilt_deg [deg] among it), for the
    # side thread's figures and its Monte-Carlo.
    answer = Future()
    side = pool.submit(_side_steps, craft, omega0, thruster, cfg, log, answer, out_dir)
    try:
        table = _main_steps(craft, omega0, thruster, cfg, log, out_dir, report, figures,
                            nu_max, answer, lambda: side.result()[3])
        lean, land_png, pf, _, pareto_png = side.result()
    finally:
        if not answer.done():  # the main line failed before its answer: release the side
            answer.set_exception(RuntimeError("no recommended direction"))
        pool.shutdown(wait=True, cancel_futures=True)
    report["sensitivity"] = table
    report["top_sensitivities"] = top_sensitivities(table, n=6)
    report["least_propellant"] = {k: (list(v) if isinstance(v, tuple) else v)
                                  for k, v in lean._asdict().items()}
    figures["landscape"] = land_png
    if pf is not None:
        report["pareto"] = pf.to_json()
        figures["pareto"] = pareto_png
    report["elapsed_s"] = round(time.perf_counter() - log.t0, 1)
    with open(os.path.join(out_dir, "design.json"), "w") as fh:
        json.dump(_clean(report), fh, indent=1, allow_nan=False)
    return _clean(report)


#: pyplot keeps one registry of open figures for the process: the two threads of the
#: job draw their figures one at a time.
_PYPLOT = threading.Lock()


def _side_steps(craft, omega0, thruster, cfg, log, answer, out_dir):
    """The steps run beside the main line: those that do not need the recommended
    direction, the least-propellant direction (design.burn), the objective landscape
    over the cone (design.thruster) and the Pareto front (design.pareto; None without
    it), then, once the future ``answer`` has the recommended direction's report entry,
    their figures (landscape.png, pareto.png) and the Monte-Carlo of the recommended
    direction (:func:`_mc_judge`; None without it). Returns (lean, landscape figure path,
    Pareto front, Monte-Carlo, Pareto figure path or None). Their own progress lines are left
    out (they would interleave with the main line's)."""
    import matplotlib.pyplot as plt

    from ..design.burn import burn_search
    from ..design.thruster import cone_landscape
    from . import plots

    def abandoned():  # the main line failed: its error is the job's, stop here
        return answer.done() and answer.exception() is not None

    log(f"(alongside) least-propellant direction with final nutation <= "
        f"{cfg.nu_max_deg:g} deg ...")
    lean = burn_search(craft, omega0, thruster, nu_max_deg=cfg.nu_max_deg, t_end=cfg.t_end_s,
                       progress=False, n_starts=cfg.search_starts,
                       max_steps=min(cfg.search_steps, _BURN_STEPS), tol_deg=cfg.search_tol_deg)
    if abandoned():
        return None
    log(f"(alongside) objective landscape over the cone ({cfg.landscape_n}^2 directions) ...")
    land = cone_landscape(craft, omega0, thruster, n=cfg.landscape_n, t_end=cfg.t_end_s)
    pf = None
    if cfg.pareto and not abandoned():
        from ..design.pareto import pareto_front

        log("(alongside) Pareto front |T| vs dE_max(inf) and t_sep ...")
        # One start per magnitude and objective (the best grid local minimum): on the
        # paper craft the front is the same as with three (every dE_max(inf), t_sep and
        # alpha equal to the printed 5 digits, measured) at a third of the Adam lanes.
        pf = pareto_front(craft, omega0, t_end=cfg.t_end_s, progress=False, max_starts=1)
    rec = answer.result()
    # The figures are drawn here, beside the main line's robust search (XLA, outside
    # Python's lock), rather than after it.
    land_png = os.path.join(out_dir, "landscape.png")
    with _PYPLOT:
        plt.close(plots.plot_cone_landscape(land, optimum_tilt_deg=tuple(rec["tilt_deg"]),
                                            path=land_png))
    pareto_png = None
    if pf is not None:
        pareto_png = os.path.join(out_dir, "pareto.png")
        with _PYPLOT:
            plt.close(plots.plot_pareto(pf, mark={"magnitude": rec["torque_magnitude"],
                                                  "dE_max_final": rec["dE_max_final"],
                                                  "t_sep": rec["events"]["t_sep"]},
                                        path=pareto_png))
    mc = None
    if cfg.mc_samples:
        log(f"(alongside) Monte-Carlo of the recommended direction ({cfg.mc_samples} "
            "samples) ...")
        mc = _mc_judge(craft, thruster, rec["tilt_deg"], cfg)
    log("(alongside) done")
    return lean, land_png, pf, mc, pareto_png


def _main_steps(craft, omega0, thruster, cfg, log, out_dir, report, figures, nu_max, answer,
                recommended_mc):
    """Steps 2-5 of the module docstring, in order: the recommended direction (its report
    entry, with its tilt [deg], also set on the future ``answer``), its burn and trajectory
    figure, the sensitivities there (returned: the table of sensitivity.py), robustness (into
    ``report``; ``recommended_mc()`` waits for the side thread's Monte-Carlo of the
    recommended direction). The sensitivities run here rather than beside: the side
    thread's steps take ~1 s longer than these (measured, warm)."""
    import matplotlib.pyplot as plt

    from ..design.burn import burn_trajectory, evaluate_burns
    from ..design.sensitivity import prefetch_thruster_sensitivity, thruster_sensitivity_table
    from ..design.thruster import thruster_search
    from ..physics.torque import torque_polar_angles
    from ..physics.units import rpm_to_rad_s
    from . import plots

    progress = log.progress
    # 2. the recommended direction: least dE_max(inf) with a fast recovery.
    log("thruster direction: least residual dE_max(inf) with a fast recovery ...")
    best = thruster_search(craft, omega0, thruster, t_end=cfg.t_end_s, progress=progress,
                           n_starts=cfg.search_starts, max_steps=cfg.search_steps,
                           tol_deg=cfg.search_tol_deg)
    # The sensitivities' Jacobian program (step 5; its shapes do not depend on the
    # answer) loads or compiles in the background while the burn and the trajectory run.
    # Not earlier: tracing takes turns (programs.py), and the searches' programs come first.
    prefetch_thruster_sensitivity(craft, rpm_to_rad_s(abs(cfg.spin_rpm)), thruster,
                                  t_end=cfg.t_end_s)
    T = np.asarray(best.torque)
    magnitude, alpha, elevation = torque_polar_angles(T)
    m = best.evaluation.metrics  # the search's own solve of its answer
    rec = {
        "tilt_deg": list(best.tilt_deg), "direction": list(best.direction),
        "position_m": list(best.position), "torque": list(best.torque),
        "torque_magnitude": _f(magnitude),
        "alpha_deg": _f(np.degrees(float(alpha))),
        "elevation_deg": _f(np.degrees(float(elevation))),
        "motion": best.motion, "dE_max_final": _f(m.dE_max_final),
        "events": {k: _f(getattr(m, k)) for k in
                   ("t_first_min_w1", "w1_first_min", "t_sep", "w1_at_sep", "t_w3_zero",
                    "t_w2_zero", "t_s")},
        "converged": bool(best.converged), "steps": int(best.steps),
    }
    report["recommended"] = rec
    answer.set_result(rec)
    log(f"recommended tilt {best.tilt_deg[0]:+.2f}, {best.tilt_deg[1]:+.2f} deg: "
        f"dE_max(inf) = {rec['dE_max_final']:.4f} N m, t_sep = {rec['events']['t_sep']:.2f} s")

    # 3. its burn (the least-propellant direction: _side_steps).
    bm = evaluate_burns(craft, omega0, np.asarray(best.torque), nu_max=nu_max,
                        t_end=cfg.t_end_s)
    found = bool(bm.found)
    t_off = float(bm.t_off) if found else None
    rec["burn"] = {
        "nu_max_deg": cfg.nu_max_deg, "found": found, "t_off": _f(bm.t_off) if found else None,
        "propellant_kg": _f(thruster.propellant(bm.t_off)) if found else None,
        "nu_final_deg": _f(np.degrees(bm.nu_final)) if found else None,
        "sep_margin": _f(bm.sep_margin) if found else None,
        "spin_rate_x_rpm": _f(bm.w1_at_off * 30 / math.pi) if found else None,
    }
    # Trajectory with the burn cut at t_off (free motion after it) for the figure.
    t_plot = cfg.t_end_s if t_off is None else min(cfg.t_end_s, 1.5 * t_off)
    tr = burn_trajectory(craft, omega0, T, t_off if t_off is not None else cfg.t_end_s,
                         t_end=t_plot)
    with _PYPLOT:
        plt.close(plots.plot_design_trajectory(tr["times"], tr["omegas"], tr["dE_max"],
                                               tr["coast_nutation_deg"], rec["events"],
                                               t_off=t_off, nu_max_deg=cfg.nu_max_deg,
                                               dE_max_final=rec["dE_max_final"],
                                               path=os.path.join(out_dir, "trajectory.png")))
    figures["trajectory"] = os.path.join(out_dir, "trajectory.png")

    # 5. the sensitivities at the recommended direction (Omega0 = the flat spin's rate).
    log("sensitivities at the recommended direction (forward-mode Jacobian) ...")
    table = thruster_sensitivity_table(craft, rpm_to_rad_s(abs(cfg.spin_rpm)), thruster,
                                       np.radians(np.asarray(best.tilt_deg, dtype=float)),
                                       t_end=cfg.t_end_s)

    # 4. robustness.
    report["robust"] = _robustness(craft, omega0, thruster, best, cfg, log, recommended_mc)
    return table


def _mc_samples(craft, cfg, n, seed):
    """``n`` Monte-Carlo samples (design.monte_carlo) of the job's uncertainty model:
    each inertia +- ``robust_spread``, initial nutation 0-``robust_nutation_deg`` at a
    random phase about the flat spin's axis, thrust error and misalignment."""
    from ..design.monte_carlo import MonteCarloSpec, monte_carlo_samples
    from ..physics.units import rpm_to_rad_s

    spec = MonteCarloSpec(n=int(n), spread=float(cfg.robust_spread),
                          nutation_deg=float(cfg.robust_nutation_deg),
                          thrust_sigma=float(cfg.mc_thrust_sigma),
                          misalignment_deg=float(cfg.mc_misalignment_deg), seed=int(seed))
    samples = monte_carlo_samples(craft, spec,
                                  H0=float(craft.C) * rpm_to_rad_s(abs(cfg.spin_rpm)))
    if cfg.spin_rpm < 0:  # the samples nutate about +z; mirror them for a spin about -z
        samples = samples._replace(omega0=samples.omega0 * np.array([1.0, 1.0, -1.0]))
    return samples


def _uncertainty_text(spec) -> str:
    return (f"each inertia +-{100 * spec.spread:g} %, initial nutation 0-"
            f"{spec.nutation_deg:g} deg at a random phase, thrust error "
            f"{100 * spec.thrust_sigma:g} % and misalignment {spec.misalignment_deg:g} deg "
            "per axis (1 sigma)")


def _robustness(craft, omega0, thruster, best, cfg, log, recommended_mc):
    """The robust tilt and the recommended tilt under uncertainty. Robust tilt: the
    package's one robust search, :func:`design.robust.robust_thruster`, over
    ``cfg.robust_samples`` Monte-Carlo samples (seed ``cfg.seed + 1``): the best fraction
    of fast recoveries in the cone (within design.monte_carlo.P_FAST_TOLERANCE), then the
    least mean dE_max(inf) over the fast samples. Both tilts are then judged over
    ``cfg.mc_samples`` independent samples (seed ``cfg.seed``), so the search's choice is
    not judged on the samples it was chosen on."""

    from ..design.robust import robust_thruster
    from ..recovery.classify import MOTION_NAMES

    samples = _mc_samples(craft, cfg, cfg.robust_samples, cfg.seed + 1)
    log(f"robust search: {cfg.robust_samples} Monte-Carlo samples per direction ...")
    # its larger engine batches on the program of the Monte-Carlos that follow
    res = robust_thruster(craft, omega0, thruster, samples, best.tilt_deg, t_end=cfg.t_end_s,
                          share_cases=cfg.mc_samples or None)
    rp = res["recommended"]
    nominal_design = {"tilt_deg": list(map(float, rp.x)), "dE_nominal": best.dE_max_final,
                      "dE_mean_fast": _f(rp.objective), "fast_fraction": float(rp.fraction)}
    robust = None
    if res["robust"] is not None:
        pt, nom = res["robust"], res["nominal"]
        robust = {"tilt_deg": pt.x.tolist(),
                  "direction": _vec(thruster.direction(np.deg2rad(np.asarray(pt.x)))),
                  "torque": _vec(nom.torque),
                  "dE_nominal": _f(nom.dE_max_final), "motion_nominal": MOTION_NAMES[int(nom.code)],
                  "dE_mean_fast": _f(pt.objective), "fast_fraction": float(pt.fraction)}
    out = {"samples": {"n": int(cfg.robust_samples), "seed": int(cfg.seed) + 1,
                       **{k: v for k, v in samples.spec._asdict().items()
                          if k not in ("n", "seed")}},
           "best_fast_fraction": res["best_fraction"], "fraction_cap": res["fraction_cap"],
           "recommended_under_uncertainty": nominal_design, "robust_optimum": robust}
    L = [f"Robust search ({cfg.robust_samples} Monte-Carlo samples: "
         f"{_uncertainty_text(samples.spec)})",
         "  recommended  tilt {:+.2f}, {:+.2f} deg: fast in {:.1f} % of the samples, "
         "dE_max(inf) mean {} N m over them".format(
             *nominal_design["tilt_deg"], 100 * nominal_design["fast_fraction"],
             _s4(nominal_design["dE_mean_fast"]))]
    if robust is None:
        L.append("  no direction in the cone recovers fast in any sample")
    else:
        out["cross_loss"] = {
            "robust_at_nominal": (robust["dE_nominal"] or math.nan) - nominal_design["dE_nominal"],
            "fast_fraction_gain": robust["fast_fraction"] - nominal_design["fast_fraction"]}
        L += ["  robust tilt  {:+.2f}, {:+.2f} deg: fast in {:.1f} %, dE_max(inf) mean {} N m "
              "over them; at nominal conditions {} N m ({})".format(
                  *robust["tilt_deg"], 100 * robust["fast_fraction"],
                  _s4(robust["dE_mean_fast"]), _s4(robust["dE_nominal"]),
                  robust["motion_nominal"].replace("_", " ")),
              "  (the best fraction of fast recoveries in the cone, within {:g} points, then "
              "the least mean residual)".format(100 * (res["best_fraction"]
                                                       - res["fraction_cap"]))]
    if cfg.mc_samples:
        log(f"Monte-Carlo: {cfg.mc_samples} samples per candidate direction (the "
            "recommended one alongside) ...")
        judged = {}
        if robust is not None and not np.allclose(robust["tilt_deg"], best.tilt_deg):
            judged["robust"], _ = _mc_judge(craft, thruster, robust["tilt_deg"], cfg)
        judged["recommended"], spec = recommended_mc()
        judged = {k: judged[k] for k in ("recommended", "robust") if k in judged}
        out["monte_carlo"], mc_lines = _mc_ranking(judged, spec)
        L += mc_lines
    out["lines"] = L
    return out


def _mc_judge(craft, thruster, tilt, cfg):
    """The tilt [deg] judged over the job's ``cfg.mc_samples`` Monte-Carlo samples (seed
    ``cfg.seed``: every candidate under the same samples; design.monte_carlo: inertias,
    nutation amplitude and phase, thrust error and misalignment) with the batch engine's
    converged residuals. Returns (JSON dict, the samples' spec)."""

    from ..design.monte_carlo import monte_carlo

    samples = _mc_samples(craft, cfg, cfg.mc_samples, cfg.seed)
    d = np.asarray(thruster.direction(np.deg2rad(np.asarray(tilt, dtype=float))))
    r = monte_carlo(samples, np.asarray(thruster.position), float(thruster.force), d,
                    t_end=cfg.t_end_s)
    return dict(r.to_json(), tilt_deg=[float(v) for v in tilt]), samples.spec


def _mc_ranking(judged, spec):
    """Rank the judged candidates ({name: :func:`_mc_judge` dict}) by
    design.monte_carlo.robustness_keys (P(fast) first, within its tolerance, then the
    mean dE_max(inf)). Returns (JSON dict, report lines)."""
    from ..design.monte_carlo import P_FAST_TOLERANCE, robustness_keys

    names = list(judged)
    p = np.array([judged[k]["p_fast"] for k in names])
    dE = np.array([math.nan if judged[k]["dE_mean"] is None else judged[k]["dE_mean"]
                   for k in names])
    key_f, key_o = robustness_keys(p, dE, float(np.max(p)) - P_FAST_TOLERANCE)
    order = [names[i] for i in np.lexsort((key_o, key_f))]
    pct = f"{100 * spec.confidence:g} %"
    L = [f"Monte-Carlo ({spec.n} samples, independent of the search's: "
         f"{_uncertainty_text(spec)})"]
    for name in judged:
        j = judged[name]
        lo, hi = j["p_fast_interval"]
        L.append("  {:<11}  tilt {:+.2f}, {:+.2f} deg: P(fast) {:.1f} % [{:.1f}, {:.1f}] ({}), "
                 "dE_max(inf) mean {}, 95th percentile {} N m ({:.1f} s)".format(
                     name, *j["tilt_deg"], 100 * j["p_fast"], 100 * lo, 100 * hi, pct,
                     _s4(j["dE_mean"]), _s4(j["dE_p95"]), j["elapsed_s"]))
    if len(judged) > 1:
        L.append(f"  by P(fast) (within {100 * P_FAST_TOLERANCE:g} points), then the mean "
                 f"residual: the {order[0]} direction")
    return {"spec": spec._asdict(), "candidates": judged, "ranking": order}, L


def _clean(obj):
    """JSON-ready: numpy and JAX scalars to floats, NaN/inf to None, tuples to lists."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (bool, str)) or obj is None:
        return obj
    if isinstance(obj, int):
        return obj
    try:
        arr = np.asarray(obj)
    except Exception:  # noqa: BLE001 - anything else is shown by its text
        return str(obj)
    if arr.ndim == 0:
        if arr.dtype == bool:
            return bool(arr)
        if np.issubdtype(arr.dtype, np.integer):
            return int(arr)
        v = float(arr)
        return v if math.isfinite(v) else None
    return _clean(arr.tolist())


def design_lines(r: dict) -> list[str]:
    """The human-readable report of :func:`run_design`."""
    c, rec = r["config"], r["recommended"]
    ev, burn = rec["events"], rec["burn"]
    L = [
        "Flat-spin recovery: thruster design",
        "  spacecraft  A, B, C = {:g}, {:g}, {:g} kg m^2, flat spin {:g} rpm about the major "
        "axis z".format(*c["inertia"], c["spin_rpm"]),
        "  thruster    F = {:g} N at r = ({:g}, {:g}, {:g}) m, Isp = {:g} s, cone {:g} deg "
        "around d0 = ({:.3f}, {:.3f}, {:.3f})".format(
            c["force_n"], *c["position_m"], c["isp_s"], c["cone_deg"],
            *r["nominal"]["direction"]),
        f"  T1* (least torque on the minor axis x alone that recovers) = "
        f"{r['critical']['T1_star']:.3f} N m",
        "",
        "Recommended firing direction (least residual nutation energy with a fast recovery)",
        "  direction   d = ({:+.4f}, {:+.4f}, {:+.4f}) (body frame), tilt {:+.2f}, {:+.2f} "
        "deg from d0".format(*rec["direction"], *rec["tilt_deg"]),
        "  torque      T = r x F d = ({:+.3f}, {:+.3f}, {:+.3f}) N m, |T| = {:.3f} N m, "
        "alpha = {:.2f} deg".format(*rec["torque"], rec["torque_magnitude"], rec["alpha_deg"]),
        f"  recovery    {rec['motion'].replace('_', ' ')}: the spin axis leaves the major "
        "axis within the first nutation cycle",
        "  timeline    w1 least at {} s; separatrix crossed (spin now about the minor axis "
        "x) at {} s; w3 = 0 at {} s".format(*(_s(ev[k]) for k in
                                              ("t_first_min_w1", "t_sep", "t_w3_zero"))),
        f"  residual    dE_max(inf) = {rec['dE_max_final']:.4f} N m (H^2/2A - E, the "
        "nutation energy left; 0 = pure spin about x)",
    ]
    if burn["found"]:
        L += [
            f"  burn        cut off at t_off = {burn['t_off']:.2f} s: final nutation "
            f"{burn['nu_final_deg']:.2f} deg (bound {burn['nu_max_deg']:g} deg), spin about "
            f"x {burn['spin_rate_x_rpm']:.1f} rpm",
            f"  propellant  {burn['propellant_kg']:.3f} kg (F t_off / (Isp g0)); recovery "
            f"margin at cut-off {burn['sep_margin']:.3f} (1 = pure spin, 0 = separatrix)",
        ]
    else:
        L.append(f"  burn        nutation stays above {burn['nu_max_deg']:g} deg within "
                 f"{c['t_end_s']:g} s: lengthen --t-end or relax --nu-max")
    lp = r["least_propellant"]
    if lp.get("t_off") is not None and math.isfinite(lp["t_off"]):
        L += ["", "Least-propellant direction (final nutation <= {:g} deg)".format(
            c["nu_max_deg"]),
            "  direction   d = ({:+.4f}, {:+.4f}, {:+.4f}), tilt {:+.2f}, {:+.2f} deg".format(
                *lp["direction"], *lp["tilt_deg"]),
            f"  burn        t_off = {lp['t_off']:.2f} s, propellant {lp['propellant_kg']:.3f} "
            f"kg, final nutation {lp['nu_final_deg']:.2f} deg"]
    if r.get("robust"):
        L += [""] + r["robust"]["lines"]
    if r.get("top_sensitivities"):
        L += ["", "Largest sensitivities at the recommended direction (elasticity: % change "
              "of the result per % change of the input; per deg for angles)"]
        for s in r["top_sensitivities"]:
            L.append("  {:<14s} w.r.t. {:<10s} {:+9.3f}".format(s["metric"], s["parameter"],
                                                                s["elasticity"]))
    if r.get("pareto"):
        L += ["", "Pareto front (the best equatorial torque at each |T|; this thruster makes "
              f"|T| = {rec['torque_magnitude']:.3f} N m): |T| [N m] -> dE_max(inf) [N m], "
              "t_sep [s]"]
        for p in r["pareto"]["front"]:
            L.append("  {:7.3f} -> {:.4f}, {:.2f} (alpha {:.2f} deg)".format(
                p["magnitude"], p["dE_max_final"], p["t_sep"], p["alpha_deg"]))
    L += ["", "Figures: " + ", ".join(r["figures"].values()),
          f"JSON: {os.path.join(r['out'], 'design.json')}; elapsed {r['elapsed_s']:.0f} s"]
    return L


def _s(x):
    return "--" if x is None else f"{x:.2f}"


def _s4(x):
    return "--" if x is None else f"{x:.4f}"
