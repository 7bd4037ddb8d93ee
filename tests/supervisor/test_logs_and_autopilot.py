"""A .tlog pymavlink reads back; the PX4 adapter's encodings (mavlink-px4-surface.md §3, §5)."""

from __future__ import annotations

import math
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from ftf_offboard.mavlink.px4 import Px4Mode, px4_base_mode
from ftf_offboard.supervisor.autopilot import FlightMode, Px4Autopilot
from ftf_offboard.supervisor.logs import TlogWriter


def test_tlog_frames_read_back_with_pymavlink(tmp_path: Path) -> None:
    codec = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    path = tmp_path / "uav3.tlog"
    writer = TlogWriter(path)
    for k in range(5):
        writer.write(bytes(codec.local_position_ned_encode(20 * k, k, 0.0, -1.0, 0.0, 0.0, 0.0).pack(codec)))
    writer.close()
    log = mavutil.mavlink_connection(str(path))
    messages = []
    while (message := log.recv_match()) is not None:
        messages.append(message)
    assert [m.x for m in messages] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert all(m.get_srcSystem() == 3 for m in messages)
    stamps = [m._timestamp for m in messages]
    assert stamps == sorted(stamps) and stamps[0] > 1.6e9   # Unix seconds from the 8-byte µs prefix


def test_px4_adapter_decodes_heartbeats_and_encodes_offboard_arm_land() -> None:
    px4 = Px4Autopilot()
    armed_offboard = px4.decode(px4_base_mode(Px4Mode.OFFBOARD, True), Px4Mode.OFFBOARD.custom_mode)
    assert armed_offboard.mode is FlightMode.EXTERNAL and armed_offboard.armed
    hold = px4.decode(29, 50593792)   # measured on PX4 v1.16: boot AUTO.LOITER, disarmed
    assert hold.mode is FlightMode.HOLD and not hold.armed and hold.label == "AUTO.LOITER"
    posctl = px4.decode(209, 196608)  # offboard-loss fallback
    assert posctl.mode is FlightMode.MANUAL and posctl.armed
    offboard = px4.external_control_command(armed=True)
    assert offboard.command == 176 and offboard.params[:3] == (129.0, 6.0, 0.0)
    assert px4.arm_command().command == 400 and px4.arm_command().params[0] == 1.0
    land = px4.land_command()
    assert land.command == 21 and all(math.isnan(p) for p in land.params)
    assert px4.attitude_target_thrust(0.61) == (7, 0.61)


def test_px4_adapter_reads_mpc_thr_hover_and_warns_when_the_config_disagrees() -> None:
    px4 = Px4Autopilot()
    assert px4.parameters == ("MPC_THR_HOVER",)
    assert px4.parameter_target("MPC_THR_HOVER", 0.5) is None
    assert px4.parameter_check("MPC_THR_HOVER", 0.52, 0.5) is None
    warning = px4.parameter_check("MPC_THR_HOVER", 0.62, 0.5)
    assert warning is not None and "MPC_THR_HOVER is 0.620" in warning and "0.500" in warning
