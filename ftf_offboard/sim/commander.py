"""PX4's commander as the simulated vehicle reproduces it: modes, arming, failsafes, auto-disarm.

No I/O and no physics here: callers pass the simulated time, whether the offboard signal is
fresh and whether the vehicle is landed; the commander answers with MAV_RESULT codes and queues
the STATUSTEXT lines PX4 would print. Behaviour follows a real PX4 v1.16 SITL without RC
(reference §15):

- boot disarmed in AUTO.LOITER; mode changes are always accepted while disarmed;
- armed, OFFBOARD needs a fresh setpoint stream (else TEMPORARILY_REJECTED), manual modes need
  RC (absent, so rejected); arming is refused in OFFBOARD without a stream and in manual modes;
- disarming in the air needs the force code 21196;
- OFFBOARD armed with the stream lost for COM_OF_LOSS_T: "Failsafe activated" and the
  COM_OBL_RC_ACT fallback (Position by default, which without RC descends and lands);
- auto-disarm COM_DISARM_LAND after landing, COM_DISARM_PRFLT after arming without takeoff;
  after a disarm the mode reverts to the last mode the user selected.

NAV_TAKEOFF, NAV_LAND and NAV_RETURN_TO_LAUNCH change the mode but not the user-selected mode,
which is why PX4 shows OFFBOARD again after "Disarmed by landing".
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.mavlink.px4 import MAV_AUTOPILOT_PX4, Px4Mode, px4_base_mode
from ftf_offboard.sim.params import ParameterTable

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED

FORCE_DISARM_MAGIC = 21196
"""COMPONENT_ARM_DISARM param2 that disarms even in the air (PX4, MAVSDK's kill())."""

MANUAL_MODES = frozenset({Px4Mode.MANUAL, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.STABILIZED, Px4Mode.ACRO})
"""Modes that need a manual control input, which the simulated vehicle never has."""

UNAVAILABLE_AUTO_MODES = frozenset(
    {Px4Mode.AUTO_MISSION, Px4Mode.AUTO_READY, Px4Mode.AUTO_FOLLOW_TARGET, Px4Mode.AUTO_PRECLAND}
)
"""Modes that need something the vehicle does not have (a mission, a target, a beacon)."""

OFFBOARD_LOSS_FALLBACK: dict[int, Px4Mode | None] = {
    0: Px4Mode.POSCTL,
    1: Px4Mode.ALTCTL,
    2: Px4Mode.STABILIZED,
    3: Px4Mode.AUTO_RTL,
    4: Px4Mode.AUTO_LAND,
    5: Px4Mode.AUTO_LOITER,
    6: None,
    7: None,
}
"""COM_OBL_RC_ACT → mode after offboard loss; None: terminate (6) or disarm (7)."""

SEVERITY_CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
SEVERITY_INFO = mavlink.MAV_SEVERITY_INFO

_MODE_NAMES = {
    Px4Mode.OFFBOARD: "Offboard",
    Px4Mode.POSCTL: "Position",
    Px4Mode.ALTCTL: "Altitude",
    Px4Mode.STABILIZED: "Stabilized",
    Px4Mode.MANUAL: "Manual",
    Px4Mode.ACRO: "Acro",
    Px4Mode.AUTO_MISSION: "Mission",
    Px4Mode.AUTO_READY: "Ready",
    Px4Mode.AUTO_FOLLOW_TARGET: "Follow Target",
    Px4Mode.AUTO_PRECLAND: "Precision Land",
}


class Commander:
    """One vehicle's mode and arming state machine.

    Attributes:
        mode: the mode the vehicle flies (and reports).
        user_mode: the last mode selected by DO_SET_MODE / SET_MODE.
        armed: motors armed.
        failsafe: a failsafe is active (system_status CRITICAL).
        terminated: flight termination happened (COM_OBL_RC_ACT 6); motors stay off.
        mode_revision: incremented on every mode change, so the navigator restarts the mode.
        messages: STATUSTEXT lines (severity, text) waiting to be sent.
    """

    AUTOPILOT = MAV_AUTOPILOT_PX4
    """HEARTBEAT.autopilot."""
    DOUBLE_MODE_ACK = True
    """PX4 answers DO_SET_MODE twice: ACCEPTED at once, then the commander's result."""

    def __init__(self, params: ParameterTable) -> None:
        self._params = params
        self.mode = Px4Mode.AUTO_LOITER
        self.user_mode = Px4Mode.AUTO_LOITER
        self.armed = False
        self.failsafe = False
        self.terminated = False
        self.mode_revision = 0
        self.messages: list[tuple[int, str]] = []
        self._armed_at_s = 0.0
        self._landed_at_s = 0.0
        self._has_flown = False
        self._was_landed = True

    def _say(self, severity: int, text: str) -> None:
        self.messages.append((severity, text))

    def heard(self, system_id: int, now_s: float) -> None:
        """A HEARTBEAT from ``system_id``: nothing here (PX4's data-link-loss failsafe, on a
        ground station's heartbeats, is not reproduced; its offboard-loss failsafe is, on the
        setpoints)."""

    def _enter(self, mode: Px4Mode) -> None:
        if mode is not self.mode:
            self.mode = mode
            self.mode_revision += 1

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode: PX4's main << 16 | sub << 24."""
        return self.mode.custom_mode

    @staticmethod
    def mode_from_do_set_mode(main_mode: int, sub_mode: int) -> Px4Mode | None:
        """The mode DO_SET_MODE's param2 (main) and param3 (sub) name, None if none."""
        return Px4Mode.from_main_sub(main_mode, sub_mode)

    @staticmethod
    def mode_from_custom_mode(custom_mode: int) -> Px4Mode | None:
        """The mode SET_MODE's custom_mode names, None if none."""
        return Px4Mode.from_custom_mode(custom_mode)

    def base_mode(self, offboard_attitude: bool) -> int:
        """HEARTBEAT.base_mode; ``offboard_attitude``: attitude/position setpoints are fresh."""
        return px4_base_mode(self.mode, self.armed, offboard_attitude=offboard_attitude)

    def system_status(self, offboard_signal: bool) -> int:
        """HEARTBEAT.system_status as PX4 v1.16 reports it (§15)."""
        if self.terminated:
            return mavlink.MAV_STATE_FLIGHT_TERMINATION
        if self.armed:
            return mavlink.MAV_STATE_CRITICAL if self.failsafe else mavlink.MAV_STATE_ACTIVE
        if self.mode is Px4Mode.OFFBOARD and not offboard_signal:
            return mavlink.MAV_STATE_UNINIT
        return mavlink.MAV_STATE_STANDBY

    def select_mode(self, mode: Px4Mode, offboard_signal: bool) -> int:
        """A user's mode request (DO_SET_MODE, SET_MODE): the MAV_RESULT and, if accepted, the switch."""
        if self.armed and (
            mode in MANUAL_MODES
            or mode in UNAVAILABLE_AUTO_MODES
            or (mode is Px4Mode.OFFBOARD and not offboard_signal)
        ):
            self._say(SEVERITY_CRITICAL, f"Switching to {_MODE_NAMES[mode]} is currently not available")
            return TEMPORARILY_REJECTED
        self.user_mode = mode
        self.failsafe = False
        self._enter(mode)
        return ACCEPTED

    def command_mode(self, mode: Px4Mode) -> int:
        """NAV_TAKEOFF / NAV_LAND / NAV_RETURN_TO_LAUNCH: switch without changing the user mode."""
        if mode is Px4Mode.AUTO_LAND:
            self._say(SEVERITY_INFO, "Landing at current position")
        self.failsafe = False
        self._enter(mode)
        return ACCEPTED

    def takeoff_complete(self) -> None:
        """AUTO.TAKEOFF reached its altitude: hold there, as PX4 does."""
        self._enter(Px4Mode.AUTO_LOITER)

    def arm(self, now_s: float, offboard_signal: bool, landed: bool) -> int:
        """COMPONENT_ARM_DISARM with param1 = 1."""
        if self.armed:
            return ACCEPTED
        if self.terminated:
            self._say(SEVERITY_CRITICAL, "Arming denied: flight terminated")
            return TEMPORARILY_REJECTED
        if self.mode in MANUAL_MODES:
            self._say(SEVERITY_CRITICAL, "Arming denied: manual control lost")
            return TEMPORARILY_REJECTED
        if self.mode in UNAVAILABLE_AUTO_MODES or (self.mode is Px4Mode.OFFBOARD and not offboard_signal):
            self._say(SEVERITY_CRITICAL, "Arming denied: Resolve system health failures first")
            return TEMPORARILY_REJECTED
        if not landed:
            self._say(SEVERITY_CRITICAL, "Arming denied: vehicle not landed")
            return TEMPORARILY_REJECTED
        self.armed = True
        self.failsafe = False
        self._armed_at_s = now_s
        self._has_flown = False
        self._was_landed = True
        self._say(SEVERITY_INFO, "Armed by external command")
        return ACCEPTED

    def disarm(self, landed: bool, forced: bool, reason: str = "Disarmed by external command") -> int:
        """COMPONENT_ARM_DISARM with param1 = 0 (``forced``: param2 = 21196)."""
        if not self.armed:
            return ACCEPTED
        if not landed and not forced:
            self._say(SEVERITY_CRITICAL, "Disarming denied: not landed")
            return TEMPORARILY_REJECTED
        self.armed = False
        self.failsafe = False
        self._say(SEVERITY_INFO, reason)
        self._enter(self.user_mode)
        return ACCEPTED

    def update(self, now_s: float, offboard_signal: bool, landed: bool) -> None:
        """Advance the state machine to ``now_s``: landing detection events, failsafes, auto-disarm."""
        if self.armed and not landed:
            self._has_flown = True
        if landed and not self._was_landed and self.armed:
            self._landed_at_s = now_s
            self._say(SEVERITY_INFO, "Landing detected")
        self._was_landed = landed
        if self.armed and self.mode is Px4Mode.OFFBOARD and not offboard_signal and not self.failsafe:
            self._offboard_lost(landed)
        if not self.armed or not landed:
            return
        if self._has_flown:
            delay = self._params["COM_DISARM_LAND"]
            if delay > 0 and now_s - self._landed_at_s >= delay:
                self.disarm(landed=True, forced=False, reason="Disarmed by landing")
        else:
            delay = self._params["COM_DISARM_PRFLT"]
            if delay > 0 and now_s - self._armed_at_s >= delay:
                self.disarm(landed=True, forced=False, reason="Disarmed by auto preflight disarming")

    def _offboard_lost(self, landed: bool) -> None:
        self._say(SEVERITY_CRITICAL, "Failsafe activated")
        action = int(self._params["COM_OBL_RC_ACT"])
        fallback = OFFBOARD_LOSS_FALLBACK.get(action, Px4Mode.POSCTL)
        if fallback is None:
            if action == 6:
                self.terminated = True
            self.disarm(landed=landed, forced=True, reason="Disarmed by failsafe")
            return
        self.failsafe = True
        self._enter(fallback)
