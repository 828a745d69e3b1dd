"""The ``flatspin`` command. SI units throughout; ``--json`` for scripting.

Subcommands
-----------
``design``    the main job: thruster firing direction, burn, propellant, robustness,
              sensitivities and figures for a spacecraft in a flat spin
``optimize``  torque direction searches: residual (least dE_max(inf) at |T|), min-torque,
              pareto (|T| against dE_max(inf) and t_sep)
``sensitivity`` normalised elasticities of T1*, t_sep, dE_max(inf) and the margins
``reproduce`` every table and figure of both papers, with a published-vs-computed report
``critical``  critical minor-axis torque T1* of a flat spin or nutated state (000 eqs. 25-27)
``simulate``  one recovery under a constant body-fixed torque: events, class, dE_max(inf)
``demo``      the papers' craft at 5 rpm: T1*, then the recoveries of 001 Table 1, figures
``zones``     the zone map of 001 Fig. 2 over a (T1, T2) grid, or the zones of listed torques;
              ``--metric dE_max`` adds the converged dE_max(inf) of the fast cells and the
              least of it on circles of constant |T|
``plan``      a craft already in a flat spin: which of its own thrusters to fire, when and
              for how long (constant, duty-cycled, synchronous firing), least propellant

Bad input exits with status 2 and one line on stderr naming the bad value, before any
work starts: types and finiteness of every number, output folders and figure paths
(created or probed first), and plausible magnitudes - inertias and rates that float64
carries, a normalised torque mu = |T_j|/(I_j Omega0^2) (001 eq. 47) neither above
MU_MAX nor, for ``simulate``, so small that its events are solver noise, and a zone run
whose cells would spend the whole Taylor-step budget (``zones --max-steps``).

Compilation cache: the command keeps JAX's persistent compilation cache in
``$XDG_CACHE_HOME/flatspin_jax`` (default ``~/.cache/flatspin_jax``), so a second run
loads the compiled solvers instead of compiling them again (``flatspin design``: minutes
cold, seconds warm), and keeps the traced and lowered forms of its large programs beside
it (flatspin_jax/programs.py: ``program-*.bin``), so a warm run skips tracing and lowering
too. ``--no-cache`` or ``FLATSPIN_NO_CACHE=1`` turns both off; delete the folder to clear
it. The library itself changes no JAX setting; only this command does.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time

DEFAULT_INERTIA = (200.0, 300.0, 400.0)
DEFAULT_SPIN_RPM = 5.0
DEFAULT_T_END = 200.0
DEFAULT_ZONE_GRID = 128
DEFAULT_T_CAP = 12800.0  # batch.zonemap.T_CAP, without importing it (and JAX) at start-up
# batch.zonemap.DEFAULT_CIRCLES, CIRCLE_STEP_DEG and RESIDUAL_CAP, likewise
DEFAULT_CIRCLES = (10.0, 16.0, 20.0, 30.0)
DEFAULT_CIRCLE_STEP = 0.05
DEFAULT_RESIDUAL_CAP = 3200.0


class CLIError(Exception):
    """A user error: reported as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block
        raise CLIError(message)


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


# -- output paths, checked before any work ----------------------------------------------

_PLOT_FORMATS = {"", ".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif",
                 ".tiff", ".webp", ".pgf", ".raw", ".rgba"}


def _probe_writable(flag: str, folder: str, shown: str):
    # os.access says yes to root on a read-only mount and knows nothing of /proc: a real
    # file created and removed is the only answer that matches what the write will meet.
    import tempfile

    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".flatspin-probe-"):
            pass
    except OSError as err:
        raise CLIError(f"{flag} {shown!r}: cannot write there: "
                       f"{err.strerror or err}") from None


def check_out_dir(flag: str, path: str | None):
    """Make sure output folder ``path`` exists (created now) and takes files, before any
    work starts: a run of minutes must not end in a failed write."""
    if path is None:
        return
    if os.path.exists(path) and not os.path.isdir(path):
        raise CLIError(f"{flag} {path!r} is a file, not a folder")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as err:
        raise CLIError(f"{flag} {path!r}: cannot create the folder: "
                       f"{err.strerror or err}") from None
    _probe_writable(flag, path, path)


def check_out_file(flag: str, path: str | None):
    """Make sure figure ``path`` can be written (its folder exists and takes files, the
    name is not a folder, matplotlib knows the extension) before any work starts."""
    if path is None:
        return
    if os.path.isdir(path):
        raise CLIError(f"{flag} {path!r} is a folder, not a file name")
    ext = os.path.splitext(path)[1].lower()
    if ext not in _PLOT_FORMATS:
        raise CLIError(f"{flag} {path!r}: unknown figure format {ext!r} (use .png, .pdf or "
                       ".svg)")
    folder = os.path.dirname(path) or "."
    if not os.path.isdir(folder):
        raise CLIError(f"{flag} {path!r}: folder {folder!r} does not exist")
    _probe_writable(flag, folder, path)


# -- plausible magnitudes ------------------------------------------------------------------

#: Relative tolerance of the float64 solves (recovery.simulate.SolverOptions).
SOLVER_RTOL = 1e-10
#: The torque's effect over the horizon, mu Omega0 t_end (the rate change it builds up,
#: relative to Omega0; mu = max_j |T_j| / (I_j Omega0^2), 001 eq. 47), must exceed the
#: solver's relative error by this factor. Measured on the paper craft at 5 rpm, T2 = 0:
#: the first w1 minimum is off by ~2.7 s x rtol / (mu Omega0 t_end) (1e-6 N m: 1.4e-4 s,
#: 1e-7 N m: 1.3e-3 s, 1e-12 N m: 2.3 s against 15.588 s); 1e4 x rtol keeps event times
#: within ~3e-4 s, below the float32 figure of SolverOptions.
NOISE_FACTOR = 1e4
#: Above this mu the torque alone reaches the spin rate in 1e-6 of a spin radian: the
#: spin no longer matters (no flat-spin recovery to study) and the rates the torque builds
#: over the horizon leave any sensible range.
MU_MAX = 1e6
#: The fewest Taylor steps per radian of spin the batch engine took over 200 s on the paper
#: craft (5, 20, 50 rpm; the least, 0.17, on a torque too small to recover; cells that
#: oscillate need up to ~9): a lower bound of the cost of a cell that does not recover.
MIN_STEPS_PER_RADIAN = 0.15


def _spin_of(craft, omega0) -> float:
    import numpy as np

    inertia = np.array([float(craft.A), float(craft.B), float(craft.C)])
    return float(np.linalg.norm(inertia * np.asarray(omega0, dtype=float)) / inertia[2])


def check_torque_scale(craft, omega0, torques, t_end: float, what: str, *,
                       resolve: bool = False):
    """Refuse torques [N m] (rows of ``torques``) whose normalised size mu = max_j |T_j| /
    (I_j Omega0^2) (001 eq. 47) is implausible: above :data:`MU_MAX`, or (``resolve``:
    events of one solve are reported) so small that the events would be solver noise
    (:data:`NOISE_FACTOR`). ``what(i)`` names row i in the message."""
    import numpy as np

    Om = _spin_of(craft, omega0)
    inertia = np.array([float(craft.A), float(craft.B), float(craft.C)])
    T = np.atleast_2d(np.asarray(torques, dtype=float))
    with np.errstate(over="ignore"):
        mu = np.max(np.abs(T) / (inertia[: T.shape[1]] * Om**2), axis=1)
    big = np.nonzero(~(mu <= MU_MAX))[0]
    if big.size:
        i = int(big[0])
        raise CLIError(f"{what(i)}: normalised torque mu = |T_j|/(I_j Omega0^2) = "
                       f"{mu[i]:.3g} is above {MU_MAX:g} (the torque would reach the spin rate "
                       "in under 1e-6 rad of spin: not a flat-spin recovery)")
    if resolve:
        w = np.asarray(omega0, dtype=float)
        nutation = float(np.hypot(w[0], w[1]) / Om)  # a torque-free signal of its own
        signal = np.maximum(mu * Om * t_end, nutation)
        small = np.nonzero(signal < NOISE_FACTOR * SOLVER_RTOL)[0]
        if small.size:
            i = int(small[0])
            raise CLIError(f"{what(i)}: too small to resolve: the rate change it builds over "
                           f"the horizon, mu Omega0 t_end = {signal[i]:.3g} of Omega0, is below "
                           f"{NOISE_FACTOR:g} x the solver's rtol {SOLVER_RTOL:g}, so the "
                           "events would be solver noise")


