"""flatspin_jax: differentiable flat-spin recovery analysis and design for spinning satellites.

The physics core implements Janssens & van der Ha's two papers (000: torque on the minor
axis; 001: equatorial torque) on top of jit-compiled, vmappable, differentiable Euler
dynamics (diffrax). The library never changes JAX's global precision: enable float64 with
``jax.config.update("jax_enable_x64", True)`` to compare with the papers.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

from . import analytic as analytic
from .body import Spacecraft as Spacecraft
from .body import coast_nutation_angle as coast_nutation_angle
from .body import delta_E_max as delta_E_max
from .body import delta_E_min as delta_E_min
from .body import delta_E_sep as delta_E_sep
from .body import energy as energy
from .body import h_squared as h_squared
from .body import nutation_angle_x as nutation_angle_x
from .body import nutation_angle_z as nutation_angle_z
from .classify import MOTION_NAMES as MOTION_NAMES
from .classify import motion_code as motion_code
from .classify import motion_name as motion_name
from .dynamics import euler_rates as euler_rates
from .events import RecoveryMetrics as RecoveryMetrics
from .events import recovery_metrics as recovery_metrics
from .simulate import SolverOptions as SolverOptions
from .simulate import Trajectory as Trajectory
from .simulate import simulate as simulate
from .states import explicit_state as explicit_state
from .states import flat_spin as flat_spin
from .states import nutated_state as nutated_state
from .states import nutation_case as nutation_case
from .torque import Face as Face
from .torque import Thruster as Thruster
from .torque import constant_torque as constant_torque
from .torque import polar_torque as polar_torque
from .torque import thruster_torque as thruster_torque

try:
    __version__ = _version("flatspin_jax")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
