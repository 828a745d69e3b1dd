"""Closed forms of the two seed papers, one module per paper, and their printed numbers.

* :mod:`.minor_axis` - paper 000 (torque on the minor axis x: first integrals, the
  pendulum in u, the critical torque T1*);
* :mod:`.equatorial` - paper 001 (equatorial torque: averaged rates, the alpha-phi
  system, Fresnel asymptotics of dE_max);
* :mod:`.published` - every number either paper prints that the code or the tests
  compare with, as printed.
"""

from . import equatorial as equatorial
from . import minor_axis as minor_axis
from . import published as published