def check_cell_cost(craft, omega0, t_end: float, max_steps: int):
    """Refuse a zone run whose cells that do not recover would spend the whole Taylor-step
    budget: at least :data:`MIN_STEPS_PER_RADIAN` x Omega0 t_end steps each."""
    need = MIN_STEPS_PER_RADIAN * _spin_of(craft, omega0) * t_end
    if need > max_steps:
        raise CLIError(f"Omega0 t_end = {need / MIN_STEPS_PER_RADIAN:.3g} rad of spin needs at "
                       f"least {need:.3g} Taylor steps per cell that does not recover, more "
                       f"than the budget --max-steps {max_steps}: lower --spin-rpm or "
                       "--t-end (or raise --max-steps)")


def _add_body_args(p):
    p.add_argument("--inertia", nargs=3, type=_finite_float, metavar=("A", "B", "C"),
                   default=list(DEFAULT_INERTIA),
                   help="principal inertias A < B < C [kg m^2] (default 200 300 400)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--spin-rpm", type=_finite_float, metavar="S",
                   help="pure flat spin about +z at S rpm (default 5; negative S spins about -z)")
    g.add_argument("--omega0", nargs=3, type=_finite_float, metavar=("W1", "W2", "W3"),
                   help="explicit initial body rates [rad/s]")
    p.add_argument("--json", action="store_true", help="print JSON instead of a summary")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="flatspin", description=__doc__.split("\n\n")[0],
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    parser.add_argument("--no-cache", action="store_true",
                        help="do not use the persistent compilation cache (also: "
                             "FLATSPIN_NO_CACHE=1); default folder $XDG_CACHE_HOME/"
                             "flatspin_jax or ~/.cache/flatspin_jax")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    p = sub.add_parser("critical", help="critical torque T1* on the minor axis (paper 000)")
    _add_body_args(p)

    p = sub.add_parser("simulate", help="simulate one recovery and report its events")
    p.add_argument("--torque", nargs="+", type=_finite_float, required=True,
                   metavar="T", help="T1 T2 [T3] body-fixed torque [N m]")
    _add_body_args(p)
    p.add_argument("--t-end", type=_finite_float, default=DEFAULT_T_END, metavar="S",
                   help="horizon [s] (default 200)")
    p.add_argument("--plot", metavar="FILE", help="write w1,w2,w3 and dE_max vs time (PNG)")

    p = sub.add_parser("optimize", help="torque direction search (residual or min-torque)")
    p.add_argument("--magnitude", type=_finite_float, default=16.0, metavar="M",
                   help="|T| [N m] for --objective residual (default 16)")
    p.add_argument("--objective", choices=["residual", "min-torque", "pareto"],
                   default="residual",
                   help="residual: least dE_max(inf) at |T| = M with a fast recovery; "
                        "min-torque: smallest |T| with a fast recovery; pareto: the front "
                        "of |T| against dE_max(inf) and t_sep (default residual)")
    _add_body_args(p)
    p.add_argument("--plot", metavar="FILE",
                   help="draw the recovery at the optimum, or the front for pareto (PNG)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")

    p = sub.add_parser("design", help="thruster-direction design (the main job): direction, "
                                      "burn, propellant, robustness, sensitivities, figures")
    p.add_argument("--config", metavar="FILE",
                   help="JSON object with any of the fields below (flags override it)")
    p.add_argument("--inertia", nargs=3, type=_finite_float, metavar=("A", "B", "C"),
                   help="principal inertias A < B < C [kg m^2] (default 200 300 400)")
    p.add_argument("--spin-rpm", type=_finite_float, metavar="S",
                   help="flat spin about +z [rpm] (default 5; negative: about -z)")
    p.add_argument("--position", nargs=3, type=_finite_float, metavar=("X", "Y", "Z"),
                   help="thruster position r in the body frame [m] (default 0 0 0.8)")
    p.add_argument("--force", type=_finite_float, metavar="F",
                   help="thrust [N] (default 20)")
    p.add_argument("--direction", nargs=3, type=_finite_float, metavar=("DX", "DY", "DZ"),
                   help="nominal firing direction, the axis of the mounting cone "
                        "(default -0.7071 -0.7071 0)")
    p.add_argument("--cone", type=_finite_float, metavar="DEG",
                   help="mounting cone half-angle [deg] (default 30)")
    p.add_argument("--isp", type=_finite_float, metavar="S",
                   help="specific impulse [s] (default 220)")
    p.add_argument("--nu-max", type=_finite_float, metavar="DEG",
                   help="bound on the nutation left after the cut-off [deg] (default 5)")
    p.add_argument("--t-end", type=_finite_float, metavar="S", help="horizon [s] (default 200)")
    p.add_argument("--samples", type=int, metavar="N",
                   help="Monte-Carlo samples per direction of the robust search (default 256)")
    p.add_argument("--spread", type=_finite_float, metavar="X",
                   help="relative inertia uncertainty per axis (default 0.05 = +-5 %%)")
    p.add_argument("--no-pareto", action="store_true", help="skip the Pareto front")
    p.add_argument("--out", default="flatspin_design", metavar="DIR",
                   help="folder for the figures and design.json (default ./flatspin_design)")
    p.add_argument("--json", action="store_true", help="print JSON instead of the report")
    p.add_argument("--quiet", action="store_true", help="no progress lines")

    p = sub.add_parser("plan", help="recovery plan for the craft's own thrusters: which to "
                                    "fire, when and for how long, least propellant")
    p.add_argument("--craft", metavar="FILE",
                   help="craft file (JSON: name, inertia, omega0, thrusters; see "
                        "flatspin_jax/physics/thrusters.py); default: the papers' craft "
                        "with a 12-thruster reaction-control set in the 5 rpm flat spin")
    p.add_argument("--omega", nargs=3, type=_finite_float, metavar=("W1", "W2", "W3"),
                   help="measured body rates [rad/s] (default: the craft file's omega0)")
    p.add_argument("--nu-max", type=_finite_float, default=5.0, metavar="DEG",
                   help="bound on the final nutation about the minor axis [deg] (default 5)")
    p.add_argument("--h-min", type=_finite_float, default=1.0, metavar="F",
                   help="every plan keeps |H| >= F |H(0)| at its end (default 1: recover the "
                        "spin, do not despin; 0 allows despinning plans)")
    p.add_argument("--exclude", nargs="+", metavar="ID", default=[],
                   help="thrusters not to use (ids of the craft file, e.g. a failed one)")
    p.add_argument("--kind", nargs="+", choices=("constant", "duty", "synchronous"),
                   default=["constant", "duty", "synchronous"],
                   help="plan kinds to compute (default all three)")
    p.add_argument("--out", default="flatspin_plan", metavar="DIR",
                   help="folder for plan.png and plan.json (default ./flatspin_plan)")
    p.add_argument("--json", action="store_true", help="print JSON instead of the report")
    p.add_argument("--quiet", action="store_true", help="no progress lines")

    p = sub.add_parser("sensitivity", help="normalized elasticities of T1*, t_sep, dE_max(inf)")
    p.add_argument("--torque", nargs="+", type=_finite_float, default=[10.0, -10.0, 0.0],
                   metavar="T", help="T1 T2 [T3] [N m] (default 10 -10 0)")
    _add_body_args(p)

    p = sub.add_parser("reproduce", help="regenerate every table and figure of both papers "
                                         "and a report of published vs computed numbers")
    p.add_argument("--paper", choices=["000", "001", "beyond", "all"], default="all",
                   help="000, 001, the pictures beyond the papers, or all (default all)")
    p.add_argument("--out", default="flatspin_reproduce", metavar="DIR",
                   help="folder for the figures, report.md and report.json "
                        "(default ./flatspin_reproduce)")
    p.add_argument("--quick", action="store_true",
                   help="small grids and short horizons (a smoke run, about a minute)")
    p.add_argument("--only", nargs="+", metavar="ID",
                   help="build only these items (e.g. 000-fig11 001-table2)")
    p.add_argument("--json", action="store_true", help="print the report JSON")

    p = sub.add_parser("demo", help="the papers' example: T1*, 001 Table 1 recoveries, figures")
    _add_body_args(p)
    p.add_argument("--out", default="flatspin_demo", metavar="DIR",
                   help="folder for the figures (default ./flatspin_demo)")

    p = sub.add_parser("zones", help="zone map of 001 Fig. 2 over a (T1, T2) grid, or "
                                     "the zones of the torques in a CSV")
    p.add_argument("--inertia", nargs=3, type=_finite_float, metavar=("A", "B", "C"),
                   default=list(DEFAULT_INERTIA),
                   help="principal inertias A < B < C [kg m^2] (default 200 300 400)")
    p.add_argument("--spin-rpm", type=_finite_float, metavar="S", default=DEFAULT_SPIN_RPM,
                   help="pure flat spin about +z at S rpm (default 5; negative S: about -z)")
    p.add_argument("--grid", nargs="+", type=int, metavar="N", default=[DEFAULT_ZONE_GRID],
                   help="N (N x N cells) or N1 N2 (N1 along T1) (default 128)")
    p.add_argument("--t1-range", nargs=2, type=_finite_float, metavar=("LO", "HI"),
                   default=[1.0, 40.0], help="T1 range [N m], LO > 0 (default 1 40)")
    p.add_argument("--t2-range", nargs=2, type=_finite_float, metavar=("LO", "HI"),
                   default=[-40.0, 40.0], help="T2 range [N m] (default -40 40)")
    p.add_argument("--t-end", type=_finite_float, default=DEFAULT_T_END, metavar="S",
                   help="horizon [s] (default 200)")
    p.add_argument("--t-cap", type=_finite_float, default=DEFAULT_T_CAP, metavar="S",
                   help="fourth-quadrant cells without a crossing by --t-end run on to S "
                        "seconds (001 sec. 3.4: they recover later); still none by then: "
                        "'unresolved'; S <= --t-end runs none on (default 12800)")
    p.add_argument("--points", metavar="CSV",
                   help="classify the torques of a CSV with header T1,T2[,T3] [N m] "
                        "instead of a grid")
    p.add_argument("--out", metavar="DIR",
                   help="folder for the resumable sweep output (chunks, results.csv, "
                        "settings.json; with --metric dE_max also residual.csv, the "
                        "residuals themselves are not resumed); also the default place of "
                        "the figure")
    p.add_argument("--plot", metavar="FILE",
                   help="zone-map figure (PNG; default zones.png, with --metric dE_max "
                        "residual_map.png, in the current folder or in --out)")
    p.add_argument("--max-steps", type=_positive_int, metavar="N",
                   help="Taylor-step budget per cell; a cell that spends it is counted "
                        "'unfinished' (default 1000000; with --metric dE_max also the "
                        "residual pass's, default 4000000)")
    p.add_argument("--metric", choices=["zone", "dE_max"], default="zone",
                   help="zone: the zones of motion (default); dE_max: also every cell's "
                        "converged dE_max(inf) [N m] with its error bound, and the least "
                        "dE_max(inf) with a fast recovery on each --circles circle "
                        "(figure residual_map.png: dE_max(inf) and t_sep)")
    p.add_argument("--circles", nargs="+", type=_finite_float, metavar="M",
                   default=list(DEFAULT_CIRCLES),
                   help="|T| circles [N m] drawn on the map; with --metric dE_max each that "
                        "crosses the grid is sampled for its optimum (default 10 16 20 30)")
    p.add_argument("--circle-step", type=_finite_float, metavar="DEG", default=None,
                   help="--metric dE_max: step [deg] of the directions sampled on each circle, "
                        "in (0, 10] (default 0.05)")
    p.add_argument("--residual-cap", type=_finite_float, metavar="S", default=None,
                   help="--metric dE_max: the residual's horizon doubles from --t-end until "
                        "its error bound meets max(1e-3 |dE|, 1e-4 N m), at most to S "
                        "seconds, --t-end times a power of two (default 3200)")
    g = p.add_argument_group(
        "several processes (jax.distributed: start the same command once per process; "
        "process 0 prints, draws and writes the summary files)")
    g.add_argument("--num-processes", type=_positive_int, metavar="P",
                   help="number of processes sharing the sweep's chunks")
    g.add_argument("--process-id", type=int, metavar="I",
                   help="this process, 0 <= I < P")
    g.add_argument("--coordinator", metavar="HOST:PORT",
                   help="address of process 0's coordinator (default: $JAX_COORDINATOR_ADDRESS;"
                        " SLURM and Open MPI give all three)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a summary")
    return parser


