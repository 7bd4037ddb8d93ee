"""ftf-offboard: fixed-time formation control of quadrotors over MAVLink.

Subpackages and modules, each with one job:

- :mod:`ftf_offboard.laws`: the paper's control laws, pure numpy, vectorized over vehicles.
- :mod:`ftf_offboard.model`: the quadrotor dynamics (2), (3).
- :mod:`ftf_offboard.frames`: the only place where ENU/FLU and NED/FRD meet.
- :mod:`ftf_offboard.paper`: Section 4 of the paper reproduced in a pure simulation.
- :mod:`ftf_offboard.sim`: the built-in PX4-like MAVLink vehicle.
- :mod:`ftf_offboard.supervisor`: the offboard formation supervisor.
"""

__version__ = "0.1.0"
