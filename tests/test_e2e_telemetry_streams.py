"""End to end: ``[control] telemetry_streams = "needed"`` over real UDP against the built-in
PX4-like simulator (which streams PX4 v1.16's onboard defaults and obeys SET_MESSAGE_INTERVAL as
PX4 does): the streams the formation does not read stop, GLOBAL_POSITION_INT slows to 10 Hz,
and the flight takes off, flies the formation and lands as with every stream."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from e2e_flights import finish, run_summary, start_flight, start_simulator, tlog_messages, write_config
from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.supervisor.autopilot import NEEDED_GLOBAL_POSITION_RATE_HZ, Px4Autopilot

STOPPED = {"ATTITUDE_QUATERNION", "GPS_RAW_INT", "VFR_HUD", "ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED",
           "ALTITUDE"}
"""What PX4's adapter stops, by name, written out here rather than read from the adapter."""
SETTLED_AFTER_MS = 3000
"""Vehicle time after a vehicle's first position sample by which the requests have taken effect
(they go out as soon as its heartbeat is heard, and again every 2 s while connecting)."""


def _rates_after(messages: list[Any], system_id: int) -> tuple[set[str], dict[str, float], set[str]]:
    """The vehicle's message names before :data:`SETTLED_AFTER_MS`, and after it each name's
    rate (count over the span of LOCAL_POSITION_NED's time_boot_ms), Hz; and the names after."""
    own = [m for m in messages if m.get_srcSystem() == system_id and m.get_type() != "BAD_DATA"]
    first_ms = next(m.time_boot_ms for m in own if m.get_type() == "LOCAL_POSITION_NED")
    split = next(k for k, m in enumerate(own)
                 if m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms >= first_ms + SETTLED_AFTER_MS)
    before = {m.get_type() for m in own[:split]}
    after = own[split:]
    positions = [m.time_boot_ms for m in after if m.get_type() == "LOCAL_POSITION_NED"]
    span_s = (positions[-1] - positions[0]) / 1000.0
    counts: dict[str, int] = {}
    for message in after:
        counts[message.get_type()] = counts.get(message.get_type(), 0) + 1
    return before, {name: count / span_s for name, count in counts.items()}, set(counts)


def test_needed_streams_stop_what_the_formation_does_not_read(children: Any, tmp_path: Path) -> None:
    assert set(Px4Autopilot.needed_stream_rates_hz) >= {31, 24, 74, 83, 85, 141, 33}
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
        before, rates, after = _rates_after(tlog_messages(tmp_path / "run" / f"{name}.tlog"), system_id)
        assert STOPPED <= before, (name, STOPPED - before)
        assert not STOPPED & after, (name, STOPPED & after)
        assert abs(rates["GLOBAL_POSITION_INT"] - NEEDED_GLOBAL_POSITION_RATE_HZ) < 2.0, (name, rates)
        assert abs(rates["ATTITUDE"] - 50.0) < 5.0 and abs(rates["LOCAL_POSITION_NED"] - 50.0) < 5.0, (name, rates)
        assert {"HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE"} <= after, (name, after)
    assert summary["results"]["overall"]["steady_state_error_m"] < 5e-2