# -- shared set-up -----------------------------------------------------------------------


def cache_dir() -> str:
    """The per-user folder of the persistent compilation cache (module docstring)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "flatspin_jax")


def _setup_jax(use_cache: bool = True):
    # The CLI owns its process, so it may choose the precision (float64 to match the
    # papers) and keep compiled programs on disk: most of a run's time is compilation,
    # and for the large programs tracing and lowering too (flatspin_jax/programs.py).
    import jax

    from . import programs

    programs.use_folder(None)
    jax.config.update("jax_enable_x64", True)
    if use_cache and os.environ.get("FLATSPIN_NO_CACHE", "") not in ("1", "true", "yes"):
        try:
            path = cache_dir()
            os.makedirs(path, exist_ok=True)
        except OSError:  # a read-only home: run without the cache
            return
        programs.use_folder(path)
        jax.config.update("jax_compilation_cache_dir", path)
        # Cache every entry: the small ones (jitted helpers, a few ms each to compile)
        # add up over a run, and loading them is faster than compiling them again.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)


def _init_distributed(args) -> int:
    """``jax.distributed.initialize`` from ``--num-processes``, ``--process-id`` and
    ``--coordinator`` (what is missing JAX takes from the environment: the
    JAX_COORDINATOR_ADDRESS variable, SLURM or Open MPI), before any JAX computation;
    nothing when none of them is given. Returns this process's index."""
    given = (args.num_processes, args.process_id, args.coordinator)
    if all(v is None for v in given):
        return 0
    n, i = args.num_processes, args.process_id
    if i is not None and (i < 0 or (n is not None and i >= n)):
        raise CLIError(f"--process-id must be in [0, {n}) (--num-processes {n}), got {i}"
                       if n is not None else f"--process-id must be >= 0, got {i}")
    import jax

    try:
        jax.distributed.initialize(coordinator_address=args.coordinator, num_processes=n,
                                   process_id=i)
    except (ValueError, TypeError) as err:  # what JAX could not find in the environment
        raise CLIError(f"--num-processes/--process-id/--coordinator: {err}") from None
    return jax.process_index()


