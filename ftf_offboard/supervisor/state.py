"""The vehicles as the supervisor last heard them: a cache fed by the links, read by the tick.

Hot fields (position, velocity, attitude, their times) live in ``(n, 3)`` / ``(n,)`` numpy
arrays, raw as MAVLink carries them (local NED, FRD Euler angles), and are converted for the
whole fleet at once when the tick reads them: :meth:`FleetState.positions_enu` and friends go
through :mod:`ftf_offboard.frames` and add each vehicle's origin offset, which brings every
vehicle's own local frame (PX4's EKF origin, where it booted) into the one formation frame.

The origin offset of vehicle i is configured, or measured while it is on the ground:
origin_i = enu_from_geodetic(GLOBAL_POSITION_INT_i, formation origin) − LOCAL_POSITION_NED_i
(in ENU). Without a configured formation origin, the first global position heard becomes it.

Implausible telemetry never reaches the cache (:meth:`FleetState.handle`): a LOCAL_POSITION_NED
or ATTITUDE with a non-finite or out-of-range field, a time that goes backwards or jumps
forward by more than :data:`MAX_TIME_JUMP_S`, or a position that moved faster than
:data:`MAX_PLAUSIBLE_SPEED_MPS` since the last accepted sample is dropped and counted in
:meth:`FleetState.rejected_counts`. A dropped sample does not refresh the vehicle's link age, so a
vehicle that keeps sending such samples goes stale and leaves the formation (``lost``).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ftf_offboard import frames
from ftf_offboard.frames import GeodeticOrigin
from ftf_offboard.mavlink.codec import padded_payload
from ftf_offboard.supervisor import telemetry_fold as fold
from ftf_offboard.supervisor.autopilot import Autopilot, VehicleMode
from ftf_offboard.supervisor.clock import Clock
from ftf_offboard.supervisor.status_texts import StatusTexts

MSG_HEARTBEAT = 0
MSG_SYS_STATUS = 1
MSG_PARAM_VALUE = 22
MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_COMMAND_ACK = 77
MSG_EXTENDED_SYS_STATE = 245
MSG_STATUSTEXT = 253

MSG_ATTITUDE_QUATERNION = 31
MSG_GPS_RAW_INT = 24
MSG_VFR_HUD = 74
MSG_ATTITUDE_TARGET = 83
MSG_POSITION_TARGET_LOCAL_NED = 85
MSG_ALTITUDE = 141
MSG_SYSTEM_TIME = 2
MSG_BATTERY_STATUS = 147
MSG_HOME_POSITION = 242

MAV_LANDED_STATE_ON_GROUND = 1

_RAW_UNPACKERS: dict[int, struct.Struct] = {
    MSG_ATTITUDE: struct.Struct("<Iffffff"),
    MSG_LOCAL_POSITION_NED: struct.Struct("<Iffffff"),
    MSG_HEARTBEAT: struct.Struct("<IBBBBB"),
    MSG_GLOBAL_POSITION_INT: struct.Struct("<IiiiihhhH"),
    MSG_EXTENDED_SYS_STATE: struct.Struct("<BB"),
    MSG_SYS_STATUS: struct.Struct("<IIIHHhHHHHHHb"),
}
"""Payload layouts (pymavlink's wire order) of the messages :meth:`FleetState.handle_frame` reads."""
RAW_MESSAGE_IDS = frozenset(_RAW_UNPACKERS) | {
    MSG_ATTITUDE_QUATERNION, MSG_GPS_RAW_INT, MSG_VFR_HUD, MSG_ATTITUDE_TARGET, MSG_POSITION_TARGET_LOCAL_NED,
    MSG_ALTITUDE, MSG_SYS_STATUS, MSG_SYSTEM_TIME, MSG_BATTERY_STATUS, MSG_HOME_POSITION,
}
"""The streamed telemetry the links hand over as bytes: the six read above and PX4's other
periodic streams, which are only counted (every other message is decoded into an object)."""

_MS_PER_S = 1000.0
_DEGE7_PER_DEG = 1e7
_MM_PER_M = 1000.0

MAX_TIME_JUMP_S = 60.0
"""Longest forward step of a vehicle's ``time_boot_ms`` between two accepted samples, s. A
vehicle silent for longer than the telemetry timeout has left the formation anyway; a bigger
step is a corrupt or forged frame (4e9 ms once moved the vehicle clock by 46 days)."""
MAX_PLAUSIBLE_SPEED_MPS = 100.0
"""No multicopter moves faster: a velocity above it, or a position step implying it, is
rejected, m/s."""
POSITION_JUMP_SLACK_M = 10.0
"""Position step always allowed between two samples on top of the speed bound (EKF resets of a
few metres), m."""
MAX_POSITION_M = 1.0e6
"""Bound on any local position coordinate, m (1000 km from the vehicle's origin)."""
MAX_ANGLE_RAD = 2.0 * math.pi
"""Bound on ATTITUDE's Euler angles (PX4 reports them in [−π, π]), rad."""
MAX_RATE_RADPS = 100.0
"""Bound on ATTITUDE's body rates, rad/s (flips peak near 20 rad/s)."""
_A, _W, _P, _V = MAX_ANGLE_RAD, MAX_RATE_RADPS, MAX_POSITION_M, MAX_PLAUSIBLE_SPEED_MPS
REJECTION_REASONS = ("non_finite", "out_of_range", "time_backwards", "time_jump", "position_jump")
"""Why a telemetry sample was dropped (counted per vehicle: :meth:`FleetState.rejected_counts`)."""
_REASON_INDEX = {reason: index for index, reason in enumerate(REJECTION_REASONS)}
_FOLD_LIMITS = np.array([MAX_ANGLE_RAD, MAX_RATE_RADPS, MAX_POSITION_M, MAX_PLAUSIBLE_SPEED_MPS,
                         POSITION_JUMP_SLACK_M, MAX_TIME_JUMP_S])
""":func:`~ftf_offboard.supervisor.telemetry_fold.fold_datagram`'s ``limits``, in its order."""


def _all_finite_within(values: tuple[float, ...], bound: float) -> str | None:
    """None when every value is finite and within ±``bound``, else the rejection reason."""
    for value in values:
        if not math.isfinite(value):
            return "non_finite"
    for value in values:
        if abs(value) > bound:
            return "out_of_range"
    return None


@dataclass
class VehicleEvents:
    """What one vehicle said that the sequencer consumes: command results and status texts."""

    acks: dict[int, int] = field(default_factory=dict)
    """Latest COMMAND_ACK result by MAV_CMD id."""
    texts: list[str] = field(default_factory=list)
    """STATUSTEXT lines not yet shown (reassembled and rate-limited: :attr:`FleetState.status_texts`)."""
    parameters: dict[str, tuple[float, int]] = field(default_factory=dict)
    """Latest PARAM_VALUE by parameter name: (value, MAV_PARAM_TYPE)."""
    notes: list[str] = field(default_factory=list)
    """What the supervisor noticed about the vehicle's telemetry (the first rejected sample of
    each kind), not yet shown."""


class FleetState:
    """Latest telemetry of ``n`` vehicles, by formation index.

    Args:
        autopilots: one adapter per vehicle (decodes its HEARTBEATs).
        clock: the control clock; told of every complete (position + attitude) sample.
        origin: formation geodetic origin, or None to take the first global position heard.
        configured_origins: per vehicle, its local origin in the formation frame (ENU m), or
            None to measure it.
    """

    def __init__(self, autopilots: Sequence[Autopilot], clock: Clock, origin: GeodeticOrigin | None,
                 configured_origins: Sequence[tuple[float, float, float] | None]) -> None:
        n = len(autopilots)
        self.count = n
        self.autopilots = list(autopilots)
        self.clock = clock
        self.origin = origin
        self._floats = np.zeros((n, fold.FLOAT_COLUMNS))
        """The latest samples, one row per vehicle (:mod:`~ftf_offboard.supervisor.telemetry_fold`'s
        layout); the attributes below are views of it."""
        self._ints = np.zeros((n, fold.INT_COLUMNS), dtype=np.int64)
        self.position_ned = self._floats[:, fold.POSITION : fold.POSITION + 3]
        self.velocity_ned = self._floats[:, fold.VELOCITY : fold.VELOCITY + 3]
        self.euler_ned = self._floats[:, fold.EULER : fold.EULER + 3]
        self.rates_frd = self._floats[:, fold.RATES : fold.RATES + 3]
        self._last_position = self._floats[:, fold.LAST_POSITION : fold.LAST_POSITION + 3]
        """The last accepted position of each vehicle, NED m (the jump check's reference)."""
        self.position_time_s = self._floats[:, fold.POSITION_TIME]
        """Vehicle time of each latest LOCAL_POSITION_NED, s (−inf before the first)."""
        self.attitude_time_s = self._floats[:, fold.ATTITUDE_TIME]
        self.position_time_s[:] = -math.inf
        self.attitude_time_s[:] = -math.inf
        self.sample_clock_s = np.full(n, -np.inf)
        """Clock time of each vehicle's latest complete sample (for link age)."""
        self.modes: list[VehicleMode | None] = [None] * n
        self.heartbeats = np.zeros(n, dtype=np.int64)
        self.landed_state = self._ints[:, fold.LANDED_STATE]
        self.battery_pct = self._floats[:, fold.BATTERY_PCT]
        self.battery_pct[:] = np.nan
        """Remaining battery of the latest SYS_STATUS, % (NaN: unknown, or the vehicle says −1)."""
        self.global_position = self._floats[:, fold.GLOBAL_POSITION : fold.GLOBAL_POSITION + 3]
        self.global_position[:] = np.nan
        """lat (deg), lon (deg), alt AMSL (m) of the latest GLOBAL_POSITION_INT."""
        self.origin_enu = np.zeros((n, 3))
        self.origin_known = np.zeros(n, dtype=bool)
        for i, configured in enumerate(configured_origins):
            if configured is not None:
                self.origin_enu[i] = configured
                self.origin_known[i] = True
        self.origin_frozen = np.zeros(n, dtype=bool)
        self.origin_frozen[:] = self.origin_known
        self.events = [VehicleEvents() for _ in range(n)]
        self.messages = self._ints[:, fold.MESSAGES]
        self._rejections = self._ints[:, fold.REJECTIONS : fold.REJECTIONS + len(REJECTION_REASONS)]
        """Per vehicle, telemetry samples dropped as implausible, by reason (REJECTION_REASONS order)."""
        self.status_texts = [StatusTexts() for _ in range(n)]
        """Per vehicle, its STATUSTEXT chunks being joined and its rate limit (on the monotonic clock)."""
        self._firsts = np.zeros(fold.MAX_FIRSTS, dtype=np.int64)
        fold.load_kernel()

    def handle(self, vehicle: int, message: object, component: int) -> None:
        """Fold one message from ``vehicle`` (component ``component``) into the cache."""
        self.messages[vehicle] += 1
        m: Any = message
        message_id = m.get_msgId()
        if message_id == MSG_ATTITUDE:
            if self._attitude(vehicle, m.time_boot_ms, m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed):
                self._sampled(vehicle)
        elif message_id == MSG_LOCAL_POSITION_NED:
            if self._local_position(vehicle, m.time_boot_ms, m.x, m.y, m.z, m.vx, m.vy, m.vz):
                self._sampled(vehicle)
        elif message_id == MSG_HEARTBEAT:
            self._heartbeat(vehicle, component, m.base_mode, m.custom_mode)
        elif message_id == MSG_GLOBAL_POSITION_INT:
            self._global_position(vehicle, m.lat, m.lon, m.alt)
        elif message_id == MSG_EXTENDED_SYS_STATE:
            self.landed_state[vehicle] = m.landed_state
        elif message_id == MSG_SYS_STATUS:
            self._battery(vehicle, m.battery_remaining)
        elif message_id == MSG_COMMAND_ACK:
            self.events[vehicle].acks[m.command] = m.result
        elif message_id == MSG_STATUSTEXT:
            self._status_text(vehicle, str(m.text), getattr(m, "id", 0), getattr(m, "chunk_seq", 0))
        elif message_id == MSG_PARAM_VALUE:
            name = str(m.param_id).rstrip("\x00")
            self.events[vehicle].parameters[name] = (float(m.param_value), int(m.param_type))

    def _status_text(self, vehicle: int, text: str, text_id: int, chunk_seq: int) -> None:
        inbox, events = self.status_texts[vehicle], self.events[vehicle]
        events.texts.extend(inbox.receive(text, text_id, chunk_seq, time.monotonic()))
        note = inbox.take_announcement()
        if note is not None:
            events.notes.append(note)

    def _battery(self, vehicle: int, remaining: int) -> None:
        """SYS_STATUS.battery_remaining, percent (−1: not known)."""
        self.battery_pct[vehicle] = float(remaining) if 0 <= remaining <= 100 else np.nan

    def handle_frame(self, vehicle: int, frame: bytes, message_id: int, component: int) -> None:
        """:meth:`handle` for a checked unsigned frame of one of :data:`RAW_MESSAGE_IDS`, read
        straight from its bytes (no message object): the same cache updates, the same rejections."""
        self.handle_frames(vehicle, [frame], [message_id], component)

    def handle_frames(self, vehicle: int, frames: list[bytes], message_ids: list[int], component: int) -> None:
        """:meth:`handle_frame` for one datagram's frames from ``vehicle`` in order; the clock
        hears of the vehicle's newest complete sample once, after the last frame (they arrived
        together). The compiled fold takes them (:meth:`_fold`), except a datagram with a
        HEARTBEAT (its mode is decoded here) or with a global position while the origin may
        still be measured, which this Python fold takes."""
        if MSG_HEARTBEAT not in message_ids and (self.origin_frozen[vehicle] or MSG_GLOBAL_POSITION_INT not in message_ids):
            self._fold(vehicle, frames[0] if len(frames) == 1 else b"".join(frames))
            return
        self.messages[vehicle] += len(frames)
        sampled = False
        for frame, message_id in zip(frames, message_ids):
            unpacker = _RAW_UNPACKERS.get(message_id)
            if unpacker is None:
                continue
            values = unpacker.unpack_from(padded_payload(frame, unpacker.size))
            if message_id == MSG_ATTITUDE:
                sampled = self._attitude(vehicle, *values) or sampled
            elif message_id == MSG_LOCAL_POSITION_NED:
                sampled = self._local_position(vehicle, *values) or sampled
            elif message_id == MSG_HEARTBEAT:
                custom_mode, _, _, base_mode, _, _ = values
                self._heartbeat(vehicle, component, base_mode, custom_mode)
            elif message_id == MSG_GLOBAL_POSITION_INT:
                self._global_position(vehicle, values[1], values[2], values[3])
            elif message_id == MSG_EXTENDED_SYS_STATE:
                self.landed_state[vehicle] = values[1]
            elif message_id == MSG_SYS_STATUS:
                self._battery(vehicle, values[12])
        if sampled:
            self._sampled(vehicle)

    def _fold(self, vehicle: int, datagram: bytes) -> None:
        """The compiled fold of one vehicle's frames (:mod:`~ftf_offboard.supervisor.telemetry_fold`):
        the same updates and rejections as the frame-by-frame fold below, without the origin
        measurement (the caller sends a global position there while the origin may still move)."""
        answer = fold.fold_datagram(np.frombuffer(datagram, np.uint8), vehicle, self._floats, self._ints,
                                    self._firsts, _FOLD_LIMITS)
        if answer >> fold.FIRSTS_SHIFT:
            for code in self._firsts[: answer >> fold.FIRSTS_SHIFT].tolist():
                self._note_rejection(vehicle, REJECTION_REASONS[code % 8], fold.REJECTED_KINDS[code // 8])
        if answer & fold.SAMPLED:
            self._sampled(vehicle)

    def _attitude(self, vehicle: int, time_boot_ms: int, roll: float, pitch: float, yaw: float, p: float, q: float,
                  r: float) -> bool:
        """Cache an ATTITUDE sample, or count why it is refused; True when cached."""
        time_s = time_boot_ms / _MS_PER_S
        previous_s = self.attitude_time_s[vehicle]
        # One chain of comparisons is the fast path (NaN fails every one of them); the
        # reason is worked out only for a sample that is refused.
        if not (-_A <= roll <= _A and -_A <= pitch <= _A and -_A <= yaw <= _A
                and -_W <= p <= _W and -_W <= q <= _W and -_W <= r <= _W
                and previous_s <= time_s <= previous_s + MAX_TIME_JUMP_S):
            reason = (_all_finite_within((roll, pitch, yaw), MAX_ANGLE_RAD)
                      or _all_finite_within((p, q, r), MAX_RATE_RADPS)
                      or self._time_problem(previous_s, time_s))
            if reason is not None:  # None: the first sample (no previous time)
                self._reject(vehicle, reason, "ATTITUDE")
                return False
        self.euler_ned[vehicle] = (roll, pitch, yaw)
        self.rates_frd[vehicle] = (p, q, r)
        self.attitude_time_s[vehicle] = time_s
        return True

    def _local_position(self, vehicle: int, time_boot_ms: int, x: float, y: float, z: float, vx: float, vy: float,
                        vz: float) -> bool:
        """Cache a LOCAL_POSITION_NED sample, or count why it is refused; True when cached."""
        time_s = time_boot_ms / _MS_PER_S
        previous_s = self.position_time_s[vehicle]
        reason = None
        if not (-_P <= x <= _P and -_P <= y <= _P and -_P <= z <= _P
                and -_V <= vx <= _V and -_V <= vy <= _V and -_V <= vz <= _V
                and previous_s <= time_s <= previous_s + MAX_TIME_JUMP_S):
            reason = (_all_finite_within((x, y, z), MAX_POSITION_M)
                      or _all_finite_within((vx, vy, vz), MAX_PLAUSIBLE_SPEED_MPS)
                      or self._time_problem(previous_s, time_s))  # None: the first sample
        elif previous_s > -math.inf:
            last_x, last_y, last_z = self._last_position[vehicle]
            step = math.sqrt((x - last_x) ** 2 + (y - last_y) ** 2 + (z - last_z) ** 2)
            if step > POSITION_JUMP_SLACK_M + MAX_PLAUSIBLE_SPEED_MPS * (time_s - previous_s):
                reason = "position_jump"
        if reason is not None:
            self._reject(vehicle, reason, "LOCAL_POSITION_NED")
            return False
        self._last_position[vehicle] = (x, y, z)
        self.position_ned[vehicle] = (x, y, z)
        self.velocity_ned[vehicle] = (vx, vy, vz)
        self.position_time_s[vehicle] = time_s
        return True

    def _heartbeat(self, vehicle: int, component: int, base_mode: int, custom_mode: int) -> None:
        if component == 1:
            self.modes[vehicle] = self.autopilots[vehicle].decode(base_mode, custom_mode)
            self.heartbeats[vehicle] += 1

    def _global_position(self, vehicle: int, lat_e7: int, lon_e7: int, alt_mm: int) -> None:
        if abs(lat_e7) > 90 * _DEGE7_PER_DEG or abs(lon_e7) > 180 * _DEGE7_PER_DEG:
            self._reject(vehicle, "out_of_range", "GLOBAL_POSITION_INT")
            return
        self.global_position[vehicle] = (lat_e7 / _DEGE7_PER_DEG, lon_e7 / _DEGE7_PER_DEG, alt_mm / _MM_PER_M)
        self._measure_origin(vehicle)

    @staticmethod
    def _time_problem(previous_s: float, time_s: float) -> str | None:
        """Why a sample stamped ``time_s`` cannot follow one at ``previous_s`` (None: it can)."""
        if previous_s == -math.inf:
            return None
        if time_s < previous_s:
            return "time_backwards"
        if time_s - previous_s > MAX_TIME_JUMP_S:
            return "time_jump"
        return None

    def _reject(self, vehicle: int, reason: str, what: str) -> None:
        """Count a dropped sample; note the first of each kind for the flight's events."""
        counts = self._rejections[vehicle]
        index = _REASON_INDEX[reason]
        counts[index] += 1
        if counts[index] == 1 and reason != "time_backwards":
            self._note_rejection(vehicle, reason, what)

    def _note_rejection(self, vehicle: int, reason: str, what: str) -> None:
        """The event for a vehicle's first sample dropped for ``reason``."""
        self.events[vehicle].notes.append(f"{what} rejected ({reason.replace('_', ' ')}); "
                                          "such samples are dropped and counted in run.json")

    def rejected_counts(self) -> list[dict[str, int]]:
        """Per vehicle, the non-zero rejection counts by reason (for run.json)."""
        return [self.rejected_of(vehicle) for vehicle in range(self.count)]

    def rejected_of(self, vehicle: int) -> dict[str, int]:
        """The vehicle's non-zero rejection counts by reason."""
        return {reason: count for reason, count in zip(REJECTION_REASONS, self._rejections[vehicle].tolist()) if count}

    def _sampled(self, vehicle: int) -> None:
        """Tell the clock when both position and attitude have reached a new time."""
        row = self._floats[vehicle]
        position_time, attitude_time = float(row[fold.POSITION_TIME]), float(row[fold.ATTITUDE_TIME])
        sample_time = position_time if position_time < attitude_time else attitude_time
        if sample_time > -math.inf:
            self.sample_clock_s[vehicle] = self.clock.observe(vehicle, sample_time)

    def _measure_origin(self, vehicle: int) -> None:
        """Measure the vehicle's local-origin offset while it is still allowed to change."""
        if self.origin_frozen[vehicle] or self.position_time_s[vehicle] == -math.inf:
            return
        lat, lon, alt = self.global_position[vehicle]
        if self.origin is None:
            self.origin = GeodeticOrigin(float(lat), float(lon), float(alt))
        here = frames.enu_from_geodetic(lat, lon, alt, self.origin)
        self.origin_enu[vehicle] = here - frames.ned_to_enu(self.position_ned[vehicle])
        self.origin_known[vehicle] = True

    def shift_clock(self, shifts_s: dict[int, float]) -> list[int]:
        """Map vehicles' samples later on the clock (:meth:`VehicleClock.shift`), their link ages
        with them; the vehicles moved."""
        moved = self.clock.shift(shifts_s)
        for vehicle, time_s in moved.items():
            self.sample_clock_s[vehicle] = time_s
        return sorted(moved)

    def freeze_origins(self) -> None:
        """Stop measuring origins (called once the vehicles are about to take off)."""
        self.origin_frozen[:] = True

    def has_position(self) -> np.ndarray:
        """``(n,)`` True where a heartbeat, a complete sample and the origin are known."""
        return (self.heartbeats > 0) & np.isfinite(self.sample_clock_s) & self.origin_known

    def link_age_s(self, now_s: float) -> np.ndarray:
        """``(n,)`` clock seconds since each vehicle's latest complete sample (inf before one)."""
        return now_s - self.sample_clock_s

    def positions_enu(self) -> np.ndarray:
        """``(n, 3)`` positions in the formation frame, ENU metres."""
        return frames.ned_to_enu(self.position_ned) + self.origin_enu

    def predicted_positions_enu(self, now_s: float, horizon_s: float) -> np.ndarray:
        """``(n, 3)`` positions carried forward to ``now_s`` at each vehicle's last velocity.

        A sample older than the tick (a late or lost datagram) would otherwise freeze a
        neighbour in place for the law while the formation moves on, and drag the others
        towards where it was. The prediction is capped at ``horizon_s`` (the telemetry
        timeout, after which the vehicle leaves the formation anyway).
        """
        age = np.clip(np.nan_to_num(now_s - self.sample_clock_s, posinf=0.0), 0.0, horizon_s)
        return self.positions_enu() + self.velocities_enu() * age[:, None]

    def velocities_enu(self) -> np.ndarray:
        """``(n, 3)`` velocities, ENU m/s."""
        return frames.ned_to_enu(self.velocity_ned)

    def euler_enu(self) -> np.ndarray:
        """``(n, 3)`` attitudes as ENU/FLU Z-Y-X Euler angles, radians."""
        return frames.euler_ned_to_enu(self.euler_ned)

    def rates_flu(self) -> np.ndarray:
        """``(n, 3)`` body angular rates about FLU axes, rad/s (ATTITUDE's FRD rates converted)."""
        return frames.frd_to_flu(self.rates_frd)

    def armed(self) -> np.ndarray:
        """``(n,)`` armed flag of each vehicle's latest heartbeat (False before one)."""
        return np.array([m is not None and m.armed for m in self.modes], dtype=bool)
