"""A serial MAVLink link (``serial:///dev/ttyACM0:921600``): pymavlink's serial connection read
in a thread, delivering into the event loop like the UDP endpoint does.

A USB cable to a flight controller or a telemetry radio carries one byte stream, so frames are
parsed with pymavlink's robust stream parser (garbage becomes BAD_DATA and is counted, never
raised). Reading blocks, so it runs in a daemon thread that hands each valid message to the
event loop with ``call_soon_threadsafe``; writes happen on the event loop thread.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink import mavutil

from ftf_offboard.errors import UsageError
from ftf_offboard.mavlink.codec import message_from_wire_values
from ftf_offboard.mavlink.connection import ConnectionSpec
from ftf_offboard.mavlink.transport import LinkCounters

READ_TIMEOUT_S = 0.1
"""A blocking read returns at least this often so the thread notices :meth:`close`, s."""


class SerialEndpoint:
    """The members of :class:`~ftf_offboard.mavlink.transport.MavlinkEndpoint` that
    :class:`~ftf_offboard.supervisor.links.Links` uses (``codec``, ``pack``, ``send_frame``,
    ``counters``, ``close``), over a serial device."""

    def __init__(self, spec: ConnectionSpec, source_system: int, source_component: int,
                 on_message: Callable[[Any, tuple[str, int]], None]) -> None:
        try:
            self._connection = mavutil.mavlink_connection(
                spec.device, baud=spec.baud, source_system=source_system,
                source_component=source_component, robust_parsing=True, autoreconnect=False)
        except Exception as error:  # noqa: BLE001 - pyserial raises several kinds; all mean "cannot open"
            raise UsageError(f"cannot open serial device {spec.device}: {error}") from None
        self.codec = self._connection.mav
        self.counters = LinkCounters()
        self.address = (spec.device, 0)
        self._on_message = on_message
        self._loop = asyncio.get_running_loop()
        self._stop = threading.Event()
        self._write_lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, name=f"mavlink {spec.device}", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                message = self._connection.recv_match(blocking=True, timeout=READ_TIMEOUT_S)
            except Exception:  # noqa: BLE001 - a device unplugged or a decoder error: count, go on
                self.counters.malformed += 1
                if self._stop.wait(READ_TIMEOUT_S):
                    return
                continue
            if message is None:
                continue
            if message.get_type() == "BAD_DATA":
                self.counters.malformed += 1
                continue
            self.counters.messages_received += 1
            try:
                self._loop.call_soon_threadsafe(self._on_message, message, self.address)
            except RuntimeError:
                return

    def pack(self, message: Any) -> bytes:
        """Encode ``message`` as a frame from our ids, advancing the sequence."""
        frame = bytes(message.pack(self.codec))
        self.codec.seq = (self.codec.seq + 1) % 256
        return frame

    def pack_wire_values(self, message_id: int, wire_values: Sequence[Any]) -> bytes:
        """:meth:`pack` of the message whose payload values (wire order) are ``wire_values``."""
        return self.pack(message_from_wire_values(message_id, wire_values))

    def send_frame(self, frame: bytes, addr: object = None) -> None:
        """Write one frame to the device (the address is the device itself)."""
        try:
            with self._write_lock:
                self._connection.write(frame)
            self.counters.messages_sent += 1
        except Exception:  # noqa: BLE001 - a failed write is a lost frame, as on UDP
            self.counters.send_errors += 1

    def close(self) -> None:
        """Stop the reader and close the device."""
        self._stop.set()
        self._reader.join(1.0)
        self._connection.close()