def _craft_and_state(args):
    from .physics.body import Spacecraft
    from .physics.states import explicit_state, flat_spin

    try:
        craft = Spacecraft(*args.inertia)
    except ValueError as err:
        raise CLIError(f"--inertia: {err}") from None
    if args.omega0 is not None:
        try:
            omega0 = explicit_state(args.omega0)
        except ValueError as err:
            raise CLIError(f"--omega0: {err}") from None
        label = "omega0 = ({:g}, {:g}, {:g}) rad/s".format(*args.omega0)
    else:
        rpm = DEFAULT_SPIN_RPM if args.spin_rpm is None else args.spin_rpm
        if rpm == 0:
            raise CLIError("--spin-rpm: spin rate is zero: there is no flat spin to recover")
        omega0 = flat_spin(spin_rpm=abs(rpm), axis=1 if rpm > 0 else -1)
        label = f"pure flat spin {abs(rpm):g} rpm about {'+' if rpm > 0 else '-'}z"
    from .physics.body import delta_E_sep, energy, h_squared

    flag = "--omega0" if args.omega0 is not None else "--spin-rpm"
    H2, E = float(h_squared(craft, omega0)), float(energy(craft, omega0))
    if not (math.isfinite(H2) and math.isfinite(E)) or H2 < 1e-250:
        # Past these H^2 = sum (I_j w_j)^2 overflows or flushes to zero and every invariant
        # (dE_sep, dE_max) is inf or 0 / 0: a wrong reason would follow.
        raise CLIError(f"{flag}: the rates and inertias give H^2 = {H2:.3g} (N m s)^2, "
                       "outside what float64 can carry: scale the spin or the inertias")
    if not float(delta_E_sep(craft, omega0)) > 0:
        raise CLIError(
            "initial state is not a spin about the major axis z (dE_sep = H^2/2B - E <= 0): "
            "nothing to recover"
        )
    return craft, omega0, label


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _emit(args, payload: dict, lines: list[str]):
    if args.json:
        print(json.dumps(payload, indent=2, allow_nan=False))
    else:
        print("\n".join(lines))


# -- critical ----------------------------------------------------------------------------


def critical_report(craft, omega0) -> dict:
    """T1*, u*, dE, Omega_c^2, I_ref, u_sep, mu1* of a state about z (000 eqs. 17-28)."""
    import jax.numpy as jnp

    from .analytic import minor_axis
    from .physics.body import delta_E_max, h_squared

    T1_star, u_star = minor_axis.critical_torque(craft, omega0)
    omega0 = jnp.asarray(omega0)
    pure = bool(omega0[0] == 0) and bool(omega0[1] == 0)
    u_sep = minor_axis.u_sep(craft, omega0[2], T1_star) if pure else None
    # 001 eq. (24): mu1* = m1*/Omega0^2 with Omega0 = H0/C (= w30 for a pure flat spin).
    Omega0 = jnp.sqrt(h_squared(craft, omega0)) / craft.C
    return {
        "T1_star": _num(T1_star),
        "u_star_deg": _num(jnp.degrees(u_star)),
        "delta_E_max": _num(delta_E_max(craft, omega0)),
        "Omega_c2": _num(minor_axis.Omega_c2(craft, omega0, T1_star)),
        "I_ref": _num(craft.I_ref),
        "u_sep_deg": None if u_sep is None else _num(jnp.degrees(u_sep)),
        "mu1_star": _num(T1_star / craft.A / Omega0**2),
        "sufficient_T1": _num(minor_axis.sufficient_torque(craft, omega0)),
    }


def _critical_lines(r: dict, label: str, inertia) -> list[str]:
    lines = [
        "Critical torque on the minor axis x (paper 000, eqs. 25-27)",
        "  spacecraft A, B, C = {:g}, {:g}, {:g} kg m^2; {}".format(*inertia, label),
        f"  T1*              {r['T1_star']:.4f} N m   (T1 above this recovers in the first"
        " nutation revolution)",
        f"  u* (w1 = 0)      {r['u_star_deg']:.2f} deg",
        f"  dE_max = dE      {r['delta_E_max']:.3f} N m (constant under T1 alone, eq. 10b)",
        f"  Omega_c^2(T1*)   {r['Omega_c2']:.5f} rad^2/s^2 (eq. 17)",
        f"  I_ref            {r['I_ref']:.3f} kg m^2 (eq. 21)",
        f"  sufficient T1    {r['sufficient_T1']:.3f} N m (bound of eq. 22)",
        f"  mu1* = m1*/Om0^2 {r['mu1_star']:.5f} (001 eq. 24)",
    ]
    if r["u_sep_deg"] is not None:
        lines.append(f"  u_sep            {r['u_sep_deg']:.2f} deg (separatrix crossing, eq. 28b)")
    return lines


def cmd_critical(args) -> int:
    craft, omega0, label = _craft_and_state(args)
    r = critical_report(craft, omega0)
    payload = {"inertia": list(args.inertia), "omega0": [float(x) for x in omega0], **r}
    _emit(args, payload, _critical_lines(r, label, args.inertia))
    return 0


# -- simulate ----------------------------------------------------------------------------

_EVENT_KEYS = ["t_first_min_w1", "w1_first_min", "t_sep", "w1_at_sep", "t_w3_zero",
               "t_w2_zero", "t_s", "dE_max_initial", "dE_max_final"]


#: The largest step buffer of one simulate solve, and the horizon [s] at which the t^2
#: growth of :func:`_options_for` reaches it (200 s x sqrt(MAX_SOLVE_STEPS / 8192)).
MAX_SOLVE_STEPS = 2_000_000
MAX_T_END = 200.0 * math.sqrt(MAX_SOLVE_STEPS / 8192)


def _options_for(t_end: float):
    from .recovery.simulate import SolverOptions

    # Steps grow ~ t^2 after recovery (w1 grows linearly, the nutation frequency with it).
    steps = int(min(MAX_SOLVE_STEPS, 8192 * max(1.0, (t_end / 200.0) ** 2)))
    return SolverOptions(max_steps=steps)


#: Rates per trajectory drawn by :func:`_plot` (samples over [0, t_end]).
PLOT_SAMPLES = 6000


def _simulate_program(inertia, omega0, torque, t_end: float, samples: int):
    """The solve, its metrics and class (and ``samples`` rates over [0, t_end]) of
    (inertia, omega0, torque) arrays as one program (flatspin_jax/programs.py)."""
    import jax
    import jax.numpy as jnp

    from .physics.body import Spacecraft
    from .recovery.classify import motion_code
    from .recovery.events import metrics_from_trajectory
    from .recovery.simulate import simulate

    craft = Spacecraft(inertia[0], inertia[1], inertia[2])
    traj = simulate(craft, omega0, torque, t_end=t_end, options=_options_for(t_end))
    m = metrics_from_trajectory(craft, traj)
    out = {"metrics": {f.name: getattr(m, f.name) for f in dataclasses.fields(m)},
           "code": motion_code(m), "ok": traj.ok}
    if samples:
        ts = jnp.linspace(0.0, t_end, samples)
        out["curve"] = (ts, jax.vmap(traj.evaluate)(ts))
    return out


def simulate_report(craft, omega0, torque, t_end: float, *, samples: int = 0):
    """Run one recovery; return (json payload, metrics, curve): curve = (times [s], rates
    [rad/s]) at ``samples`` uniform times over [0, t_end] (None for ``samples`` = 0)."""
    import numpy as np

    from . import programs
    from .recovery.classify import MOTION_NAMES
    from .recovery.events import RecoveryMetrics

    t0 = time.perf_counter()
    args = (np.asarray([craft.A, craft.B, craft.C], float), np.asarray(omega0, float),
            np.asarray(torque, float))
    out = programs.call("simulate", _simulate_program, *args, float(t_end), int(samples))
    m = RecoveryMetrics(**{k: np.asarray(v) for k, v in out["metrics"].items()})
    elapsed = time.perf_counter() - t0
    if not bool(out["ok"]):
        raise RuntimeError(
            f"integration failed before t_end = {t_end:g} s ({int(m.n_steps)} steps); "
            "try a shorter --t-end"
        )
    payload = {"motion": MOTION_NAMES[int(out["code"])]}
    payload.update({k: _num(getattr(m, k)) for k in _EVENT_KEYS})
    payload.update({
        "t_second_min_w1": _num(m.t_second_min_w1),
        "dE_max_final_spread": _num(m.dE_max_final_spread),
        "dE_max_end": _num(m.dE_max_end),
        "torque": [float(x) for x in torque],
        "inertia": [float(craft.A), float(craft.B), float(craft.C)],
        "omega0": [float(x) for x in omega0],
        "t_end": float(t_end),
        "n_steps": int(m.n_steps),
        "elapsed_s": round(elapsed, 3),
    })
    curve = None if not samples else tuple(np.asarray(v) for v in out["curve"])
    return payload, m, curve


