"""The paper's control laws: pure numpy, no I/O, vectorized over vehicles.

Vectors are ``(n, 3)``, per-vehicle scalars ``(n,)``; inputs are never modified. Equation numbers
are the paper's (SPEC.md writes each one out).
"""

from ftf_offboard.laws.attitude import AttitudeGains, attitude_torque, control_effectiveness
from ftf_offboard.laws.consensus import (
    SCHEMES,
    ConsensusGains,
    check_scheme,
    consensus_acceleration,
    tracking_error,
)
from ftf_offboard.laws.differentiator import PAPER_TIME_CONSTANT_S, differentiator_step
from ftf_offboard.laws.graph import Graph
from ftf_offboard.laws.observer import (
    ObserverGains,
    observer_derivatives,
    observer_settling_bound,
    observer_step,
)
from ftf_offboard.laws.sig import sig
from ftf_offboard.laws.thrust import (
    STANDARD_GRAVITY_MPS2,
    ActuatorLimits,
    limit_acceleration,
    normalized_thrust,
    thrust_attitude,
)

__all__ = [
    "SCHEMES",
    "PAPER_TIME_CONSTANT_S",
    "STANDARD_GRAVITY_MPS2",
    "ActuatorLimits",
    "AttitudeGains",
    "ConsensusGains",
    "Graph",
    "ObserverGains",
    "attitude_torque",
    "check_scheme",
    "consensus_acceleration",
    "control_effectiveness",
    "differentiator_step",
    "limit_acceleration",
    "normalized_thrust",
    "observer_derivatives",
    "observer_settling_bound",
    "observer_step",
    "sig",
    "thrust_attitude",
    "tracking_error",
]
