"""MAVLink codec and transport costs: the fast codec against pymavlink, asyncio against uvloop.

Prints two tables. Baselines run in the same process, so the ratios hold on a noisy machine
even when the absolute numbers move: per-message CPU time (``time.process_time``, best of 5)
of the fast codec against pymavlink's ``parse_buffer``/``pack``, and datagrams per second
received by :class:`~ftf_offboard.mavlink.transport.MavlinkEndpoint` over loopback UDP on
asyncio's event loop against uvloop's.

Run: ``python3 benchmarks/mavlink_codec.py``
"""

from __future__ import annotations

import asyncio
import os
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from ftf_offboard.mavlink.codec import decode_unsigned, pack_unsigned  # noqa: E402
from ftf_offboard.mavlink.transport import MavlinkEndpoint, new_codec  # noqa: E402

REPEATS = 20000
DATAGRAMS = 40000
BATCH = 64
"""Datagrams sent before the sender waits for them to be delivered (keeps socket buffers from
overflowing, so the rate is of delivered datagrams, not of dropped ones)."""


def cpu_us_per_call(function: Callable[[], Any], repeats: int = REPEATS) -> float:
    """Best-of-5 CPU microseconds per call."""
    best = float("inf")
    for _ in range(5):
        start = time.process_time()
        for _ in range(repeats):
            function()
        best = min(best, (time.process_time() - start) / repeats * 1e6)
    return best


def codec_table() -> None:
    codec = new_codec(1, 1)
    reference = new_codec(255, 190)
    messages = {
        "HEARTBEAT": codec.heartbeat_encode(2, 12, 81, 196608, 3),
        "ATTITUDE": codec.attitude_encode(1234, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03),
        "LOCAL_POSITION_NED": codec.local_position_ned_encode(1234, 1.0, 2.0, 3.0, 0.1, 0.2, 0.3),
        "SET_ATTITUDE_TARGET": codec.set_attitude_target_encode(1234, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5),
        "PARAM_VALUE": codec.param_value_encode(b"MPC_THR_HOVER", 0.5, 9, 904, 3),
    }

    def parse(frame: bytes) -> Any:
        reference.buf, reference.buf_index, reference.expected_length = bytearray(), 0, 8
        return reference.parse_buffer(frame)

    print(f"{'message':22s} {'decode fast':>12s} {'pymavlink':>10s} {'ratio':>6s} {'pack fast':>10s} {'pymavlink':>10s} {'ratio':>6s}")
    for name, message in messages.items():
        frame = bytes(message.pack(codec))
        fast_decode = cpu_us_per_call(lambda: decode_unsigned(frame))
        slow_decode = cpu_us_per_call(lambda: parse(frame))
        fast_pack = cpu_us_per_call(lambda: pack_unsigned(message, 0, 1, 1))
        slow_pack = cpu_us_per_call(lambda: message.pack(codec))
        print(
            f"{name:22s} {fast_decode:10.2f}us {slow_decode:8.2f}us {slow_decode / fast_decode:5.1f}x "
            f"{fast_pack:8.2f}us {slow_pack:8.2f}us {slow_pack / fast_pack:5.1f}x"
        )


async def receive_rate() -> float:
    """Datagrams/s that one process sends, receives, decodes and delivers on loopback."""
    received = 0

    def count(message: Any, addr: Any) -> None:
        nonlocal received
        received += 1

    server = await MavlinkEndpoint.open(source_system=1, source_component=1, on_message=count, local=("127.0.0.1", 0))
    client = await MavlinkEndpoint.open(
        source_system=255, source_component=190, on_message=count, remote=("127.0.0.1", server.local_address[1])
    )
    frame = client.pack(client.codec.local_position_ned_encode(1, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0))
    start = time.perf_counter()
    sent = 0
    while sent < DATAGRAMS:
        for _ in range(BATCH):
            client.send_frame(frame)
        sent += BATCH
        batch_deadline = time.perf_counter() + 0.05
        while received < sent and time.perf_counter() < batch_deadline:
            await asyncio.sleep(0)
    elapsed = time.perf_counter() - start
    client.close(), server.close()
    return received / elapsed


def loop_table() -> None:
    asyncio_rate = asyncio.run(receive_rate())
    try:
        import uvloop
    except ImportError:
        print(f"\nloopback receive, asyncio: {asyncio_rate:,.0f} datagrams/s (uvloop not installed)")
        return
    with asyncio.Runner(loop_factory=uvloop.new_event_loop) as runner:
        uvloop_rate = runner.run(receive_rate())
    print(f"\n{'event loop':12s} {'datagrams/s (send+decode+deliver, one process)':>48s} {'ratio':>6s}")
    print(f"{'asyncio':12s} {asyncio_rate:48,.0f} {1.0:5.1f}x")
    print(f"{'uvloop':12s} {uvloop_rate:48,.0f} {uvloop_rate / asyncio_rate:5.1f}x")


if __name__ == "__main__":
    codec_table()
    loop_table()