def _fmt(x, unit, fmt="{:.3f}"):
    return "--" if x is None else fmt.format(x) + f" {unit}"


def _simulate_lines(p: dict, label: str) -> list[str]:
    T = p["torque"]
    explain = {
        "fast_recovery": "separatrix crossed within the first nutation revolution",
        "slow_recovery": "separatrix crossed after more than one nutation revolution",
        "no_recovery": f"still spinning about the major axis z after {p['t_end']:g} s",
    }[p["motion"]]
    return [
        "Flat-spin recovery under T = ({:g}, {:g}, {:g}) N m".format(*T),
        "  spacecraft A, B, C = {:g}, {:g}, {:g} kg m^2; {}".format(*p["inertia"], label),
        f"  motion             {p['motion']}  ({explain})",
        f"  first min of w1    {_fmt(p['t_first_min_w1'], 's')}   w1 = "
        f"{_fmt(p['w1_first_min'], 'rad/s', '{:.4f}')}",
        f"  separatrix t_sep   {_fmt(p['t_sep'], 's')}   w1 = "
        f"{_fmt(p['w1_at_sep'], 'rad/s', '{:.4f}')}",
        f"  first w3 = 0       {_fmt(p['t_w3_zero'], 's')}",
        f"  next w2 = 0        {_fmt(p['t_w2_zero'], 's')}",
        f"  secular line t_s   {_fmt(p['t_s'], 's')}   (w1 ~ m1 (t - t_s))",
        f"  dE_max initial     {_fmt(p['dE_max_initial'], 'N m', '{:.4f}')}",
        f"  dE_max(inf)        {_fmt(p['dE_max_final'], 'N m', '{:.4f}')}"
        + ("" if p["dE_max_final_spread"] is None
           else f"   (+- {p['dE_max_final_spread']:.2g} in the tail window)"),
    ]


def _plot(curve, craft, p: dict, path: str, title: str):
    """Draw a recovery from its ``curve`` (times [s], rates [rad/s]: simulate_report's)."""
    import numpy as np

    from .app.plots import plot_recovery
    from .physics.body import delta_E_max

    ts, ys = curve
    dE = delta_E_max(craft, ys)
    fig = plot_recovery(np.asarray(ts), np.asarray(ys), np.asarray(dE), p, title=title,
                        path=path, dE_max_final=p["dE_max_final"], t_s=p["t_s"],
                        m1=p["torque"][0] / float(craft.A))
    import matplotlib.pyplot as plt

    plt.close(fig)


def _torque_arg(values):
    if len(values) not in (2, 3):
        raise CLIError(f"--torque needs 2 or 3 values (T1 T2 [T3]) [N m], got {len(values)}")
    import jax.numpy as jnp

    return jnp.asarray(list(values) + [0.0] * (3 - len(values)), dtype=float)


def cmd_simulate(args) -> int:
    torque = _torque_arg(args.torque)
    if not args.t_end > 0:
        raise CLIError(f"--t-end must be positive [s], got {args.t_end:g}")
    if args.t_end > MAX_T_END:
        # Past it a recovered run would spend the whole step buffer (minutes) and fail.
        raise CLIError(f"--t-end {args.t_end:g} s: above {MAX_T_END:.0f} s one solve needs "
                       f"more than {MAX_SOLVE_STEPS:,} steps (they grow ~ t^2 after a recovery)")
    craft, omega0, label = _craft_and_state(args)
    check_torque_scale(craft, omega0, torque[None], args.t_end,
                       lambda i: "--torque ({:g}, {:g}, {:g}) N m".format(*map(float, torque)),
                       resolve=True)
    check_out_file("--plot", args.plot)
    p, m, curve = simulate_report(craft, omega0, torque, args.t_end,
                                  samples=PLOT_SAMPLES if args.plot else 0)
    if args.plot:
        _plot(curve, craft, p, args.plot, "Recovery under T = ({:g}, {:g}, {:g}) N m".format(
            *p["torque"]))
        p["plot"] = args.plot
    lines = _simulate_lines(p, label)
    if args.plot:
        lines.append(f"  figure             {args.plot}")
    _emit(args, p, lines)
    return 0


# -- optimize / sensitivity ------------------------------------------------------------


def cmd_optimize(args) -> int:
    from .design import min_torque_search, residual_search

    craft, omega0, label = _craft_and_state(args)
    check_out_file("--plot", args.plot)
    if args.objective == "residual" and args.magnitude > 0:
        check_torque_scale(craft, omega0, [[args.magnitude] * 3], DEFAULT_T_END,
                           lambda i: f"--magnitude {args.magnitude:g} N m")
    verbose = not (args.quiet or args.json)
    t0 = time.perf_counter()
    if args.objective == "residual":
        if not args.magnitude > 0:
            raise CLIError(f"--magnitude must be positive [N m], got {args.magnitude:g}")
        try:
            r = residual_search(craft, omega0, float(args.magnitude), progress=verbose)
        except ValueError as err:  # no direction at this |T| recovers fast
            raise CLIError(f"optimize: {err}") from None
        payload = {"objective": "residual", "magnitude": float(args.magnitude),
                   "alpha_deg": r.alpha_deg, "torque": list(r.torque),
                   "dE_max_final": _num(r.dE_max_final), "t_sep": _num(r.t_sep),
                   "motion": r.motion, "converged": r.converged, "steps": r.steps,
                   "fast_intervals_neg_alpha_deg": r.fast_intervals_deg}
        lines = [f"Least residual dE_max(inf) at |T| = {args.magnitude:g} N m ({label})",
                 f"  direction alpha    {r.alpha_deg:.3f} deg (toward -y)",
                 "  torque             ({:.4f}, {:.4f}, {:.4f}) N m".format(*r.torque),
                 f"  dE_max(inf)        {r.dE_max_final:.4f} N m",
                 f"  t_sep              {r.t_sep:.3f} s   ({r.motion})",
                 f"  converged          {r.converged} after {r.steps} steps"]
    elif args.objective == "pareto":
        from .design.pareto import pareto_front

        pf = pareto_front(craft, omega0, progress=verbose)
        payload = {"objective": "pareto", **pf.to_json()}
        lines = [f"Pareto front of the equatorial torque ({label}): the least dE_max(inf) "
                 "and the earliest t_sep at each |T|, fast recoveries only",
                 "  |T| [N m]   alpha [deg]   dE_max(inf) [N m]   t_sep [s]"]
        lines += ["  {:9.3f}   {:11.3f}   {:17.4f}   {:9.3f}".format(
            p["magnitude"], p["alpha_deg"], p["dE_max_final"], p["t_sep"])
            for p in payload["front"]]
        lines += ["  earliest separatrix crossing:",
                  "  |T| [N m]   alpha [deg]   t_sep [s]   dE_max(inf) [N m]"]
        lines += ["  {:9.3f}   {:11.3f}   {:9.3f}   {:17.4f}".format(
            p["magnitude"], p["alpha_deg"], p["t_sep"], p["dE_max_final"])
            for p in payload["front_t_sep"]]
        if args.plot:
            import matplotlib.pyplot as plt

            from .app.plots import plot_pareto

            plt.close(plot_pareto(pf, path=args.plot))
    else:
        r = min_torque_search(craft, omega0, progress=verbose)
        payload = {"objective": "min-torque", "magnitude": r.magnitude,
                   "alpha_deg": r.alpha_deg, "torque": list(r.torque), "t_sep": _num(r.t_sep),
                   "motion": r.motion, "dE_max_final": _num(r.dE_max_final),
                   "converged": r.converged, "bracket": list(r.bracket)}
        lines = [f"Smallest torque with a fast recovery ({label})",
                 f"  |T|                {r.magnitude:.4f} N m",
                 f"  direction alpha    {r.alpha_deg:.3f} deg",
                 "  torque             ({:.4f}, {:.4f}, {:.4f}) N m".format(*r.torque),
                 f"  t_sep              {r.t_sep:.3f} s   ({r.motion})",
                 f"  dE_max(inf)        {r.dE_max_final:.4f} N m"]
    payload["elapsed_s"] = round(time.perf_counter() - t0, 2)
    lines.append(f"  elapsed            {payload['elapsed_s']:.1f} s (compile included)")
    if args.plot and args.objective != "pareto":
        import jax.numpy as jnp

        p, _, curve = simulate_report(craft, omega0, jnp.asarray(payload["torque"]),
                                      DEFAULT_T_END, samples=PLOT_SAMPLES)
        _plot(curve, craft, p, args.plot, "Optimum ({}): T = ({:.3f}, {:.3f}, {:.3f}) N m".format(
            args.objective, *payload["torque"]))
    if args.plot:
        payload["plot"] = args.plot
        lines.append(f"  figure             {args.plot}")
    _emit(args, payload, lines)
    return 0


