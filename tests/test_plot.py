"""``ftf-offboard plot``: formation time, unwrapped yaw, the leader's velocity, several run
directories drawn together, and one-line refusals of runs with nothing to draw.

The run directories are written with the supervisor's own writer (:class:`ControllerCsv`), so
they have exactly the columns a flight writes; ``tests/test_e2e_demo.py`` plots a real flight.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ftf_offboard.errors import UsageError
from ftf_offboard.plot import _angles, _colour_cycle, _leader, _legend_outside, _merge, _shade, load_run, plot_runs
from ftf_offboard.supervisor.logs import NUMERIC_COLUMNS, ControllerCsv

FIGURES = ("fig2_trajectories.png", "fig3_positions.png", "fig4_attitudes.png", "fig5_velocities.png",
           "fig6_rates.png", "formation_error.png", "thrust.png")
PERIOD_S = 0.1
#: (phase, start s): a flight's run.json ``phases``
PHASES = [("connect", 0.0), ("stream", 0.1), ("arm", 0.5), ("takeoff", 1.0), ("formation", 3.0), ("land", 8.0),
          ("done", 9.0)]


def _write_run(directory: Path, names: list[str], phases=PHASES, formation_start_s: float | None = 3.0,
               leader_speed_mps: float = 1.0, yaw_rate_radps: float = 0.0,
               settle: dict[str, float] | None = None) -> Path:
    """A run directory: controller.csv with ``names`` flying, and run.json."""
    directory.mkdir(parents=True)
    writer = ControllerCsv(directory / "controller.csv")
    index = {name: i for i, name in enumerate(NUMERIC_COLUMNS)}
    begin, end = phases[0][1], phases[-1][1]
    for step in range(int(round((end - begin) / PERIOD_S))):
        t = begin + step * PERIOD_S
        phase = [p for p, start in phases if start <= t + 1e-9][-1]
        numbers = np.zeros((len(names), len(NUMERIC_COLUMNS)))
        for row in range(len(names)):
            numbers[row, index["x_m"]] = row * 2.0 + leader_speed_mps * t
            numbers[row, index["z_m"]] = 2.0
            numbers[row, index["vx_mps"]] = leader_speed_mps
            numbers[row, index["ex_m"]] = np.exp(-t)
            numbers[row, index["yaw_rad"]] = np.angle(np.exp(1j * (3.0 + yaw_rate_radps * t)))
            numbers[row, index["yaw_sp_rad"]] = numbers[row, index["yaw_rad"]]
            numbers[row, index["thrust_sp"]] = 0.5
        numbers[:, index["leader_x_m"]] = leader_speed_mps * t if phase == "formation" else np.nan
        numbers[:, index["leader_y_m"]] = 0.0 if phase == "formation" else np.nan
        numbers[:, index["leader_z_m"]] = 2.0 if phase == "formation" else np.nan
        writer.write_tick(t, phase, [(name, i + 1, "commanded") for i, name in enumerate(names)], numbers,
                          [("OFFBOARD", 1, 0.0)] * len(names))
    writer.close()
    (directory / "run.json").write_text(json.dumps({
        "outcome": "landed" if formation_start_s is not None else "failed: no heartbeat",
        "phases": [list(p) for p in phases], "formation_start_s": formation_start_s, "settle": settle}))
    return directory


def _plot(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ftf_offboard.cli", "plot", *args], capture_output=True,
                          text=True, timeout=300)


def test_time_is_formation_time_from_run_json(tmp_path: Path) -> None:
    run = load_run(_write_run(tmp_path / "run", ["uav1"]))
    columns = run.vehicles["uav1"]
    first_formation = np.flatnonzero(columns["phase"] == "formation")[0]
    assert columns["t_s"][first_formation] == pytest.approx(0.0)
    assert columns["t_s"][0] == pytest.approx(-3.0)
    shaded = {name: (t0, t1) for name, t0, t1 in run.phases}
    assert shaded["takeoff"] == pytest.approx((-2.0, 0.0))
    assert shaded["formation"] == pytest.approx((0.0, 5.0))
    assert "done" not in shaded


def test_yaw_is_unwrapped_and_the_command_stays_on_the_same_turn() -> None:
    truth = np.linspace(2.5, 4.5, 50)  # through +180°: wrapped, it jumps to -180°
    wrapped = np.angle(np.exp(1j * truth))
    assert np.abs(np.diff(wrapped)).max() > np.pi
    measured, commanded = _angles(wrapped, wrapped - 2 * np.pi, unwrap=True)
    assert np.degrees(truth) == pytest.approx(measured)
    assert commanded == pytest.approx(measured)
    roll, _ = _angles(wrapped, wrapped, unwrap=False)
    assert roll == pytest.approx(np.degrees(wrapped))


def test_leader_velocity_is_differenced_from_its_position(tmp_path: Path) -> None:
    run = load_run(_write_run(tmp_path / "run", ["uav1"], leader_speed_mps=1.5))
    leader = _leader(run.vehicles["uav1"])
    assert leader is not None
    assert leader["vx_mps"] == pytest.approx(np.full_like(leader["vx_mps"], 1.5), abs=1e-3)
    assert leader["vy_mps"] == pytest.approx(np.zeros_like(leader["vy_mps"]))
    assert leader["t_s"][0] == pytest.approx(0.0)


def test_plot_writes_every_figure(tmp_path: Path) -> None:
    run_dir = _write_run(tmp_path / "run", [f"uav{i}" for i in range(1, 13)], yaw_rate_radps=1.0)
    result = _plot(str(run_dir))
    assert result.returncode == 0, result.stderr
    for name in FIGURES:
        assert (run_dir / name).stat().st_size > 0
        assert str(run_dir / name) in result.stdout


def test_several_run_directories_are_drawn_together(tmp_path: Path) -> None:
    first = _write_run(tmp_path / "agent-a", ["uav1"])
    # Another agent's clock: its formation started at 13 s on its own time base.
    second = _write_run(tmp_path / "agent-b", ["uav2"], phases=[(p, t + 10.0) for p, t in PHASES],
                        formation_start_s=13.0)
    out = tmp_path / "together"
    out.mkdir()
    result = _plot(str(first), str(second), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert all((out / name).stat().st_size > 0 for name in FIGURES)
    assert not (first / "fig2_trajectories.png").exists()
    merged = _merge([load_run(first), load_run(second)])
    assert sorted(merged) == ["uav1", "uav2"]
    assert merged["uav1"]["t_s"][0] == pytest.approx(-3.0) and merged["uav2"]["t_s"][0] == pytest.approx(-3.0)


def test_one_vehicle_name_in_two_directories_is_told_apart(tmp_path: Path) -> None:
    runs = [load_run(_write_run(tmp_path / name, ["uav1"])) for name in ("a", "b")]
    assert sorted(_merge(runs)) == ["a/uav1", "b/uav1"]


def _one_line(result: subprocess.CompletedProcess[str]) -> str:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_a_run_that_never_reached_formation_is_refused_in_one_line(tmp_path: Path) -> None:
    run_dir = _write_run(tmp_path / "failed", ["uav1", "uav2", "uav3"],
                         phases=[("connect", 0.0), ("done", 2.0)], formation_start_s=None)
    line = _one_line(_plot(str(run_dir)))
    assert str(run_dir) in line and "formation" in line and "no heartbeat" in line
    assert not any((run_dir / name).exists() for name in FIGURES)
    with pytest.raises(UsageError):
        plot_runs([run_dir])


def test_a_run_with_only_run_json_is_refused_in_one_line(tmp_path: Path) -> None:
    run_dir = tmp_path / "refused"
    run_dir.mkdir()
    (run_dir / "run.json").write_text(json.dumps({"outcome": "refused", "failure": "config refused"}))
    line = _one_line(_plot(str(run_dir)))
    assert str(run_dir) in line and "config refused" in line


def test_one_bad_directory_among_several_is_named(tmp_path: Path) -> None:
    good = _write_run(tmp_path / "good", ["uav1"])
    line = _one_line(_plot(str(good), str(tmp_path / "missing")))
    assert str(tmp_path / "missing") in line


def test_out_must_be_a_directory(tmp_path: Path) -> None:
    good = _write_run(tmp_path / "good", ["uav1"])
    line = _one_line(_plot(str(good), "--out", str(tmp_path / "nowhere")))
    assert "--out" in line


def test_the_settle_at_rest_is_shaded_as_its_own_phase(tmp_path: Path) -> None:
    """run.json's ``settle`` (the formation holding at rest before the landing, clock time)
    splits the formation phase: formation, then settle, then land, in formation time."""
    run = load_run(_write_run(tmp_path / "run", ["uav1"], settle={"start_s": 6.5, "land_s": 8.0, "max_speed_mps": 0.01}))
    assert [name for name, _, _ in run.phases][-3:] == ["formation", "settle", "land"]
    shaded = {name: (t0, t1) for name, t0, t1 in run.phases}
    assert shaded["formation"] == pytest.approx((0.0, 3.5))
    assert shaded["settle"] == pytest.approx((3.5, 5.0))
    assert load_run(_write_run(tmp_path / "older", ["uav1"])).phases[-2][0] == "formation"  # no settle recorded


def test_phases_are_named_above_the_axes_only_where_they_are_in_view(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = load_run(_write_run(tmp_path / "run", ["uav1"], settle={"start_s": 6.5, "land_s": 8.0}))
    fig, axis = plt.subplots()
    axis.set_xlim(0.0, 5.0)  # the formation phase only, as the formation-error figure shows it
    _shade(axis, run)
    named = sorted(text.get_text() for text in axis.texts)
    plt.close(fig)
    assert named == ["formation", "settle"]


def test_a_narrow_settle_is_named_and_no_two_phase_names_overlap(tmp_path: Path) -> None:
    """A 2 s settle in a 50 s flight (as the 6- and 12-vehicle flights have it) is still named;
    the phases before takeoff are named together as pre-flight when there is room; no name
    touches another."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    phases = [("connect", 0.0), ("arm", 1.0), ("takeoff", 3.0), ("formation", 7.0), ("land", 39.0), ("done", 50.0)]
    run = load_run(_write_run(tmp_path / "run", ["uav1"], phases=phases, settle={"start_s": 37.0, "land_s": 39.0}))
    for width_in, expected in ((9.5, {"takeoff", "formation", "settle", "land"}), (30.0, {"pre-flight", "takeoff",
                                                                                          "formation", "settle", "land"})):
        fig, axis = plt.subplots(figsize=(width_in, 3))
        axis.set_xlim(-7.5, 43.5)
        _shade(axis, run)
        renderer = fig.canvas.get_renderer()
        boxes = [text.get_window_extent(renderer) for text in axis.texts]
        named = {text.get_text() for text in axis.texts}
        plt.close(fig)
        assert expected <= named, (width_in, named)
        assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:]), width_in


def test_twelve_vehicles_have_twelve_distinct_line_styles_the_first_ten_solid() -> None:
    styles = [(tuple(entry["color"]), entry.get("linestyle", "-")) for entry in _colour_cycle(12)][:12]
    assert len(set(styles)) == 12
    assert len({color for color, _ in styles[:10]}) == 10 and {ls for _, ls in styles[:10]} == {"-"}
    assert len(set(tuple(e["color"]) for e in _colour_cycle(30))) == 30


def test_the_legend_is_outside_the_data(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axis = plt.subplots()
    for i in range(12):
        axis.plot([0, 1], [i, i], label=f"uav{i + 1}")
    _legend_outside(axis, 12)
    fig.canvas.draw()
    legend_box = axis.get_legend().get_window_extent()
    axes_box = axis.get_window_extent()
    plt.close(fig)
    assert legend_box.x0 >= axes_box.x1
