"""The compiled telemetry fold (``FleetState.handle_frames`` → ``telemetry_fold.fold_datagram``)
against the Python fold of message objects (``FleetState.handle``, the reference): the same
datagrams, drawn by hypothesis with non-finite and out-of-range values, times that go back or
jump, and int32 extremes, leave the same state, the same rejections, the same events and the
same clock
readings (one per datagram for the compiled fold: its frames arrived together)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.mavlink.codec import decode_valid_unsigned
from ftf_offboard.supervisor.autopilot import Px4Autopilot
from ftf_offboard.supervisor.clock import Clock, VehicleClock, WallClock
from ftf_offboard.supervisor.state import FleetState

VEHICLES = 2
_CODEC = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

plausible = st.floats(-3.0, 3.0, width=32)
float32s = st.one_of(plausible, st.floats(-500.0, 500.0, width=32), st.floats(width=32),
                     st.sampled_from([1e7, -1e9, 150.0, 7.0]))
"""Positions and angles: plausible, far (a jump from the last), anything (NaN, inf), out of range."""
rates = st.one_of(plausible, plausible, plausible, float32s)
"""Velocities and body rates: mostly plausible, so that positions get past them to the jump check."""
int32s = st.one_of(st.integers(-2**31, 2**31 - 1), st.integers(-900_000_000, 900_000_000),
                   st.sampled_from([-2**31, 900_000_000, 900_000_001, -1_800_000_001]))
time_steps_ms = st.one_of(st.integers(0, 100), st.integers(-50, -1), st.sampled_from([59_999, 60_000, 61_000, 4_000_000_000]))


@st.composite
def datagrams(draw: st.DrawFn) -> list[tuple[int, list[bytes]]]:
    """Datagrams of 1–5 frames, each from one of two vehicles, times stepping forward mostly."""
    times_ms = [1000] * VEHICLES
    result = []
    for _ in range(draw(st.integers(1, 12))):
        vehicle = draw(st.integers(0, VEHICLES - 1))
        frames = []
        for _ in range(draw(st.integers(1, 5))):
            times_ms[vehicle] = (times_ms[vehicle] + draw(time_steps_ms)) % 2**32
            kind = draw(st.sampled_from(["attitude", "position", "global", "landed", "battery", "quaternion"]))
            t = times_ms[vehicle]
            if kind == "attitude":
                message = _CODEC.attitude_encode(t, *(draw(float32s) for _ in range(3)), *(draw(rates) for _ in range(3)))
            elif kind == "position":
                message = _CODEC.local_position_ned_encode(t, *(draw(float32s) for _ in range(3)),
                                                           *(draw(rates) for _ in range(3)))
            elif kind == "global":
                message = _CODEC.global_position_int_encode(t, draw(int32s), draw(int32s), draw(int32s), 0, 0, 0, 0, 0)
            elif kind == "landed":
                message = _CODEC.extended_sys_state_encode(0, draw(st.integers(0, 255)))
            elif kind == "battery":
                message = _CODEC.sys_status_encode(1, 1, 1, 200, 12000, -1, draw(st.integers(-128, 127)), 0, 0, 0, 0,
                                                   0, 0, 0, 0, 0)
            else:
                message = _CODEC.attitude_quaternion_encode(t, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 4)
            frames.append(bytes(message.pack(_CODEC)))
        result.append((vehicle, frames))
    return result


def _state(clock: Clock | None = None) -> FleetState:
    state = FleetState([Px4Autopilot() for _ in range(VEHICLES)], clock or WallClock(), None,
                       [(0.0, 0.0, 0.0)] * VEHICLES)
    state.freeze_origins()
    return state


def _observed(state: FleetState) -> dict[str, object]:
    return {"floats": state._floats.copy(), "ints": state._ints.copy(), "rejected": state.rejected_counts(),
            "notes": [events.notes for events in state.events], "sampled": np.isfinite(state.sample_clock_s).tolist()}


@settings(max_examples=300, deadline=None)
@given(datagrams())
def test_the_compiled_fold_matches_the_python_fold(drawn: list[tuple[int, list[bytes]]]) -> None:
    reference, compiled = _state(), _state()
    for vehicle, frames in drawn:
        ids = [frame[7] | frame[8] << 8 | frame[9] << 16 for frame in frames]
        for frame, message_id in zip(frames, ids):
            reference.handle(vehicle, decode_valid_unsigned(frame, message_id), 1)
        compiled.handle_frames(vehicle, frames, ids, 1)
    expected, got = _observed(reference), _observed(compiled)
    np.testing.assert_array_equal(got.pop("floats"), expected.pop("floats"))
    np.testing.assert_array_equal(got.pop("ints"), expected.pop("ints"))
    assert got == expected


def test_hand_made_datagram_is_folded_and_its_bad_samples_are_named() -> None:
    """One datagram: a good position and attitude, a position 500 m away 20 ms later (a jump),
    NaN in an attitude, a latitude of int32's minimum (abs overflows int32), a battery at −1."""
    clock = VehicleClock(VEHICLES)
    state = _state(clock)
    frames = [bytes(m.pack(_CODEC)) for m in (
        _CODEC.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0.5, 0.0, 0.0),
        _CODEC.attitude_encode(1000, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0),
        _CODEC.local_position_ned_encode(1020, 501.0, 2.0, -3.0, 0.5, 0.0, 0.0),
        _CODEC.attitude_encode(1020, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0),
        _CODEC.global_position_int_encode(1020, -2**31, 85455940, 488000, 0, 0, 0, 0, 0),
        _CODEC.sys_status_encode(1, 1, 1, 200, 12000, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0, 0),
    )]
    state.handle_frames(1, frames, [frame[7] for frame in frames], 1)
    assert state.position_ned[1].tolist() == [1.0, 2.0, -3.0]
    assert np.allclose(state.euler_ned[1], [0.1, -0.2, 0.3])
    assert state.sample_clock_s[1] == 0.0 and clock.latest(1) == 0.0, "its first sample is the clock's now"
    assert state.messages.tolist() == [0, 6]
    assert math.isnan(state.battery_pct[1]) and np.isnan(state.global_position[1]).all()
    assert state.rejected_counts()[1] == {"position_jump": 1, "non_finite": 1, "out_of_range": 1}
    assert state.events[1].notes == [
        "LOCAL_POSITION_NED rejected (position jump); such samples are dropped and counted in run.json",
        "ATTITUDE rejected (non finite); such samples are dropped and counted in run.json",
        "GLOBAL_POSITION_INT rejected (out of range); such samples are dropped and counted in run.json"]