def cmd_sensitivity(args) -> int:
    import jax.numpy as jnp

    from .design.sensitivity import format_sensitivity_table, sensitivity_table

    torque = _torque_arg(args.torque)
    craft, omega0, label = _craft_and_state(args)
    if args.omega0 is not None and not (float(omega0[0]) == 0 and float(omega0[1]) == 0):
        raise CLIError("sensitivity needs a pure flat spin (use --spin-rpm)")
    Omega0 = float(jnp.abs(omega0[2]))
    table = sensitivity_table(craft, Omega0, torque)
    _emit(args, {"torque": [float(t) for t in torque], "table": table},
          [f"Sensitivities at T = ({float(torque[0]):g}, {float(torque[1]):g}, "
           f"{float(torque[2]):g}) N m ({label})", format_sensitivity_table(table)])
    return 0


# -- design (the main job) ---------------------------------------------------------------

_DESIGN_FLAGS = {"inertia": "inertia", "spin_rpm": "spin_rpm", "position": "position_m",
                 "force": "force_n", "direction": "nominal_direction", "cone": "cone_deg",
                 "isp": "isp_s", "nu_max": "nu_max_deg", "t_end": "t_end_s",
                 "samples": "robust_samples", "spread": "robust_spread"}


def cmd_design(args) -> int:
    from .app.design_job import DesignConfig, design_lines, run_design

    overrides = {field: getattr(args, flag) for flag, field in _DESIGN_FLAGS.items()
                 if getattr(args, flag) is not None}
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    if args.no_pareto:
        overrides["pareto"] = False
    try:
        if args.config:
            cfg = DesignConfig.from_file(args.config, **overrides)
        else:
            cfg = DesignConfig(**overrides)
        from .physics.body import Spacecraft
        from .physics.torque import Thruster

        Spacecraft(*cfg.inertia)
        Thruster(cfg.position_m, cfg.force_n, cfg.nominal_direction,
                 cone_half_angle_deg=cfg.cone_deg, isp=cfg.isp_s)
    except (OSError, ValueError, TypeError) as err:
        raise CLIError(f"design: {err}") from None
    check_out_dir("--out", args.out)
    try:
        report = run_design(cfg, args.out, progress=not (args.quiet or args.json))
    except ValueError as err:  # e.g. no direction in the cone recovers fast
        raise CLIError(f"design: {err}") from None
    _emit(args, report, design_lines(report))
    return 0


def cmd_plan(args) -> int:
    from .physics.thrusters import load_craft, paper_rcs_craft

    try:
        craft_file = load_craft(args.craft) if args.craft else paper_rcs_craft()
    except (OSError, ValueError, TypeError) as err:
        raise CLIError(f"plan: {err}") from None
    if not 0.0 < args.nu_max < 90.0:
        raise CLIError(f"--nu-max must be in (0, 90) deg, got {args.nu_max:g}")
    if not 0.0 <= args.h_min < 10.0:
        raise CLIError(f"--h-min must be a fraction in [0, 10), got {args.h_min:g}")
    if args.exclude:
        import dataclasses

        ids = craft_file.thrusters.ids
        unknown = [t for t in args.exclude if t not in ids]
        if unknown:
            raise CLIError(f"--exclude: no thruster {' '.join(unknown)} on this craft (ids: "
                           f"{' '.join(ids)})")
        keep = [i for i, t in enumerate(ids) if t not in args.exclude]
        if not keep:
            raise CLIError("--exclude: no thruster left")
        craft_file = dataclasses.replace(craft_file,
                                         thrusters=craft_file.thrusters.subset(keep))
    omega0 = args.omega
    if omega0 is not None and not any(omega0):
        raise CLIError("--omega: a body at rest has no flat spin to recover")
    check_out_dir("--out", args.out)
    from .app.plan_job import plan_lines, run_plan

    try:
        report = run_plan(craft_file, args.out, omega0=omega0, nu_max_deg=args.nu_max,
                          kinds=tuple(args.kind), h_min=args.h_min,
                          progress=not (args.quiet or args.json))
    except ValueError as err:
        raise CLIError(f"plan: {err}") from None
    _emit(args, report, plan_lines(report))
    return 0


# -- reproduce ---------------------------------------------------------------------------


def cmd_reproduce(args) -> int:
    from .reproduce.report import run_reproduction

    papers = ("000", "001", "beyond") if args.paper == "all" else (args.paper,)
    check_out_dir("--out", args.out)
    r = run_reproduction(papers, args.out, quick=args.quick, progress=not args.json,
                         only=set(args.only) if args.only else None)
    if args.only and not r["items"]:
        raise CLIError(f"--only: no item named {' '.join(args.only)}")
    c = r["summary"]
    lines = [f"Reproduced {len(r['items'])} items in {r['elapsed_s']:.0f} s (distinct "
             f"numbers): {c['reproduced']} reproduced, {c['explained']} explained by ERRATA.md, "
             f"{c['UNEXPLAINED']} unexplained, {c['chosen']} chosen, {c['derived']} derived, "
             f"{c['input']} input, {c['computed-only']} computed only",
             f"  report   {os.path.join(args.out, 'report.md')}",
             f"  numbers  {os.path.join(args.out, 'report.json')}"]
    for it in r["items"]:
        for n in it["numbers"]:
            if n["status"] == "UNEXPLAINED":
                lines.append(f"  UNEXPLAINED {it['id']}: {n['label']} published {n['published']}"
                             f", computed {n['computed']}")
    _emit(args, r, lines)
    return 0


# -- demo --------------------------------------------------------------------------------


def cmd_demo(args) -> int:
    craft, omega0, label = _craft_and_state(args)
    check_out_dir("--out", args.out)
    crit = critical_report(craft, omega0)
    lines = _critical_lines(crit, label, args.inertia) + [""]
    runs = {}
    cases = [
        ("t1_only_just_above_critical", (1.005 * crit["T1_star"], 0.0, 0.0)),
        ("equatorial_10_minus_10", (10.0, -10.0, 0.0)),
    ]
    for name, T in cases:
        torque = _torque_arg(T)
        p, m, curve = simulate_report(craft, omega0, torque, DEFAULT_T_END,
                                      samples=PLOT_SAMPLES)
        path = os.path.join(args.out, f"recovery_{name}.png")
        _plot(curve, craft, p, path, "Recovery under T = ({:.4g}, {:.4g}, {:.4g}) N m".format(*T))
        p["plot"] = path
        runs[name] = p
        lines += _simulate_lines(p, label) + [f"  figure             {path}", ""]
    lines.append("A torque with T2 < 0 recovers below T1* and leaves a much smaller residual "
                 "dE_max (001 sec. 4).")
    _emit(args, {"critical": crit, "recoveries": runs, "out": args.out}, lines)
    return 0


