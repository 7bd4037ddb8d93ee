"""A run's logs: one MAVLink ``.tlog`` per vehicle, the controller's CSV, and a summary JSON.

- ``<vehicle>.tlog``: every frame received from and sent to that vehicle, each preceded by an
  8-byte big-endian timestamp in microseconds since the Unix epoch: the format MAVProxy writes
  and pymavlink, MAVProxy and QGroundControl read (``mavutil.mavlink_connection(path)``).
- ``controller.csv``: one row per commanded vehicle per control tick (see :data:`CSV_COLUMNS`):
  time, phase, the tracking error e_i of (11), μ_i of (10) before and after the limits, the
  attitude and normalized thrust sent, the leader's p_d, the vehicle's mode, armed state and
  link age.
- ``run.json``: what the run was and how it ended, rewritten atomically (a temporary file, then
  a rename) on every phase change and every change of a vehicle's role, and at the end, so a
  killed or hung supervisor still leaves its outcome so far (``"in_progress": true``).

A run directory is never reused: :class:`RunLogs` refuses a directory that already holds
anything (an earlier run's ``.tlog`` files were once truncated to 0 bytes), and opens every file
in exclusive-create mode.

Files are flushed at least once a second of wall time, so a crash loses at most the last second.
"""

from __future__ import annotations

import csv
import json
import os
import struct
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from ftf_offboard.errors import UsageError

FLUSH_INTERVAL_S = 1.0
"""Longest wall time between two flushes of any log file, seconds."""

_TLOG_TIMESTAMP = struct.Struct(">Q")

CSV_COLUMNS: tuple[str, ...] = (
    "time_s", "phase", "vehicle", "system_id", "role",
    "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
    "roll_rad", "pitch_rad", "yaw_rad", "p_radps", "q_radps", "r_radps",
    "ex_m", "ey_m", "ez_m", "ex_dot_mps", "ey_dot_mps", "ez_dot_mps",
    "mux_mps2", "muy_mps2", "muz_mps2", "mux_lim_mps2", "muy_lim_mps2", "muz_lim_mps2",
    "roll_sp_rad", "pitch_sp_rad", "yaw_sp_rad", "thrust_sp",
    "leader_x_m", "leader_y_m", "leader_z_m",
    "mode", "armed", "link_age_s",
)
"""Columns of ``controller.csv``; positions and angles are ENU/FLU in the formation frame, body
rates p, q, r about the FLU axes."""


class _Flusher:
    """Flushes a file when at least :data:`FLUSH_INTERVAL_S` has passed since the last flush."""

    def __init__(self, handle: Any) -> None:
        self.handle = handle
        self._last = time.monotonic()

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last >= FLUSH_INTERVAL_S:
            self.handle.flush()
            self._last = now


def tlog_stamp() -> bytes:
    """A ``.tlog`` record's timestamp for now: wall time in µs, big-endian uint64."""
    return _TLOG_TIMESTAMP.pack(int(time.time() * 1e6))


