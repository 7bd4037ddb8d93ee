"""What each flight mode flies: the commander's mode turned into a row of firmware setpoints.

PX4 without RC, as measured (reference §15): Hold keeps the position where it was entered (on
the ground it idles); Takeoff climbs MIS_TAKEOFF_ALT above home at MPC_TKO_SPEED, then Holds;
Land holds the horizontal position and descends at MPC_LAND_SPEED; the manual modes a failsafe
falls back to (Position, Altitude, Stabilized) have no stick input, so they descend and land the
same way; Return climbs to RTL_RETURN_ALT above home, flies home and lands; Offboard flies the
last offboard setpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ftf_offboard.mavlink.px4 import Px4Mode
from ftf_offboard.sim.commander import MANUAL_MODES, Commander
from ftf_offboard.sim.firmware import KIND_ATTITUDE, KIND_POSITION, Setpoints
from ftf_offboard.sim.params import ParameterTable

TAKEOFF_REACHED_M = 0.15
"""Takeoff is complete within this distance below its target altitude, m."""
RETURN_ALTITUDE_REACHED_M = 0.5
"""Return's climb is complete within this distance of its altitude, m."""
RETURN_HOME_REACHED_M = 0.5
"""Return starts landing within this horizontal distance of home, m."""

_NAN3 = (math.nan, math.nan, math.nan)


@dataclass
class OffboardSetpoint:
    """The last offboard setpoint received, in world ENU (converted at the MAVLink edge).

    ``kind`` is one of the firmware's KIND_* values; unused fields are NaN.
    """

    kind: int
    attitude: np.ndarray
    body_rates_flu: np.ndarray
    thrust: float
    position: tuple[float, float, float] = _NAN3
    velocity: tuple[float, float, float] = _NAN3
    acceleration: tuple[float, float, float] = _NAN3
    yaw: float = math.nan


class Navigator:
    """One vehicle's mode logic; writes its row of :class:`~ftf_offboard.sim.firmware.Setpoints`."""

    def __init__(self, row: int, home_enu: np.ndarray, params: ParameterTable) -> None:
        self.row = row
        self.home_enu = np.array(home_enu, dtype=float)
        self._params = params
        self._revision = -1
        self._anchor = self.home_enu.copy()
        self._phase = 0
        self._next_anchor: tuple[float, float, float] | None = None
        self.offboard: OffboardSetpoint | None = None
        self.offboard_dirty = False

    def update(
        self,
        commander: Commander,
        setpoints: Setpoints,
        position: np.ndarray,
        euler: np.ndarray,
        landed: bool,
    ) -> None:
        """Write this vehicle's setpoint row for the commander's current mode and state."""
        row, params = self.row, self._params
        entered = commander.mode_revision != self._revision
        if entered:
            self._revision = commander.mode_revision
            self._anchor = np.array(position if self._next_anchor is None else self._next_anchor, dtype=float)
            self._next_anchor = None
            self._phase = 0
        if not commander.armed:
            setpoints.set_idle(row)
            return
        mode = commander.mode
        if mode is Px4Mode.OFFBOARD:
            # Read the limits only for a setpoint to apply: most outer ticks of a streaming
            # fleet have none (a parameter look-up was 1.6 % of the 100-vehicle grid's simulator).
            if (entered or self.offboard_dirty) and self.offboard is not None:
                self._apply_offboard(setpoints, euler, params["MPC_Z_VEL_MAX_UP"], params["MPC_Z_VEL_MAX_DN"])
            return
        climb, descent = params["MPC_Z_VEL_MAX_UP"], params["MPC_Z_VEL_MAX_DN"]
        if mode is Px4Mode.AUTO_TAKEOFF:
            target_z = self.home_enu[2] + params["MIS_TAKEOFF_ALT"]
            if position[2] >= target_z - TAKEOFF_REACHED_M:
                self._next_anchor = (self._anchor[0], self._anchor[1], target_z)
                commander.takeoff_complete()
                return
            setpoints.set_position(
                row, (self._anchor[0], self._anchor[1], target_z), climb_limit_mps=params["MPC_TKO_SPEED"],
                descent_limit_mps=descent,
            )
            return
        if landed and (mode is not Px4Mode.AUTO_RTL or self._phase == 2):
            setpoints.set_idle(row)
            return
        if mode is Px4Mode.AUTO_LAND or mode in MANUAL_MODES:
            self._descend(setpoints)
            return
        if mode is Px4Mode.AUTO_RTL:
            self._return(setpoints, position, climb, descent)
            return
        setpoints.set_position(row, tuple(self._anchor), climb_limit_mps=climb, descent_limit_mps=descent)

    def _descend(self, setpoints: Setpoints) -> None:
        speed = self._params["MPC_LAND_SPEED"]
        setpoints.set_position(
            self.row, (self._anchor[0], self._anchor[1], math.nan), velocity=(0.0, 0.0, -speed),
            climb_limit_mps=speed, descent_limit_mps=speed,
        )

    def _return(self, setpoints: Setpoints, position: np.ndarray, climb: float, descent: float) -> None:
        return_z = max(self._anchor[2], self.home_enu[2] + self._params["RTL_RETURN_ALT"])
        if self._phase == 0 and abs(position[2] - return_z) < RETURN_ALTITUDE_REACHED_M:
            self._phase = 1
        if self._phase == 1 and math.hypot(*(position[:2] - self.home_enu[:2])) < RETURN_HOME_REACHED_M:
            self._phase = 2
            self._anchor = self.home_enu.copy()
        if self._phase == 0:
            target = (self._anchor[0], self._anchor[1], return_z)
        elif self._phase == 1:
            target = (self.home_enu[0], self.home_enu[1], return_z)
        else:
            self._descend(setpoints)
            return
        setpoints.set_position(self.row, target, climb_limit_mps=climb, descent_limit_mps=descent)

    def _apply_offboard(self, setpoints: Setpoints, euler: np.ndarray, climb: float, descent: float) -> None:
        sp = self.offboard
        if sp is None:
            return
        self.offboard_dirty = False
        if sp.kind == KIND_ATTITUDE:
            setpoints.set_attitude(self.row, sp.attitude, sp.thrust)
        elif sp.kind == KIND_POSITION:
            setpoints.set_position(
                self.row, sp.position, sp.velocity, sp.acceleration, sp.yaw, climb_limit_mps=climb,
                descent_limit_mps=descent,
            )
        else:
            setpoints.set_rates(self.row, sp.body_rates_flu, sp.thrust, euler)
