"""Design searches: the torque or thruster that recovers fast with the least residual.

One module per search, all on the one batch evaluator
(:mod:`flatspin_jax.recovery.evaluate`):

* :mod:`.margins` - smooth fast-recovery margins, the constraints;
* :mod:`.residual` - least dE_max(inf) at a given |T| (direction alpha);
* :mod:`.min_torque` - smallest |T| with a fast recovery;
* :mod:`.pareto` - the fronts of |T| against dE_max(inf) and t_sep;
* :mod:`.thruster` - a thruster's firing direction within its mounting cone (and its
  position on a face) for the least dE_max(inf);
* :mod:`.burn` - finite burns: cut-off time, final nutation, least propellant;
* :mod:`.robust` - expected and worst case over inertia uncertainty and nutation phase;
* :mod:`.sensitivity` - normalised elasticities of the metrics;
* :mod:`.adam` - the projected, batched, jitted Adam loop the searches share (compiled
  once per loss function).
"""

from ..recovery.margins import RecoveryMargins as RecoveryMargins
from ..recovery.margins import recovery_margins as recovery_margins
from .adam import AdamOptions as AdamOptions
from .adam import AdamRun as AdamRun
from .adam import projected_adam as projected_adam
from .burn import BurnMetrics as BurnMetrics
from .burn import BurnResult as BurnResult
from .burn import burn_metrics as burn_metrics
from .burn import burn_search as burn_search
from .burn import burn_trajectory as burn_trajectory
from .min_torque import MinTorqueResult as MinTorqueResult
from .min_torque import min_torque_search as min_torque_search
from .pareto import ParetoResult as ParetoResult
from .pareto import pareto_front as pareto_front
from .residual import ResidualResult as ResidualResult
from .residual import fast_intervals as fast_intervals
from .residual import residual_search as residual_search
from .robust import RobustResult as RobustResult
from .robust import robust_objective as robust_objective
from .robust import robust_search as robust_search
from .robust import uncertainty_samples as uncertainty_samples
from .thruster import ThrusterResult as ThrusterResult
from .thruster import cone_landscape as cone_landscape
from .thruster import thruster_search as thruster_search
