"""PX4's encoding of flight modes and state on MAVLink.

PX4 packs its mode into HEARTBEAT.custom_mode as the little-endian union
``{uint16 reserved; uint8 main_mode; uint8 sub_mode}``, so
``custom_mode = main << 16 | sub << 24`` (PX4 ``src/modules/commander/px4_custom_mode.h``).
HEARTBEAT.base_mode always carries MAV_MODE_FLAG_CUSTOM_MODE_ENABLED plus flags derived from
the control mode (PX4 ``ModeUtil/control_mode.cpp``) and SAFETY_ARMED when armed; the values
below are the ones a real PX4 v1.16 SITL was measured sending.

The simulator encodes with this module; the supervisor's PX4 adapter decodes with it.
"""

from __future__ import annotations

import enum

MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_QUADROTOR = 2

FLAG_CUSTOM_MODE_ENABLED = 1
FLAG_GUIDED_ENABLED = 8
FLAG_STABILIZE_ENABLED = 16
FLAG_AUTO_ENABLED = 4
FLAG_MANUAL_INPUT_ENABLED = 64
FLAG_SAFETY_ARMED = 128


class Px4MainMode(enum.IntEnum):
    """PX4's main modes (``PX4_CUSTOM_MAIN_MODE_*``)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class Px4AutoSubMode(enum.IntEnum):
    """PX4's AUTO sub-modes (``PX4_CUSTOM_SUB_MODE_AUTO_*``)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """HEARTBEAT/SET_MODE custom_mode of a PX4 (main, sub) mode: ``main << 16 | sub << 24``."""
    if not (0 <= main_mode <= 255 and 0 <= sub_mode <= 255):
        raise ValueError(f"PX4 main/sub mode must be bytes, got {main_mode}/{sub_mode}")
    return (main_mode << 16) | (sub_mode << 24)


def decode_px4_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode; the reserved low 16 bits are ignored."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


class Px4Mode(enum.Enum):
    """The PX4 flight modes a multicopter reports, valued by their (main, sub) pair.

    The names are the ones PX4 and QGroundControl show (AUTO.LOITER is "Hold").
    """

    MANUAL = (Px4MainMode.MANUAL, 0)
    ALTCTL = (Px4MainMode.ALTCTL, 0)
    POSCTL = (Px4MainMode.POSCTL, 0)
    ACRO = (Px4MainMode.ACRO, 0)
    OFFBOARD = (Px4MainMode.OFFBOARD, 0)
    STABILIZED = (Px4MainMode.STABILIZED, 0)
    AUTO_READY = (Px4MainMode.AUTO, Px4AutoSubMode.READY)
    AUTO_TAKEOFF = (Px4MainMode.AUTO, Px4AutoSubMode.TAKEOFF)
    AUTO_LOITER = (Px4MainMode.AUTO, Px4AutoSubMode.LOITER)
    AUTO_MISSION = (Px4MainMode.AUTO, Px4AutoSubMode.MISSION)
    AUTO_RTL = (Px4MainMode.AUTO, Px4AutoSubMode.RTL)
    AUTO_LAND = (Px4MainMode.AUTO, Px4AutoSubMode.LAND)
    AUTO_FOLLOW_TARGET = (Px4MainMode.AUTO, Px4AutoSubMode.FOLLOW_TARGET)
    AUTO_PRECLAND = (Px4MainMode.AUTO, Px4AutoSubMode.PRECLAND)

    @property
    def main_mode(self) -> int:
        """The main mode byte."""
        return int(self.value[0])

    @property
    def sub_mode(self) -> int:
        """The sub mode byte (0 outside AUTO)."""
        return int(self.value[1])

    @property
    def custom_mode(self) -> int:
        """This mode's HEARTBEAT custom_mode."""
        return px4_custom_mode(self.main_mode, self.sub_mode)

    @property
    def label(self) -> str:
        """The mode as PX4 prints it: ``AUTO.LOITER``, ``OFFBOARD``."""
        return self.name.replace("AUTO_", "AUTO.", 1)

    @classmethod
    def from_main_sub(cls, main_mode: int, sub_mode: int) -> Px4Mode | None:
        """The mode of a (main, sub) pair as PX4 interprets a DO_SET_MODE request, or None.

        Outside AUTO the sub mode is ignored; AUTO with sub mode 0 means MISSION, as PX4's
        commander does.
        """
        if main_mode == Px4MainMode.AUTO and sub_mode == 0:
            sub_mode = Px4AutoSubMode.MISSION
        elif main_mode != Px4MainMode.AUTO:
            sub_mode = 0
        for mode in cls:
            if mode.value == (main_mode, sub_mode):
                return mode
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode | None:
        """The mode a HEARTBEAT custom_mode reports, or None for an unknown pair."""
        return cls.from_main_sub(*decode_px4_custom_mode(custom_mode))


def px4_base_mode(mode: Px4Mode, armed: bool, *, offboard_attitude: bool = True) -> int:
    """HEARTBEAT.base_mode as PX4 sends it for ``mode``.

    Measured on PX4 v1.16 SITL: MANUAL/STABILIZED/ALTCTL/POSCTL 81, ACRO 65, every AUTO mode 29,
    OFFBOARD 17 with attitude or position setpoints fresh and 1 without (``offboard_attitude``
    False), each +128 when armed.
    """
    flags = FLAG_CUSTOM_MODE_ENABLED
    if mode in (Px4Mode.MANUAL, Px4Mode.STABILIZED, Px4Mode.ALTCTL, Px4Mode.POSCTL):
        flags |= FLAG_MANUAL_INPUT_ENABLED | FLAG_STABILIZE_ENABLED
    elif mode is Px4Mode.ACRO:
        flags |= FLAG_MANUAL_INPUT_ENABLED
    elif mode is Px4Mode.OFFBOARD:
        if offboard_attitude:
            flags |= FLAG_STABILIZE_ENABLED
    else:
        flags |= FLAG_AUTO_ENABLED | FLAG_GUIDED_ENABLED | FLAG_STABILIZE_ENABLED
    if armed:
        flags |= FLAG_SAFETY_ARMED
    return flags


def is_armed(base_mode: int) -> bool:
    """True when a HEARTBEAT.base_mode has SAFETY_ARMED set (how MAVSDK and QGC read it)."""
    return bool(base_mode & FLAG_SAFETY_ARMED)
