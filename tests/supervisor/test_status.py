"""The status display: a block redrawn in place on a terminal, short lines elsewhere."""

from __future__ import annotations

import io
import math
import os
import select

from ftf_offboard.supervisor.status import StatusDisplay, VehicleLine

VEHICLES = [VehicleLine("uav1", "commanded", "OFFBOARD", True, 0.02, 5.0),
            VehicleLine("uav2", "lost", "POSCTL", True, 0.73, 4.1),
            VehicleLine("uav3", "waiting", "-", False, math.inf, 0.0)]


def _read_all(fd: int, quiet_s: float = 0.5) -> str:
    """Everything written to the pty so far: one read returns only what its line discipline has
    passed on yet (on a loaded machine, once, only the first block)."""
    chunks = []
    while select.select([fd], [], [], quiet_s)[0]:
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        chunks.append(chunk)
    return b"".join(chunks).decode()


def test_on_a_terminal_the_block_is_redrawn_in_place() -> None:
    controller, terminal = os.openpty()
    with os.fdopen(terminal, "w") as stream:
        display = StatusDisplay(stream)
        display.update(1.0, "formation", 0.123, VEHICLES)
        display.message("1.00 s: uav2 lost: telemetry 0.73 s old")
        display.update(2.0, "land", None, VEHICLES)
        stream.flush()
        written = _read_all(controller)
    os.close(controller)
    assert "\x1b[2K" in written and "\x1b[" in written
    assert "FORMATION" in written and "0.123 m" in written and "uav2 lost" in written
    assert "never" in written   # uav3 never heard


def test_elsewhere_one_line_per_phase_change_or_few_seconds() -> None:
    stream = io.StringIO()
    display = StatusDisplay(stream)
    for k in range(100):
        display.update(k * 0.02, "formation", 0.01, VEHICLES)
    display.update(2.5, "land", None, VEHICLES)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("t    0.00 s formation err 0.010 m | uav1 OFFBOARD armed")
    assert "(lost)" in lines[0] and lines[1].startswith("t    2.50 s land")
    assert "\x1b" not in stream.getvalue()


def test_a_measured_link_loss_is_shown_and_a_clean_or_unmeasured_one_is_not() -> None:
    from ftf_offboard.supervisor.status import render_block, render_line

    vehicles = [VehicleLine("uav1", "commanded", "OFFBOARD", True, 0.02, 5.0, 0.21),
                VehicleLine("uav2", "commanded", "OFFBOARD", True, 0.02, 5.0, 0.0),
                VehicleLine("uav3", "commanded", "OFFBOARD", True, 0.02, 5.0, None)]
    line = render_line(3.0, "formation", 0.04, vehicles)
    assert "uav1 OFFBOARD armed 0.02s loss 21%" in line
    assert "uav2 OFFBOARD armed 0.02s |" in line and line.count("loss") == 1
    block = render_block(3.0, "formation", 0.04, vehicles)
    assert "loss  21%" in block[1] and "loss" in block[2] and "loss" not in block[3]


def test_lines_given_as_a_function_are_built_only_when_drawn() -> None:
    stream = io.StringIO()
    display = StatusDisplay(stream)
    built = []

    def lines() -> list[VehicleLine]:
        built.append(1)
        return VEHICLES

    for k in range(100):
        display.update(k * 0.02, "formation", 0.01, lines)
    assert len(built) == 1 and stream.getvalue().count("\n") == 1
    assert "uav1 OFFBOARD armed" in stream.getvalue()
    StatusDisplay(io.StringIO(), enabled=False).update(0.0, "formation", None, lines)
    assert len(built) == 1
