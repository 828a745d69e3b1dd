"""flatspin_jax: differentiable flat-spin recovery analysis and design for spinning satellites.

The physics core implements Janssens & van der Ha's two papers (000: torque on the minor
axis; 001: equatorial torque) on top of jit-compiled, vmappable, differentiable Euler
dynamics (diffrax). The library never changes JAX's global precision: enable float64 with
``jax.config.update("jax_enable_x64", True)`` to compare with the papers.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

from . import analytic as analytic
from .physics.body import Spacecraft as Spacecraft
from .physics.body import coast_nutation_angle as coast_nutation_angle
from .physics.body import delta_E_max as delta_E_max
from .physics.body import delta_E_min as delta_E_min
from .physics.body import delta_E_sep as delta_E_sep
from .physics.body import energy as energy
from .physics.body import h_squared as h_squared
from .physics.body import nutation_angle_x as nutation_angle_x
from .physics.body import nutation_angle_z as nutation_angle_z
from .physics.dynamics import euler_rates as euler_rates
from .physics.states import explicit_state as explicit_state
from .physics.states import flat_spin as flat_spin
from .physics.states import nutated_state as nutated_state
from .physics.states import nutation_case as nutation_case
from .physics.thrusters import CraftFile as CraftFile
from .physics.thrusters import ThrusterSet as ThrusterSet
from .physics.thrusters import craft_from_dict as craft_from_dict
from .physics.thrusters import craft_to_dict as craft_to_dict
from .physics.thrusters import energy_rates as energy_rates
from .physics.thrusters import load_craft as load_craft
from .physics.thrusters import paper_rcs_craft as paper_rcs_craft
from .physics.thrusters import save_craft as save_craft
from .physics.torque import Face as Face
from .physics.torque import Thruster as Thruster
from .physics.torque import constant_torque as constant_torque
from .physics.torque import polar_torque as polar_torque
from .physics.torque import thruster_torque as thruster_torque
from .recovery.classify import FAST_RECOVERY as FAST_RECOVERY
from .recovery.classify import MOTION_NAMES as MOTION_NAMES
from .recovery.classify import NO_RECOVERY as NO_RECOVERY
from .recovery.classify import SLOW_RECOVERY as SLOW_RECOVERY
from .recovery.classify import motion_code as motion_code
from .recovery.classify import motion_name as motion_name
from .recovery.events import RecoveryMetrics as RecoveryMetrics
from .recovery.events import recovery_metrics as recovery_metrics
from .recovery.schedule import Schedule as Schedule
from .recovery.schedule import ScheduleResult as ScheduleResult
from .recovery.schedule import SyncLaw as SyncLaw
from .recovery.schedule import firings_from_schedule as firings_from_schedule
from .recovery.schedule import pulse_train as pulse_train
from .recovery.schedule import sample_schedule as sample_schedule
from .recovery.schedule import schedule_from_firings as schedule_from_firings
from .recovery.schedule import simulate_schedule as simulate_schedule
from .recovery.schedule import synchronous_schedule as synchronous_schedule
from .recovery.simulate import SolverOptions as SolverOptions
from .recovery.simulate import Trajectory as Trajectory
from .recovery.simulate import simulate as simulate

try:
    __version__ = _version("flatspin_jax")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
