"""Logs are never lost: an existing run is never overwritten, run.json is rewritten atomically
at every phase change."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from e2e_flights import write_config

from ftf_offboard.config import load_config
from ftf_offboard.errors import UsageError
from ftf_offboard.ports import free_udp_port_block
from ftf_offboard.supervisor.logs import RunLogs


def test_a_directory_holding_an_earlier_run_is_refused_and_left_intact(tmp_path: Path) -> None:
    run = tmp_path / "run"
    logs = RunLogs(run, ["uav1"])
    logs.tlogs["uav1"].write(b"\xfd" + b"\0" * 20)
    logs.write_summary({"outcome": "done"})
    logs.close()
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    with pytest.raises(UsageError) as raised:
        RunLogs(run, ["uav1"])
    message = str(raised.value)
    assert "is not empty" in message and "controller.csv" in message and "\n" not in message
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before
    assert len(before["uav1.tlog"]) == 8 + 21


def test_a_checkpoint_is_compact_and_the_final_summary_indented(tmp_path: Path) -> None:
    logs = RunLogs(tmp_path / "run", ["uav1"])
    summary = {"outcome": "in flight", "vehicles": {"uav1": {"role": "commanded"}}}
    logs.write_summary(summary, final=False)
    checkpoint = logs.summary_path.read_text()
    assert checkpoint.count("\n") == 1 and json.loads(checkpoint) == summary
    logs.write_summary(summary)
    final = logs.summary_path.read_text()
    assert final.count("\n") > 3 and json.loads(final) == summary
    assert not logs.summary_path.with_suffix(".json.partial").exists()
    logs.close()


def test_an_empty_existing_directory_is_used(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    RunLogs(tmp_path / "empty", ["a"]).close()
    assert sorted(p.name for p in (tmp_path / "empty").iterdir()) == ["a.tlog", "controller.csv"]


def test_fly_into_an_existing_run_exits_2_without_touching_it(children, tmp_path: Path) -> None:
    config = write_config(tmp_path, free_udp_port_block(3), duration_s=5.0)
    run = tmp_path / "run"
    run.mkdir()
    (run / "uav1.tlog").write_bytes(b"earlier flight")
    child = children.ftf_offboard("fly", str(config), "--out", str(run), "--quiet")
    _, stderr = child.communicate(timeout=60)
    assert child.returncode == 2, stderr
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1
    assert "is not empty" in stderr and str(run) in stderr
    assert (run / "uav1.tlog").read_bytes() == b"earlier flight"
    assert sorted(p.name for p in run.iterdir()) == ["uav1.tlog"]


def test_run_json_is_written_while_the_flight_is_still_connecting(children, tmp_path: Path) -> None:
    """Nothing answers: the supervisor waits in the connect phase; run.json exists already and
    says so (then SIGTERM; the final one replaces it)."""
    load_config(write_config(tmp_path, free_udp_port_block(3), duration_s=5.0))
    config = tmp_path / "flight.toml"
    run = tmp_path / "run"
    child = children.ftf_offboard("fly", str(config), "--out", str(run), "--quiet")
    deadline = time.monotonic() + 30
    summary = None
    while time.monotonic() < deadline and summary is None:
        if (run / "run.json").exists():
            summary = json.loads((run / "run.json").read_text())
        time.sleep(0.05)
    assert summary is not None and summary["in_progress"] is True
    assert summary["outcome"] == "in flight: phase connect"
    assert [p[0] for p in summary["phases"]] == ["connect"]
    child.terminate()
    child.communicate(timeout=60)
    final = json.loads((run / "run.json").read_text())
    assert final["in_progress"] is False
    assert not (run / "run.json.partial").exists()
    # A flight that never got past connecting leaves only run.json: nothing a plot could
    # take for a flight (no vehicles drawn at (0, 0, 0) from an empty controller.csv).
    assert sorted(p.name for p in run.iterdir()) == ["run.json"]
    plot = children.ftf_offboard("plot", str(run), "--out", str(tmp_path / "plots"))
    _, stderr = plot.communicate(timeout=60)
    assert plot.returncode == 2 and len(stderr.strip().splitlines()) == 1, stderr
    assert "no flight to plot" in stderr, stderr


def test_a_ticks_rows_formatted_as_one_block_equal_one_printf_per_row() -> None:
    from ftf_offboard.supervisor.logs import NUMERIC_COLUMNS, format_tick

    number_format = ",".join(["%.6g"] * len(NUMERIC_COLUMNS))
    rng = np.random.default_rng(5)
    numbers = rng.normal(scale=1e3, size=(6, len(NUMERIC_COLUMNS)))
    numbers[0, :4] = (np.nan, np.inf, -np.inf, -0.0)
    numbers[1, :3] = (1e-300, 1e300, 123456789.0)
    vehicles = [(f"uav{i}", i + 1, "commanded" if i else "lost") for i in range(6)]
    status = [("OFFBOARD", i % 2, 0.0004 * i) if i != 2 else ("100%", True, math.inf) for i in range(6)]
    expected = "".join(f"12.3457,formation,{name},{system_id},{role},{number_format % tuple(row)},{mode},{armed},"
                       f"{age:.3f}\n"
                       for (name, system_id, role), row, (mode, armed, age) in zip(vehicles, numbers.tolist(), status))
    assert format_tick(12.34567, "formation", vehicles, numbers, status) == expected
    assert format_tick(1.0, "p%s", [], numbers[:0], []) == ""
