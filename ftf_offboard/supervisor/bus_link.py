"""The supervisor on the MQTT bus: fleet states and status out, operator commands in.

:class:`SupervisorBus` runs beside the control loop as its own task. It never touches the
control path: it reads a :class:`FleetSnapshot` (taken by the flight, between ticks) at
``rate_hz`` and publishes it, and hands every validated command to a callback that the flight
turns into sequencer requests. A broker that goes away costs telemetry, never the flight.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import aiomqtt
import numpy as np

from ftf_offboard.bus.bridge import MqttBridge
from ftf_offboard.bus.payloads import CommandPayload, VehicleStatePayload

if TYPE_CHECKING:
    from ftf_offboard.config import FlightConfig
    from ftf_offboard.supervisor.sequencer import Sequencer
    from ftf_offboard.supervisor.state import FleetState

log = logging.getLogger(__name__)

DEFAULT_PUBLISH_RATE_HZ = 10.0
"""How often the fleet's states and the status are published, Hz (wall clock)."""
FINAL_PUBLISH_TIMEOUT_S = 3.0
"""How long the last status (phase ``done``) may take to go out when the flight ends, s."""


@dataclass(frozen=True)
class FleetSnapshot:
    """What the bus publishes of one instant of the flight.

    Attributes:
        time_s: the supervisor's clock.
        phase: the sequencer's phase (``connect`` … ``done``).
        names: vehicle names, config order.
        positions_enu, velocities_enu: ``(n, 3)`` formation frame, m and m/s (NaN before the
            first LOCAL_POSITION_NED).
        yaw_enu: ``(n,)`` radians.
        modes: flight mode labels as each autopilot reports them.
        armed: ``(n,)`` booleans.
        in_formation: ``(n,)`` booleans, True while the consensus law flies the vehicle in the
            formation phase (not during the takeoff, not once it lands).
        geodetic: ``(n, 3)`` lat °, lon °, alt m AMSL of each latest GLOBAL_POSITION_INT (NaN: none).
        battery_pct: ``(n,)`` remaining battery, % (NaN: unknown).
        formation_error_m: max_i ‖e_i‖ over the vehicles in formation, or None outside it.
        link_loss: see the field.
    """

    time_s: float
    phase: str
    names: list[str]
    positions_enu: np.ndarray
    velocities_enu: np.ndarray
    yaw_enu: np.ndarray
    modes: list[str]
    armed: np.ndarray
    in_formation: np.ndarray
    formation_error_m: float | None
    geodetic: np.ndarray | None = None
    battery_pct: np.ndarray | None = None
    link_loss: dict[str, float | None] | None = None
    """Per vehicle name, the fraction of its frames lost over the link-quality window."""


class SupervisorBus:
    """Publishes snapshots and forwards commands until :meth:`stop` (and cancelled).

    Cancellation alone cannot stop it on Python 3.11: aiomqtt waits for a QoS 1 acknowledgement
    with ``asyncio.wait_for``, which swallows a cancellation that arrives as the acknowledgement
    does (CPython gh-86296, fixed in 3.12); the loop then published on for ever and ``fly`` hung
    after every vehicle had landed. The stop flag ends the loop whatever happened to the cancel.
    """

    def __init__(
        self,
        bridge: MqttBridge,
        snapshot: Callable[[], FleetSnapshot],
        on_command: Callable[[CommandPayload], None],
        rate_hz: float = DEFAULT_PUBLISH_RATE_HZ,
    ) -> None:
        self.bridge = bridge
        self.snapshot = snapshot
        self.on_command = on_command
        self.period_s = 1.0 / rate_hz
        self.published = 0
        self.publish_errors = 0
        self._stopping = False

    def stop(self) -> None:
        """Make :meth:`run` return after the publication in progress, if any."""
        self._stopping = True

    def counters(self) -> dict[str, int | str]:
        """For the run summary: what was published and what was refused."""
        return {
            "broker": str(self.bridge.broker),
            "published_snapshots": self.published,
            "publish_errors": self.publish_errors,
            "rejected_commands": self.bridge.rejected,
            "reader_errors": self.bridge.handler_errors,
        }

    async def run(self) -> None:
        """Publish every ``period_s`` and forward commands as they arrive, until :meth:`stop`."""
        commands = asyncio.create_task(self._forward_commands(), name="mqtt-commands-forward")
        try:
            while not self._stopping:
                await self.publish_once()
                if self._stopping:
                    break
                await asyncio.sleep(self.period_s)
        finally:
            commands.cancel()

    async def publish_once(self) -> None:
        """Publish one snapshot: each vehicle's state, then the status.

        Never raises for a broker or payload problem: the bus must not be able to end a flight
        or lose its logs. Failures are counted and the first one is logged in one line.
        """
        try:
            snap = self.snapshot()
            for i, name in enumerate(snap.names):
                if not np.all(np.isfinite(snap.positions_enu[i])):
                    continue
                await self.bridge.publish_state(
                    VehicleStatePayload(
                        name=name,
                        time_s=snap.time_s,
                        position_enu=snap.positions_enu[i],
                        velocity_enu=np.nan_to_num(snap.velocities_enu[i]),
                        yaw_rad=float(np.nan_to_num(snap.yaw_enu[i])),
                        mode=snap.modes[i],
                        armed=bool(snap.armed[i]),
                        in_formation=bool(snap.in_formation[i]),
                        geodetic=_finite_triple(snap.geodetic, i),
                        battery_pct=_finite(snap.battery_pct, i),
                        link_loss=None if snap.link_loss is None else snap.link_loss.get(name),
                    )
                )
            members = [n for n, flying in zip(snap.names, snap.in_formation) if flying]
            await self.bridge.publish_status(snap.time_s, snap.phase, snap.formation_error_m, members,
                                             link_loss=snap.link_loss)
            self.published += 1
        except (aiomqtt.MqttError, ValueError, TypeError) as error:
            self.publish_errors += 1
            if self.publish_errors == 1:
                log.warning("mqtt broker %s: publishing failed (%s: %s); the flight goes on", self.bridge.broker,
                            type(error).__name__, error)

    async def _forward_commands(self) -> None:
        while True:
            command = await self.bridge.commands.get()
            try:
                self.on_command(command)
            except Exception as error:  # noqa: BLE001 - the next command must still be obeyed
                self.bridge.handler_errors += 1
                log.warning("mqtt command %s not applied (%s: %s)", command, type(error).__name__, error)


