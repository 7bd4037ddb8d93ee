"""STATUSTEXT: chunked lines joined, and a flood capped per vehicle (counted, said once) — on the
inbox alone, then over real UDP through the links into the telemetry cache."""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path

from e2e_flights import write_config
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.config import load_config
from ftf_offboard.mavlink.px4 import Px4Mode, px4_base_mode
from ftf_offboard.ports import LOOPBACK, free_udp_port_block
from ftf_offboard.supervisor.autopilot import Px4Autopilot
from ftf_offboard.supervisor.clock import VehicleClock
from ftf_offboard.supervisor.links import Links
from ftf_offboard.supervisor.state import FleetState
from ftf_offboard.supervisor.status_texts import BURST_LINES, GAP, LINES_PER_S, MAX_PENDING_LINES, StatusTexts

LONG = "Preflight Fail: " + "x" * 90 + " end"


def _chunks(text: str) -> list[str]:
    chunks = [text[k:k + 50] for k in range(0, len(text), 50)]
    return chunks + [""] if len(chunks[-1]) == 50 else chunks


def test_a_chunked_line_comes_out_whole_once_its_last_chunk_is_in() -> None:
    inbox = StatusTexts()
    pieces = _chunks(LONG)
    assert len(pieces) == 3
    assert inbox.receive(pieces[0], 7, 0, 0.0) == [] and inbox.receive(pieces[1], 7, 1, 0.0) == []
    assert inbox.receive(pieces[2], 7, 2, 0.0) == [LONG]
    assert inbox.receive("Takeoff detected", 0, 0, 0.0) == ["Takeoff detected"]  # id 0: not chunked
    exact = "y" * 100
    assert [line for k, p in enumerate(_chunks(exact)) for line in inbox.receive(p, 8, k, 0.0)] == [exact]


def test_a_lost_chunk_shows_as_a_gap_and_stale_lines_are_let_out() -> None:
    inbox = StatusTexts()
    pieces = _chunks(LONG)
    inbox.receive(pieces[0], 3, 0, 0.0)
    assert inbox.receive(pieces[2], 3, 2, 0.0) == [pieces[0] + GAP + pieces[2]]
    for text_id in range(1, MAX_PENDING_LINES + 1):  # first chunks only, never finished
        assert inbox.receive("z" * 50, text_id, 0, 0.0) == []
    assert inbox.receive("w" * 50, 99, 0, 0.0) == ["z" * 50 + GAP]  # the oldest makes room


def test_a_flood_is_capped_counted_and_said_once() -> None:
    inbox = StatusTexts()
    shown = [line for k in range(5000) for line in inbox.receive(f"spam {k}", 0, 0, 10.0)]
    assert shown == [f"spam {k}" for k in range(BURST_LINES)]
    assert inbox.suppressed == 5000 - BURST_LINES
    note = inbox.take_announcement()
    assert note is not None and "STATUSTEXT flood" in note and inbox.take_announcement() is None
    # the bucket refills at LINES_PER_S: one second later that many lines get through again
    later = [line for k in range(100) for line in inbox.receive(f"later {k}", 0, 0, 11.0)]
    assert len(later) == int(LINES_PER_S)
    assert inbox.take_announcement() is None


def test_a_quiet_vehicle_is_never_limited() -> None:
    inbox = StatusTexts()
    shown = [line for k in range(600) for line in inbox.receive(f"line {k}", 0, 0, k / LINES_PER_S)]
    assert len(shown) == 600 and inbox.suppressed == 0 and inbox.take_announcement() is None


def test_a_statustext_flood_over_udp_leaves_a_bounded_event_list(tmp_path: Path) -> None:
    base = free_udp_port_block(3)
    config = load_config(write_config(tmp_path, base, duration_s=30.0))
    flood = 3000

    async def scenario() -> tuple[FleetState, Links]:
        state = FleetState([Px4Autopilot() for _ in range(3)], VehicleClock(3), None, [None] * 3)
        links = await Links.open(config.vehicles, state)
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sender.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        target = (LOOPBACK, base)
        try:
            offboard = px4_base_mode(Px4Mode.OFFBOARD, True)
            sender.sendto(mavlink.MAVLink_heartbeat_message(2, 12, offboard, Px4Mode.OFFBOARD.custom_mode, 4, 3)
                          .pack(codec), target)
            for k, piece in enumerate(_chunks(LONG)):
                sender.sendto(mavlink.MAVLink_statustext_message(3, piece.encode(), 5, k).pack(codec), target)
            for k in range(flood):
                sender.sendto(mavlink.MAVLink_statustext_message(6, f"spam {k}".encode(), 0, 0).pack(codec), target)
                if k % 50 == 0:
                    await asyncio.sleep(0.001)  # let the endpoint read: the socket buffer is finite
            for _ in range(100):
                await asyncio.sleep(0.02)
                if state.messages[0] >= flood + 4:
                    break
            return state, links
        finally:
            sender.close()
            links.close()

    state, _ = asyncio.run(scenario())
    spam_received = int(state.messages[0]) - 4  # loopback may still drop a few under load
    assert spam_received > flood // 2
    texts = state.events[0].texts
    assert texts[0] == LONG
    assert len(texts) <= BURST_LINES + 10  # + whatever the bucket refilled while the flood arrived
    assert state.status_texts[0].suppressed == spam_received + 1 - len(texts)
    assert sum("STATUSTEXT flood" in note for note in state.events[0].notes) == 1
