"""The yaw reference ψ_d of (23): the leader's heading, and a bounded turn rate.

Pure functions; angles are ENU yaw in radians (from East, counter-clockwise), as inside the
supervisor (docs/frames.md). (23) computes roll and pitch for ψ_d, so a ψ_d that jumps (a
waypoint corner, the leader's first motion) tilts every vehicle the wrong way until it has
turned: ψ_d therefore turns at most at a bounded rate, as PX4's own MPC_YAWRAUTO_MAX does.
"""

from __future__ import annotations

import math

import numpy as np

from ftf_offboard.frames import wrap_angle
from ftf_offboard.trajectories import Trajectory

MOVING_SPEED_MPS = 0.1
"""Below this horizontal speed the leader has no heading: ``along_track`` holds the last one, m/s."""
FIRST_HEADING_STEP_S = 0.05
"""Sampling step when looking for the leader's first motion, s."""
FIRST_HEADING_HORIZON_S = 600.0
"""Longest look-ahead for the leader's first motion, s."""


def track_heading(velocity_enu: np.ndarray, held_rad: float) -> float:
    """The direction of the leader's horizontal velocity (ENU, m/s), or ``held_rad`` while it
    is slower than :data:`MOVING_SPEED_MPS`."""
    if math.hypot(velocity_enu[0], velocity_enu[1]) <= MOVING_SPEED_MPS:
        return held_rad
    return math.atan2(velocity_enu[1], velocity_enu[0])


def first_heading(leader: Trajectory, horizon_s: float = FIRST_HEADING_HORIZON_S) -> float | None:
    """The heading the leader first moves along (ENU rad), looking ahead from t = 0 (a leader
    that starts at rest has no heading at 0); None if it never moves within ``horizon_s``."""
    end = horizon_s if leader.duration_s is None else min(horizon_s, leader.duration_s)
    for t in np.arange(0.0, end + FIRST_HEADING_STEP_S, FIRST_HEADING_STEP_S):
        velocity = leader.sample(float(t))[1]
        if math.hypot(velocity[0], velocity[1]) > MOVING_SPEED_MPS:
            return math.atan2(velocity[1], velocity[0])
    return None


def rate_limited(current_rad: np.ndarray, target_rad: np.ndarray, max_step_rad: float) -> np.ndarray:
    """Each ``current`` yaw turned towards its ``target`` the short way round by at most
    ``max_step_rad`` (rate limit × elapsed time), wrapped to (−π, π]; ``(n,)`` arrays."""
    error = wrap_angle(np.asarray(target_rad, dtype=float) - np.asarray(current_rad, dtype=float))
    return wrap_angle(current_rad + np.clip(error, -max_step_rad, max_step_rad))