def _finite(values: np.ndarray | None, i: int) -> float | None:
    return None if values is None or not np.isfinite(values[i]) else float(values[i])


def _finite_triple(values: np.ndarray | None, i: int) -> tuple[float, float, float] | None:
    if values is None or not np.all(np.isfinite(values[i])):
        return None
    return float(values[i, 0]), float(values[i, 1]), float(values[i, 2])


def fleet_snapshot(now_s: float, state: FleetState, sequencer: Sequencer, names: list[str],
                   formation_error_m: float | None,
                   link_loss: dict[str, float | None] | None = None) -> FleetSnapshot:
    """The snapshot of the flight at ``now_s``, from the supervisor's state cache."""
    from ftf_offboard.supervisor.sequencer import Phase, Role  # noqa: PLC0415 - avoids an import cycle

    return FleetSnapshot(
        time_s=now_s,
        phase=sequencer.phase.value,
        names=names,
        positions_enu=state.positions_enu(),
        velocities_enu=state.velocities_enu(),
        yaw_enu=state.euler_enu()[:, 2],
        modes=[mode.label if mode is not None else "" for mode in state.modes],
        armed=state.armed(),
        in_formation=np.array([track.role is Role.COMMANDED and sequencer.phase is Phase.FORMATION
                               for track in sequencer.tracks]),
        formation_error_m=formation_error_m,
        geodetic=state.global_position,
        battery_pct=state.battery_pct,
        link_loss=link_loss,
    )


def apply_command(command: CommandPayload, sequencer: Sequencer, names: list[str]) -> None:
    """Turn an operator's command into a sequencer request.

    ``land`` without a vehicle lands the formation; ``land`` or ``leave`` naming a vehicle
    takes that one out of the formation and lands it while the others regroup on the leader.
    ``hold`` and ``resume`` stop and restart the leader; ``rtl`` sends every vehicle (or the one
    named) to its own home to land there.
    """
    if command.command in ("hold", "resume"):
        sequencer.request_hold(command.command == "hold")
        return
    if command.command == "rtl":
        sequencer.request_return(None if command.vehicle is None else names.index(command.vehicle))
        return
    if command.vehicle is None:
        sequencer.request_stop(f"mqtt: {command.command}")
        return
    vehicle = names.index(command.vehicle)
    sequencer.request_leave(vehicle, f"mqtt: {command.command} {command.vehicle}")


@contextlib.asynccontextmanager
async def fleet_on_bus(config: FlightConfig, snapshot: Callable[[], FleetSnapshot],
                       on_command: Callable[[CommandPayload], None]) -> AsyncIterator[SupervisorBus | None]:
    """The flight's MQTT bus while the block runs, or None when the config has no ``[mqtt]``."""
    if config.mqtt is None:
        yield None
        return
    async with MqttBridge(config.mqtt.broker, config.mqtt.topics, tuple(config.names)) as bridge:
        bus = SupervisorBus(bridge, snapshot, on_command)
        task = asyncio.create_task(bus.run(), name="mqtt-bus")
        try:
            yield bus
        finally:
            bus.stop()
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            try:
                await asyncio.wait_for(bus.publish_once(), FINAL_PUBLISH_TIMEOUT_S)
            except asyncio.TimeoutError:
                log.warning("mqtt broker %s: the final status was not published within %g s", bridge.broker,
                            FINAL_PUBLISH_TIMEOUT_S)