# -- zones -------------------------------------------------------------------------------


def _read_points(path: str):
    """Torques [N m] of a CSV with header T1,T2 or T1,T2,T3 (one row per torque)."""
    import csv

    import numpy as np

    try:
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except OSError as err:
        raise CLIError(f"--points: cannot read {path!r}: {err.strerror}") from None
    if not rows:
        raise CLIError(f"--points: {path!r} is empty (need a header T1,T2,T3)")
    header = [c.strip() for c in rows[0]]
    if header not in (["T1", "T2"], ["T1", "T2", "T3"]):
        raise CLIError(f"--points: header must be T1,T2,T3 (T3 optional), got {','.join(header)!r}")
    if len(rows) == 1:
        raise CLIError(f"--points: {path!r} lists no torques")
    out = []
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise CLIError(f"--points: line {line} has {len(row)} values, expected {len(header)}")
        vals = []
        for cell in row:
            try:
                v = float(cell)
            except ValueError:
                raise CLIError(f"--points: line {line}: not a number: {cell.strip()!r}") from None
            if not math.isfinite(v):
                raise CLIError(f"--points: line {line}: not a finite number: {cell.strip()!r}")
            vals.append(v)
        out.append(vals + [0.0] * (3 - len(vals)))
    return np.asarray(out, dtype=float)


def _zones_settings(args, grid) -> dict:
    return {"inertia": list(args.inertia), "spin_rpm": args.spin_rpm, "grid": grid,
            "t1_range": list(args.t1_range), "t2_range": list(args.t2_range),
            "t_end": args.t_end, "t_cap": args.t_cap, "max_steps": args.max_steps}


class _StdoutToStderr:
    """File descriptor 1 sent to 2 while active: with several processes the C++ collectives
    (gloo on CPU) print their connection lines on stdout, which would corrupt --json."""

    def __enter__(self):
        sys.stdout.flush()
        self.saved = os.dup(1)
        os.dup2(2, 1)
        return self

    def restore(self):
        if self.saved is not None:
            sys.stdout.flush()
            os.dup2(self.saved, 1)
            os.close(self.saved)
            self.saved = None

    def __exit__(self, *exc):
        self.restore()


def cmd_zones(args) -> int:
    several = any(v is not None for v in (args.num_processes, args.process_id,
                                          args.coordinator))
    if not several:
        return _cmd_zones(args, None)
    with _StdoutToStderr() as quiet:
        return _cmd_zones(args, quiet)


def _check_residual_args(args):
    """The options of --metric dE_max (and their absence otherwise); fills their defaults."""
    residual = args.metric == "dE_max"
    for flag, value in (("--circle-step", args.circle_step),
                        ("--residual-cap", args.residual_cap)):
        if value is not None and not residual:
            raise CLIError(f"{flag} applies to --metric dE_max only")
    for c in args.circles:
        if not c > 0:
            raise CLIError(f"--circles: a magnitude must be positive [N m], got {c:g}")
    if not residual:
        return
    if any(v is not None for v in (args.num_processes, args.process_id, args.coordinator)):
        raise CLIError("--metric dE_max runs in one process: leave out --num-processes, "
                       "--process-id and --coordinator")
    if args.circle_step is None:
        args.circle_step = DEFAULT_CIRCLE_STEP
    if not 0 < args.circle_step <= 10:
        raise CLIError(f"--circle-step must be in (0, 10] deg, got {args.circle_step:g}")
    if args.residual_cap is None:  # the first t_end x 2^k at or above the default
        k = max(0, math.ceil(math.log2(DEFAULT_RESIDUAL_CAP / args.t_end) - 1e-12))
        args.residual_cap = args.t_end * 2.0**k
    ratio = args.residual_cap / args.t_end
    if not (ratio >= 1 and args.t_end * 2.0 ** round(math.log2(ratio)) == args.residual_cap):
        raise CLIError(f"--residual-cap must be --t-end ({args.t_end:g} s) times a power of "
                       f"two (1, 2, 4, ...), got {args.residual_cap:g}")


