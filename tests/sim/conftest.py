"""Helpers for the simulator tests: a swarm running in a background thread, a pymavlink client.

The swarm runs its own asyncio loop in a thread so a test can drive it with a plain blocking
pymavlink connection, the way an outside program would, and still read the ground truth.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.frames import attitude_quaternion_ned
from ftf_offboard.sim import Swarm, SwarmOptions
from ftf_offboard.ports import free_udp_port_block

GCS_SYSTEM_ID = 245
GCS_COMPONENT_ID = 190


class SwarmThread:
    """A :class:`Swarm` served by an event loop in a daemon thread."""

    def __init__(self, options: SwarmOptions) -> None:
        self.options = options
        self.swarm: Swarm | None = None
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, daemon=True)

    def _main(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._serve())
        except BaseException as error:  # noqa: BLE001 - reported to the test thread
            self._error = error
            self._ready.set()

    async def _serve(self) -> None:
        self._stop = asyncio.Event()
        async with Swarm(self.options) as swarm:
            self.swarm = swarm
            self._ready.set()
            await self._stop.wait()

    def start(self) -> Swarm:
        self._thread.start()
        self._ready.wait(10)
        if self._error is not None:
            raise self._error
        assert self.swarm is not None
        return self.swarm

    def call(self, function: Callable[[], Any]) -> Any:
        """Run ``function`` in the swarm's loop and return its result (thread-safe reads/writes)."""
        async def wrapper() -> Any:
            return function()
        return asyncio.run_coroutine_threadsafe(wrapper(), self._loop).result(5)

    def stop(self) -> None:
        if self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10)


@contextmanager
def running_swarm(**overrides: Any) -> Iterator[tuple[SwarmThread, int]]:
    """Start a swarm on free ports; yields (thread, first client port). Vehicle i sends to
    client port + i."""
    count = int(overrides.get("count", 1))
    ports = free_udp_port_block(2 * count)
    options = SwarmOptions(target_base_port=ports, bind_base_port=ports + count, **overrides)
    thread = SwarmThread(options)
    thread.start()
    try:
        yield thread, ports
    finally:
        thread.stop()


class Client:
    """A blocking pymavlink ground station (245/190) on one UDP port the vehicle sends to."""

    def __init__(self, port: int, target_system: int = 1, **kwargs: Any) -> None:
        self.connection = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=GCS_SYSTEM_ID, source_component=GCS_COMPONENT_ID, **kwargs
        )
        self.target_system = target_system
        self.mav = self.connection.mav
        self.last: dict[str, Any] = {}

    def close(self) -> None:
        self.connection.close()

    def _note(self, message: Any) -> Any:
        if message is not None and message.get_srcSystem() == self.target_system:
            self.last[message.get_type()] = message
        return message

    def recv(self, timeout: float = 0.5) -> Any:
        return self._note(self.connection.recv_match(blocking=True, timeout=timeout))

    def wait(self, kind: str | list[str], timeout: float = 5.0, condition: Callable[[Any], bool] | None = None) -> Any:
        kinds = [kind] if isinstance(kind, str) else kind
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            message = self.recv(timeout=min(0.5, max(0.01, deadline - time.monotonic())))
            if (message is not None and message.get_type() in kinds
                    and message.get_srcSystem() == self.target_system
                    and (condition is None or condition(message))):
                return message
        raise AssertionError(f"no {kinds} from system {self.target_system} within {timeout} s")

    def drain(self) -> None:
        """Read everything already queued on the socket: a client that was busy elsewhere has a
        full receive buffer, in which the kernel would drop the answer it is about to ask for."""
        while self._note(self.connection.recv_match(blocking=False)) is not None:
            pass

    def command(self, command: int, *params: float, target_component: int = 1) -> None:
        self.drain()
        p = list(params) + [math.nan] * (7 - len(params))
        self.mav.command_long_send(self.target_system, target_component, command, 0, *p)

    def command_acks(self, command: int, *params: float, count: int = 1, timeout: float = 3.0) -> list[int]:
        """Send a COMMAND_LONG and collect ``count`` COMMAND_ACK results for it."""
        self.command(command, *params)
        results = []
        for _ in range(count):
            ack = self.wait("COMMAND_ACK", timeout, lambda m: m.command == command)
            assert ack.target_system == GCS_SYSTEM_ID and ack.target_component == GCS_COMPONENT_ID
            assert ack.get_srcComponent() == 1
            results.append(ack.result)
        return results

    def heartbeat(self, timeout: float = 3.0) -> Any:
        return self.wait("HEARTBEAT", timeout)

    def send_attitude(self, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0, thrust: float = 0.5) -> None:
        """SET_ATTITUDE_TARGET with NED/FRD Euler angles (rad), rates ignored (mask 7), as MAVSDK."""
        from ftf_offboard.frames import quaternion_from_euler

        q = quaternion_from_euler([roll, pitch, yaw]).tolist()
        self.mav.set_attitude_target_send(0, self.target_system, 1, 7, q, 0.0, 0.0, 0.0, thrust)

    def send_position(self, x: float, y: float, z: float, yaw: float = math.nan) -> None:
        mask = 0x0DF8 if math.isfinite(yaw) else 0x09F8 | 0x0400
        self.mav.set_position_target_local_ned_send(
            0, self.target_system, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, x, y, z, 0, 0, 0, 0, 0, 0,
            yaw if math.isfinite(yaw) else 0.0, 0.0,
        )

    def set_interval(self, message_id: int, interval_us: float) -> None:
        assert self.command_acks(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_us) == [0]

    def mode(self) -> tuple[int, int, int]:
        hb = self.heartbeat()
        return hb.base_mode, hb.custom_mode, hb.system_status


def attitude_q(euler_enu: list[float]) -> list[float]:
    return attitude_quaternion_ned(euler_enu).tolist()


@pytest.fixture
def swarm_factory() -> Callable[..., Any]:
    return running_swarm


def lockstep_step(client: Client, send: Callable[[], None]) -> Any:
    """One lockstep period: send a setpoint, return the next LOCAL_POSITION_NED (20 ms stream)."""
    previous = client.last.get("LOCAL_POSITION_NED")
    after = -1 if previous is None else previous.time_boot_ms
    send()
    return client.wait("LOCAL_POSITION_NED", 10.0, lambda m: m.time_boot_ms > after)


def fly_for(client: Client, seconds: float, send: Callable[[], None]) -> Any:
    """Stream ``send`` once per 20 ms period for ``seconds`` of simulated time (lockstep)."""
    message = None
    for _ in range(round(seconds / 0.02)):
        message = lockstep_step(client, send)
    return message


def start_offboard(client: Client, thrust: float = 0.5) -> None:
    """Stream a level setpoint, switch to OFFBOARD and arm (the MAVSDK order: setpoints first)."""
    client.set_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000)
    fly_for(client, 0.2, lambda: client.send_attitude(thrust=thrust))
    assert client.command_acks(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0, count=2) == [0, 0]
    assert client.command_acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [0]
