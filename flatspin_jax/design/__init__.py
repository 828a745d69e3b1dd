"""Design searches: the torque or thruster that recovers fast with the least residual.

One module per search (issue 4):

* :mod:`.margins` - smooth fast-recovery margins, the constraints;
* :mod:`.residual` - least dE_max(inf) at a given |T| (direction alpha);
* :mod:`.min_torque` - smallest |T| with a fast recovery;
* :mod:`._adam` - the projected, batched, jitted Adam loop the searches share.
"""

from ._adam import AdamRun as AdamRun
from ._adam import projected_adam as projected_adam
from .margins import RecoveryMargins as RecoveryMargins
from .margins import recovery_margins as recovery_margins
from .min_torque import MinTorqueResult as MinTorqueResult
from .min_torque import min_torque_search as min_torque_search
from .residual import ResidualResult as ResidualResult
from .residual import fast_intervals as fast_intervals
from .residual import residual_search as residual_search