def _cmd_zones(args, quiet) -> int:
    if len(args.grid) not in (1, 2):
        raise CLIError(f"--grid takes N or N1 N2, got {len(args.grid)} values")
    n1, n2 = (args.grid * 2) if len(args.grid) == 1 else args.grid
    if n1 < 2 or n2 < 2:
        raise CLIError(f"--grid: need at least 2 points per axis, got {n1} x {n2}")
    for name, (lo, hi) in (("--t1-range", args.t1_range), ("--t2-range", args.t2_range)):
        if not lo < hi:
            raise CLIError(f"{name}: need LO < HI [N m], got {lo:g} {hi:g}")
    if not args.t1_range[0] > 0:
        raise CLIError(f"--t1-range: T1 must be positive (001 sec. 3.1) [N m], got LO = "
                       f"{args.t1_range[0]:g}")
    if not args.t_end > 0:
        raise CLIError(f"--t-end must be positive [s], got {args.t_end:g}")
    if not args.t_cap > 0:
        raise CLIError(f"--t-cap must be positive [s], got {args.t_cap:g}")
    _check_residual_args(args)
    residual = args.metric == "dE_max"
    if args.points and args.plot:
        raise CLIError("--plot draws the grid map: leave out --points")
    points = _read_points(args.points) if args.points else None
    rank = _init_distributed(args)  # before the first JAX computation
    args.omega0 = None
    craft, omega0, label = _craft_and_state(args)
    if points is not None:
        check_torque_scale(craft, omega0, points, args.t_end,
                           lambda i: f"--points: line {i + 2} (T = " +
                           ", ".join(f"{x:g}" for x in points[i]) + " N m)")
    else:
        corners = [[t1, t2, 0.0] for t1 in args.t1_range for t2 in args.t2_range]
        check_torque_scale(craft, omega0, corners, args.t_end,
                           lambda i: "--t1-range/--t2-range corner T = ({:g}, {:g}) N m".format(
                               *corners[i][:2]))
    from .batch.taylor import DEFAULT_MAX_STEPS

    budget = args.max_steps or DEFAULT_MAX_STEPS
    check_cell_cost(craft, omega0, args.t_end, budget)
    check_out_dir("--out", args.out)
    figure = "residual_map.png" if residual else "zones.png"
    if points is None:
        check_out_file("--plot", args.plot or os.path.join(args.out or ".", figure))

    from .batch import zonemap

    try:
        if residual and points is not None:
            r = zonemap.residual_points(craft, omega0, points, t_end=args.t_end,
                                        t_cap=args.t_cap, residual_cap=args.residual_cap,
                                        out_dir=args.out, max_steps=args.max_steps)
        elif residual:
            r = zonemap.residual_map(craft, omega0, t1_range=tuple(args.t1_range),
                                     t2_range=tuple(args.t2_range), grid=(n1, n2),
                                     circles=tuple(args.circles),
                                     circle_step_deg=args.circle_step, t_end=args.t_end,
                                     t_cap=args.t_cap, residual_cap=args.residual_cap,
                                     out_dir=args.out, max_steps=args.max_steps,
                                     progress=not args.json and sys.stderr.isatty())
        elif points is not None:
            r = zonemap.classify_points(craft, omega0, points, t_end=args.t_end,
                                        t_cap=args.t_cap, out_dir=args.out,
                                        max_steps=args.max_steps)
        else:
            r = zonemap.zone_map(craft, omega0, t1_range=tuple(args.t1_range),
                                 t2_range=tuple(args.t2_range), grid=(n1, n2),
                                 t_end=args.t_end, t_cap=args.t_cap, out_dir=args.out,
                                 max_steps=args.max_steps,
                                 progress=not args.json and sys.stderr.isatty())
    except (ValueError, RuntimeError) as err:  # other settings in --out, or a held lock
        msg = str(err).splitlines()[0]
        # The library's advice names its keywords; a CLI user needs the flag.
        msg = msg.replace("use another out_dir or resume=False",
                          f"use another --out folder, or delete {args.out} to start again")
        raise CLIError(msg) from None
    counts = r.counts()
    total = sum(counts.values())
    payload = {"metric": args.metric, "counts": counts}
    if points is not None:
        payload["cells"] = [
            {"torque": [float(x) for x in T], "motion": name, "t_sep": _num(ts)}
            for T, name, ts in zip(r.torques, r.names(), r.t_sep, strict=True)
        ]
        if residual:
            for c, dE, b, conv, used in zip(payload["cells"], r.dE_max_final,
                                            r.dE_max_final_bound, r.converged, r.t_end_used,
                                            strict=True):
                c.update(dE_max_final=_num(dE), dE_max_final_bound=_num(b),
                         converged=bool(conv), t_end_used=_num(used))
    if residual:
        payload["dE_max_final"] = r.summary()
        if points is None:
            payload["optima"] = [o.as_dict() for o in r.optima]
        payload["engine_s"] = round(r.engine_s, 3)
    payload.update({"n_extended": int(r.extended.sum()),
                    "compile_s": round(r.compile_s, 3), "elapsed_s": round(r.elapsed_s, 3),
                    "T_star": _num(r.T_star), "Omega0": _num(r.Omega0),
                    **_zones_settings(args, None if points is not None else [n1, n2])})
    if residual:
        payload.update(circles=list(args.circles), circle_step_deg=args.circle_step,
                       residual_cap=args.residual_cap)
    if points is not None:
        payload["points"] = args.points
    if quiet is not None:
        quiet.restore()
    if rank != 0:  # the other processes have done their share: process 0 reports
        return 0
    plot = None
    if points is None:
        plot = args.plot or os.path.join(args.out or ".", figure)
        from .app.plots import plot_residual_map, plot_zone_map

        if residual:
            fig = plot_residual_map(r, path=plot, label=label)
        else:
            fig = plot_zone_map(r, path=plot, label=label, circles=tuple(args.circles))
        import matplotlib.pyplot as plt

        plt.close(fig)
        payload["plot"] = plot
    if args.out:
        payload["out"] = args.out
        if residual:
            zonemap.write_residual_csv(os.path.join(args.out, "residual.csv"), r)
    what = (f"{total} torques from {args.points}" if points is not None
            else f"{n1} x {n2} grid, T1 in [{args.t1_range[0]:g}, {args.t1_range[1]:g}], "
                 f"T2 in [{args.t2_range[0]:g}, {args.t2_range[1]:g}] N m")
    lines = [
        ("Zones of motion and the converged residual dE_max(inf) under a constant body-fixed "
         "torque (001 sec. 3, Fig. 2; Table 2)") if residual else
        "Zones of motion under a constant body-fixed torque (001 sec. 3, Fig. 2)",
        "  spacecraft A, B, C = {:g}, {:g}, {:g} kg m^2; {}".format(*args.inertia, label),
        f"  {what}; horizon {args.t_end:g} s"
        + (f" ({int(r.extended.sum())} fourth-quadrant cells run on to {r.t_cap:g} s)"
           if r.extended.any() else ""),
        f"  T* on the T1 axis  {r.T_star:.4f} N m",
    ]
    for name, n in counts.items():
        lines.append(f"  {name:<22} {n:>8d}  {100.0 * n / max(total, 1):5.1f} %")
    n_unresolved = counts.get("unresolved", 0)
    if n_unresolved:
        # 001 sec. 3.4: these recover, later than the horizon; no class is known yet.
        lines.append(f"  UNRESOLVED: {n_unresolved} fourth-quadrant cells have no crossing by "
                     f"{r.t_cap if r.t_cap is not None else args.t_end:g} s (they recover "
                     "later, 001 sec. 3.4): no zone for them (raise --t-cap)")
    n_unfinished = counts.get("unfinished", 0)
    if n_unfinished:
        # Counted in the table too; on its own line because these cells have no zone.
        lines.append(f"  UNFINISHED: {n_unfinished} cells spent their step budget "
                     f"(--max-steps {budget}) before t_end: no zone for them")
    if residual:
        lines += _residual_lines(r, args, points is None)
    if points is not None:
        lines.append("  cells:")
        for i, (T, name, ts) in enumerate(zip(r.torques, r.names(), r.t_sep, strict=True)):
            sep = "" if not math.isfinite(ts) else f"  t_sep = {ts:.3f} s"
            if residual and math.isfinite(r.dE_max_final[i]):
                sep += (f"  dE_max(inf) = {r.dE_max_final[i]:.5g} +- "
                        f"{r.dE_max_final_bound[i]:.1g} N m")
            lines.append("    T = ({:g}, {:g}, {:g}) N m  {}".format(*T, name) + sep)
    if residual:
        lines.append(f"  time               {r.elapsed_s:.2f} s (residual pass {r.engine_s:.2f} s;"
                     f" compile {r.compile_s:.2f} s in all)")
    else:
        lines.append(f"  time               {r.elapsed_s:.2f} s (compile {r.compile_s:.2f} s)")
    if plot:
        lines.append(f"  figure             {plot}")
    if args.out:
        lines.append(f"  results            {args.out} (results.csv, settings.json"
                     + (", residual.csv)" if residual else ")"))
    _emit(args, payload, lines)
    return 0


def _residual_lines(r, args, grid: bool) -> list[str]:
    """The dE_max(inf) summary and the per-circle optima of a residual run."""
    st = r.summary()
    lines = []
    if st["min"] is None:
        lines.append("  dE_max(inf)        no cell recovers fast")
    else:
        lines.append(f"  dE_max(inf) fast   min {st['min']:.4g}, median {st['median']:.4g}, max "
                     f"{st['max']:.4g} N m over {st['n_fast']} fast cells ({st['n_converged']} "
                     f"converged by {args.residual_cap:g} s, bounds <= {st['max_bound']:.2g} N m)")
    if not grid:
        return lines
    lines.append(f"  least dE_max(inf) with a fast recovery on each circle ({args.circle_step:g}"
                 " deg apart inside the grid):")
    if not r.optima:
        lines.append("    none of --circles crosses the grid")
    for o in r.optima:
        head = f"    |T| = {o.magnitude:g} N m: "
        if not math.isfinite(o.dE_max_final):
            lines.append(head + f"no fast recovery among {o.n_samples} directions")
            continue
        lines.append(head + f"alpha = {o.alpha_deg:.2f} deg, T = ({o.torque[0]:.3f}, "
                     f"{o.torque[1]:.3f}) N m, dE_max(inf) = {o.dE_max_final:.5g} +- "
                     f"{o.dE_max_final_bound:.1g} N m, t_sep = {o.t_sep:.2f} s "
                     f"({o.n_fast} of {o.n_samples} directions fast"
                     + ("" if o.converged else "; bound not met") + ")")
    return lines


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.version:
            from . import __version__

            print(__version__)
            return 0
        if args.command is None:
            raise CLIError("choose a subcommand: design, plan, reproduce, critical, "
                           "simulate, zones, optimize, sensitivity or demo (see flatspin -h)")
        _setup_jax(use_cache=not args.no_cache)
        return {"critical": cmd_critical, "simulate": cmd_simulate, "demo": cmd_demo,
                "optimize": cmd_optimize, "sensitivity": cmd_sensitivity,
                "zones": cmd_zones, "design": cmd_design, "plan": cmd_plan,
                "reproduce": cmd_reproduce}[
            args.command](args)
    except CLIError as err:
        print(f"flatspin: error: {err}", file=sys.stderr)
        return 2
    except RuntimeError as err:
        print(f"flatspin: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
