"""The ArduPilot Copter adapter: HEARTBEATs as the real ArduCopter 4.7.0-dev SITL sends them
(values measured on ../shared/ardupilot-sitl), the commands it sends, and the parameters it
wants. The exchange with the real vehicle is flown in tests/test_real_ardupilot.py."""

from __future__ import annotations

import math

import pytest

from ftf_offboard.supervisor.ardupilot import ArduPilotAutopilot, CopterMode
from ftf_offboard.supervisor.autopilot import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    FlightMode,
    Px4Autopilot,
    autopilot_named,
)


@pytest.mark.parametrize(("base_mode", "custom_mode", "mode", "label", "armed"), [
    (81, 0, FlightMode.MANUAL, "STABILIZE", False),        # as it boots
    (89, 0, FlightMode.MANUAL, "STABILIZE", False),
    (89, 20, FlightMode.EXTERNAL, "GUIDED_NOGPS", False),
    (209, 20, FlightMode.EXTERNAL, "GUIDED_NOGPS", True),  # flying on our setpoints
    (217, 9, FlightMode.LAND, "LAND", True),
    (89, 9, FlightMode.LAND, "LAND", False),               # landed and disarmed itself
    (217, 4, FlightMode.OTHER, "GUIDED", True),            # GUIDED is not ours: a takeover
    (217, 5, FlightMode.HOLD, "LOITER", True),
    (217, 17, FlightMode.HOLD, "BRAKE", True),
    (217, 6, FlightMode.RETURN, "RTL", True),
    (217, 2, FlightMode.MANUAL, "ALT_HOLD", True),
    (217, 99, FlightMode.OTHER, "ArduCopter(99)", True),
])
def test_heartbeats_decode_as_measured(base_mode: int, custom_mode: int, mode: FlightMode, label: str,
                                       armed: bool) -> None:
    decoded = ArduPilotAutopilot().decode(base_mode, custom_mode)
    assert (decoded.mode, decoded.label, decoded.armed) == (mode, label, armed)


def test_commands_are_guided_nogps_arm_and_land_by_mode() -> None:
    adapter = autopilot_named("ardupilot")
    assert adapter.name == "ardupilot"
    for armed in (False, True):
        command = adapter.external_control_command(armed)
        assert command.command == MAV_CMD_DO_SET_MODE and command.params[:2] == (1.0, float(CopterMode.GUIDED_NOGPS))
    land = adapter.land_command()
    assert land.command == MAV_CMD_DO_SET_MODE and land.params[:2] == (1.0, 9.0)
    arm = adapter.arm_command()
    assert arm.command == MAV_CMD_COMPONENT_ARM_DISARM and arm.params[:2] == (1.0, 0.0)
    # ArduPilot reads every parameter: none is NaN (PX4's "unset" convention)
    assert all(math.isfinite(p) for c in (land, arm, adapter.external_control_command(False)) for p in c.params)
    assert adapter.attitude_target_thrust(0.42) == (7, 0.42)


def test_guid_options_gets_bit_3_and_keeps_the_others() -> None:
    adapter = ArduPilotAutopilot()
    assert adapter.parameter_target("GUID_OPTIONS", 0.0) == 8.0
    assert adapter.parameter_target("GUID_OPTIONS", 65.0) == 73.0
    assert adapter.parameter_target("GUID_OPTIONS", 8.0) is None
    assert adapter.parameter_target("GUID_OPTIONS", 72.0) is None
    assert adapter.parameter_target("MOT_THST_HOVER", 0.39) is None


def test_hover_thrust_far_from_mot_thst_hover_is_warned() -> None:
    adapter = ArduPilotAutopilot()
    assert adapter.parameter_check("MOT_THST_HOVER", 0.39, 0.37) is None
    warning = adapter.parameter_check("MOT_THST_HOVER", 0.39, 0.5)
    assert warning is not None and "MOT_THST_HOVER is 0.390" in warning and "0.500" in warning
    assert "\n" not in warning


def test_px4_adapter_reads_only_its_hover_thrust() -> None:
    px4 = Px4Autopilot()
    assert px4.parameters == ("MPC_THR_HOVER",) and not px4.data_stream_fallback and px4.connect_timeout_s == 30.0
    assert ArduPilotAutopilot().connect_timeout_s > 41.0     # SITL's EKF uses GPS after ≈ 41 s