class TlogWriter:
    """One vehicle's ``.tlog``: timestamped raw MAVLink frames, both directions."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = path.open("xb")
        self._flusher = _Flusher(self._file)

    def write(self, frame: bytes, stamp: bytes | None = None) -> None:
        """Append ``frame`` stamped with the current wall time, or with ``stamp`` (from
        :func:`tlog_stamp`: one clock read for a tick's many frames)."""
        self._file.write((stamp or tlog_stamp()) + frame)
        self._flusher.maybe_flush()

    def write_frames(self, frames: list[bytes]) -> None:
        """Append ``frames`` (one datagram's) in one write, each stamped with the current wall time."""
        stamp = tlog_stamp()
        self._file.write(stamp + stamp.join(frames))
        self._flusher.maybe_flush()

    def close(self) -> None:
        """Flush and close."""
        self._file.close()


NUMERIC_COLUMNS = CSV_COLUMNS[5:-3]
"""The numeric block of a row, from ``x_m`` to ``leader_z_m`` (31 columns)."""
_NUMBER_FORMAT = ",".join(["%.6g"] * len(NUMERIC_COLUMNS))


_ROW_FORMAT = "%s,%s,%s," + _NUMBER_FORMAT + ",%s,%s,%.3f\n"


def format_tick(time_s: float, phase: str, vehicles: list[tuple[str, int, str]], numbers: np.ndarray,
                status: list[tuple[str, int, float]]) -> str:
    """One tick's rows as text, all in one printf (numbers to 6 significant digits): each row is
    ``time, phase, name, system id, role, numbers…, mode, armed, link age``."""
    head = f"{time_s:.4f},{phase},".replace("%", "%%")
    values: list[object] = []
    for (name, system_id, role), row, (mode, armed, age) in zip(vehicles, numbers.tolist(), status):
        values += (name, system_id, role, *row, mode, armed, age)
    return ((head + _ROW_FORMAT) * len(vehicles)) % tuple(values)


class ControllerCsv:
    """``controller.csv``: the controller's internals, one row per vehicle per tick.

    A tick's rows are formatted as one block (:func:`format_tick`, one printf for all of them),
    about 1.6× cheaper than one printf per row and 6× cheaper than formatting every field on its own.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: TextIO = path.open("x", newline="")
        csv.writer(self._file).writerow(CSV_COLUMNS)
        self._flusher = _Flusher(self._file)

    def write_tick(self, time_s: float, phase: str, vehicles: list[tuple[str, int, str]],
                   numbers: np.ndarray, status: list[tuple[str, int, float]]) -> None:
        """Write one tick's rows.

        Args:
            vehicles: per row (name, system id, role).
            numbers: ``(rows, len(NUMERIC_COLUMNS))`` in :data:`NUMERIC_COLUMNS` order (nan: none).
            status: per row (mode label, armed 0/1, link age s).
        """
        self._file.write(format_tick(time_s, phase, vehicles, numbers, status))
        self._flusher.maybe_flush()

    def close(self) -> None:
        """Flush and close."""
        self._file.close()


def _jsonable(value: Any) -> Any:
    """numpy scalars and arrays as plain Python, for json.dumps."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


class RunLogs:
    """The log files of one run, in ``directory`` (created if needed)."""

    def __init__(self, directory: Path, vehicle_names: list[str]) -> None:
        self.tlogs: dict[str, TlogWriter] = {}
        try:
            directory.mkdir(parents=True, exist_ok=True)
            held = sorted(p.name for p in directory.iterdir())
            if held:
                shown = ", ".join(held[:3]) + (", …" if len(held) > 3 else "")
                raise UsageError(f"log directory {str(directory)!r} is not empty ({shown}): an earlier run's logs "
                                 "are never overwritten; give a new --out directory")
            for name in vehicle_names:
                self.tlogs[name] = TlogWriter(directory / f"{name}.tlog")
            self.csv = ControllerCsv(directory / "controller.csv")
        except OSError as error:
            for tlog in self.tlogs.values():
                tlog.close()
            raise UsageError(f"log directory {str(directory)!r}: cannot write ({error.strerror or error})") from error
        self.directory = directory
        self.summary_path = directory / "run.json"

    def write_summary(self, summary: dict[str, Any], final: bool = True) -> None:
        """(Re)write ``run.json`` atomically. The final one is indented and synced to disk; a
        checkpoint during the flight (``final=False``) is compact and left to the page cache
        (it survives the process being killed): json's C encoder only runs without indent, and
        at hundreds of vehicles the indented, synced write cost the tick tens of milliseconds."""
        partial = self.summary_path.with_suffix(".json.partial")
        with partial.open("w", encoding="utf-8") as handle:
            handle.write(json.dumps(summary, indent=2 if final else None, default=_jsonable) + "\n")
            if final:
                handle.flush()
                os.fsync(handle.fileno())
        partial.replace(self.summary_path)

    def close(self) -> None:
        """Flush and close every file."""
        for tlog in self.tlogs.values():
            tlog.close()
        self.csv.close()

    def discard_flight_data(self) -> None:
        """After :meth:`close`: remove the ``.tlog`` files and ``controller.csv`` of a flight that
        never flew (it never got past connecting), so the directory holds only ``run.json``,
        which says why, and nothing that ``plot`` or a reader could take for a flight."""
        for path in [*(self.directory / f"{name}.tlog" for name in self.tlogs), self.directory / "controller.csv"]:
            path.unlink(missing_ok=True)
