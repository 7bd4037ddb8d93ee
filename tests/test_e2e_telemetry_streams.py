"""End to end: ``[control] telemetry_streams = "needed"`` over real UDP against the built-in
PX4-like simulator (which streams PX4 v1.16's onboard defaults for what it produces and obeys
SET_MESSAGE_INTERVAL as PX4 does): the streams the formation does not read stop,
GLOBAL_POSITION_INT slows to 10 Hz, and the flight takes off, flies the formation and lands as
with every stream. ``tests/test_real_px4.py`` flies the same setting on real PX4."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from e2e_flights import (
    PX4_UNREAD_STREAMS,
    finish,
    run_summary,
    start_flight,
    start_simulator,
    stream_rates,
    tlog_messages,
    write_config,
)

from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.supervisor.autopilot import NEEDED_GLOBAL_POSITION_RATE_HZ

BUILTIN_UNREAD_STREAMS = {"ATTITUDE_QUATERNION", "GPS_RAW_INT", "VFR_HUD", "ATTITUDE_TARGET",
                          "POSITION_TARGET_LOCAL_NED", "ALTITUDE"}
"""The unread PX4 streams the built-in vehicle produces."""


def test_needed_streams_stop_what_the_formation_does_not_read(children: Any, tmp_path: Path) -> None:
    target = free_udp_port_block(3)
    start_simulator(children, target, free_udp_port_block(3, avoid=range(target, target + 3)))
    config = write_config(tmp_path, target, duration_s=15.0)
    text = config.read_text()
    assert "\n[control]\n" in text
    config.write_text(text.replace("\n[control]\n", '\n[control]\ntelemetry_streams = "needed"\n', 1))

    code, stderr = finish(start_flight(children, config, tmp_path / "run"))
    assert code == 0, stderr[-2000:]
    summary = run_summary(tmp_path / "run")
    for system_id, (name, vehicle) in enumerate(summary["vehicles"].items(), start=1):
        assert (vehicle["role"], vehicle["armed"]) == ("landed", False), (name, vehicle)
        before, rates = stream_rates(tlog_messages(tmp_path / "run" / f"{name}.tlog"), system_id)
        assert BUILTIN_UNREAD_STREAMS <= before, (name, BUILTIN_UNREAD_STREAMS - before)
        assert not PX4_UNREAD_STREAMS & set(rates), (name, PX4_UNREAD_STREAMS & set(rates))
        assert abs(rates["GLOBAL_POSITION_INT"] - NEEDED_GLOBAL_POSITION_RATE_HZ) < 2.0, (name, rates)
        assert abs(rates["ATTITUDE"] - 50.0) < 5.0 and abs(rates["LOCAL_POSITION_NED"] - 50.0) < 5.0, (name, rates)
        assert {"HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE"} <= set(rates), (name, rates)
    assert summary["results"]["overall"]["steady_state_error_m"] < 5e-2
