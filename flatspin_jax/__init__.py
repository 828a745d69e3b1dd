"""flatspin_jax: differentiable flat-spin recovery analysis and design for spinning satellites.

The physics core implements Janssens & van der Ha's two papers (000: torque on the minor
axis; 001: equatorial torque) on top of jit-compiled, vmappable, differentiable Euler
dynamics (diffrax). The library never changes JAX's global precision: enable float64 with
``jax.config.update("jax_enable_x64", True)`` to compare with the papers.
"""

from importlib.metadata import PackageNotFoundError, version as _version


from .body import (
    Spacecraft as Spacecraft,
    delta_E_max as delta_E_max,
    delta_E_min as delta_E_min,
    delta_E_sep as delta_E_sep,
    energy as energy,
    h_squared as h_squared,
    nutation_angle_x as nutation_angle_x,
    nutation_angle_z as nutation_angle_z,
)
from .classify import MOTION_NAMES as MOTION_NAMES, motion_code as motion_code, motion_name as motion_name
from . import analytic as analytic
from .dynamics import euler_rates as euler_rates
from .events import RecoveryMetrics as RecoveryMetrics, recovery_metrics as recovery_metrics
from .simulate import SolverOptions as SolverOptions, Trajectory as Trajectory, simulate as simulate
from .states import (
    explicit_state as explicit_state,
    flat_spin as flat_spin,
    nutated_state as nutated_state,
    nutation_case as nutation_case,
)
from .torque import constant_torque as constant_torque, polar_torque as polar_torque

try:
    __version__ = _version("flatspin_jax")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
