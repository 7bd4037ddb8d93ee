"""The compiled datagram scan against the Python reference it replaces on the receive paths:
``split_unsigned`` then ``valid_unsigned_id`` on every frame."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from ftf_offboard.mavlink.codec import frame_checksum, split_unsigned, valid_unsigned_id
from ftf_offboard.mavlink.frame_scan import FrameScanner

_IDS = sorted(mavlink.mavlink_map)
_UNKNOWN_ID = 0xFFFFFE
assert _UNKNOWN_ID not in mavlink.mavlink_map


def _reference(datagram: bytes) -> tuple[list[bytes], list[int]] | None:
    frames = split_unsigned(datagram)
    if not frames:
        return None
    ids = [valid_unsigned_id(frame) for frame in frames]
    return None if None in ids else (frames, ids)  # type: ignore[return-value]


@st.composite
def _frames(draw: st.DrawFn) -> bytes:
    """One frame, mostly valid: a message of the dialect, a payload no longer than its own and
    the right checksum; now and then an unknown id, a payload too long, a signing flag, a bad
    checksum or a MAVLink 1 marker."""
    message_id = draw(st.sampled_from(_IDS))
    full = mavlink.mavlink_map[message_id].unpacker.size
    flaw = draw(st.sampled_from(["none"] * 12 + ["unknown_id", "too_long", "signed", "crc", "v1"]))
    length = draw(st.integers(0, full)) if flaw != "too_long" else min(255, full + draw(st.integers(1, 4)))
    if flaw == "unknown_id":
        message_id = _UNKNOWN_ID
    payload = draw(st.binary(min_size=length, max_size=length))
    header = struct.pack("<BBBBBBBHB", 0xFE if flaw == "v1" else 0xFD, length, 1 if flaw == "signed" else 0,
                         draw(st.integers(0, 255)), draw(st.integers(0, 255)), draw(st.integers(0, 255)),
                         draw(st.integers(0, 255)), message_id & 0xFFFF, message_id >> 16)
    body = header + payload
    crc_extra = mavlink.mavlink_map[message_id].crc_extra if message_id in mavlink.mavlink_map else 0
    checksum = frame_checksum(body, crc_extra) ^ (1 if flaw == "crc" else 0)
    return body + checksum.to_bytes(2, "little")


@settings(max_examples=400, deadline=None)
@given(frames=st.lists(_frames(), min_size=1, max_size=40),
       tail=st.sampled_from([b"", b"", b"", b"\x00", b"\xfd", b"\xfd\x01\x00"]),
       cut=st.integers(0, 3))
def test_scan_gives_what_split_and_check_give(frames: list[bytes], tail: bytes, cut: int) -> None:
    datagram = b"".join(frames) + tail
    if cut:
        datagram = datagram[:-cut]
    assert FrameScanner().scan(datagram) == _reference(datagram)


@settings(max_examples=200, deadline=None)
@given(datagram=st.binary(max_size=300))
def test_scan_refuses_what_the_reference_refuses_on_any_bytes(datagram: bytes) -> None:
    assert FrameScanner().scan(datagram) == _reference(datagram)


def test_scan_cuts_a_datagram_of_pymavlink_frames_longer_than_its_buffer() -> None:
    """Forty HEARTBEATs (more than the 32 frames of the reused buffer) in one datagram; an empty
    datagram is no frame at all."""
    codec = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    frames = [bytes(codec.heartbeat_encode(2, 12, 81, k, 3).pack(codec)) for k in range(40)]
    scanner = FrameScanner()
    assert scanner.scan(b"".join(frames)) == (frames, [mavlink.MAVLINK_MSG_ID_HEARTBEAT] * 40)
    assert scanner.scan(frames[0]) == ([frames[0]], [mavlink.MAVLINK_MSG_ID_HEARTBEAT])
    assert scanner.scan(b"") is None


def test_an_opened_endpoint_has_the_kernel_ready_before_its_first_datagram() -> None:
    """In a fresh process, opening an endpoint compiles (or loads) the scan kernel, so the first
    datagram never waits for numba: a compile there once delayed a vehicle's first samples by
    1.2 s."""
    script = (
        "import asyncio\n"
        "from ftf_offboard.mavlink import frame_scan\n"
        "from ftf_offboard.mavlink.transport import MavlinkEndpoint\n"
        "async def main():\n"
        "    assert not frame_scan._scan.signatures\n"
        "    endpoint = await MavlinkEndpoint.open(source_system=1, source_component=1,\n"
        "                                          on_message=lambda message, address: None,\n"
        "                                          local=('127.0.0.1', 0))\n"
        "    print(len(frame_scan._scan.signatures))\n"
        "    endpoint.close()\n"
        "asyncio.run(main())\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                            cwd=Path(__file__).resolve().parents[2], check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == "1"
