"""The physical model: the rigid body (inertias, energy, momentum), torques and thrusters,
initial states, the Euler vector field, and units and named constants. Imports nothing
from the rest of the package."""
