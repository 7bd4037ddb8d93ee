"""``ftf-offboard plot RUN_DIR``: the paper's figures drawn from a flight's logs.

Reads ``controller.csv`` (and ``reference.csv`` when the demo wrote the pure simulation's
curve beside it) and writes into RUN_DIR:

- ``fig2_trajectories.png``: 3D paths of the vehicles and the leader (the paper's Figure 2);
- ``fig3_positions.png``: x, y, z of each vehicle against time (Figure 3);
- ``fig4_attitudes.png``: roll, pitch, yaw measured and commanded (Figure 4);
- ``fig5_velocities.png``: velocities (Figure 5);
- ``fig6_rates.png``: body angular rates p, q, r from ATTITUDE (Figure 6 shows the Euler-angle
  rates, equal to these near level flight);
- ``formation_error.png``: ‖e_i‖ of (11) per vehicle on a log axis, with the pure simulation's
  max_i ‖e_i‖ when available: the objective (5) and the comparison the demo reports;
- ``thrust.png``: the normalized thrust sent.

Times are the flight's clock, seconds; positions in the formation ENU frame.
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import numpy as np

from ftf_offboard.errors import UsageError

FIGURE_DPI = 110


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare ``plot``'s arguments."""
    parser.add_argument("run_dir", metavar="RUN_DIR", type=Path, help="a run directory written by fly or demo")


def _columns(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """controller.csv as per-vehicle numeric columns (non-numeric ones kept as text arrays)."""
    try:
        handle = path.open(newline="")
    except OSError as error:
        raise UsageError(f"{path}: cannot read ({error.strerror or error})") from None
    with handle:
        reader = csv.DictReader(handle)
        rows: dict[str, list[dict[str, str]]] = defaultdict(list)
        try:
            for row in reader:
                rows[row["vehicle"]].append(row)
        except (KeyError, csv.Error) as error:
            raise UsageError(f"{path}: not a controller.csv ({error})") from None
    result: dict[str, dict[str, np.ndarray]] = {}
    for vehicle, vehicle_rows in rows.items():
        columns: dict[str, np.ndarray] = {}
        for name in vehicle_rows[0]:
            values = [r[name] for r in vehicle_rows]
            try:
                columns[name] = np.array(values, dtype=float)
            except ValueError:
                columns[name] = np.array(values)
        result[vehicle] = columns
    return result


def _reference(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(time since formation start, max_i ‖e_i‖) of the pure simulation, if the demo wrote it."""
    if not path.exists():
        return None
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return data[:, 0], data[:, 1]


def plot_run(run_dir: Path) -> list[Path]:
    """Draw every figure of the module docstring into ``run_dir``; return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = _columns(run_dir / "controller.csv")
    if not data:
        raise UsageError(f"{run_dir / 'controller.csv'}: no rows to plot")
    written: list[Path] = []

    def save(fig: object, name: str) -> None:
        path = run_dir / name
        fig.tight_layout()  # type: ignore[attr-defined]
        fig.savefig(path, dpi=FIGURE_DPI)  # type: ignore[attr-defined]
        plt.close(fig)  # type: ignore[arg-type]
        written.append(path)

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for name, c in data.items():
        ax.plot(c["x_m"], c["y_m"], c["z_m"], label=name)
    first = next(iter(data.values()))
    formation = first["phase"] == "formation"
    ax.plot(first["leader_x_m"][formation], first["leader_y_m"][formation], first["leader_z_m"][formation],
            "k--", label="leader p_d (formation phase)")
    ax.set_xlabel("x East (m)")
    ax.set_ylabel("y North (m)")
    ax.set_zlabel("z Up (m)")
    ax.set_title("Trajectories (cf. paper Fig. 2)")
    ax.legend()
    save(fig, "fig2_trajectories.png")

    for filename, title, keys, unit in (
        ("fig3_positions.png", "Positions (cf. paper Fig. 3)", ("x_m", "y_m", "z_m"), "m"),
        ("fig5_velocities.png", "Velocities (cf. paper Fig. 5)", ("vx_mps", "vy_mps", "vz_mps"), "m/s"),
    ):
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for axis, key in zip(axes, keys):
            for name, c in data.items():
                axis.plot(c["time_s"], c[key], label=name)
            if key.endswith("_m"):
                axis.plot(first["time_s"][formation], first[f"leader_{key}"][formation], "k--", label="leader")
            axis.set_ylabel(f"{key.split('_')[0]} ({unit})")
            axis.grid(True, alpha=0.3)
        axes[0].legend(loc="upper right", fontsize="small")
        axes[0].set_title(title)
        axes[-1].set_xlabel("time (s)")
        save(fig, filename)

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for axis, key, label in zip(axes, ("p_radps", "q_radps", "r_radps"), ("p (roll rate)", "q (pitch rate)", "r (yaw rate)")):
        for name, c in data.items():
            axis.plot(c["time_s"], np.degrees(c[key]), label=name)
        axis.set_ylabel(f"{label} (deg/s)")
        axis.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize="small")
    axes[0].set_title("Body angular rates, FLU axes (cf. paper Fig. 6)")
    axes[-1].set_xlabel("time (s)")
    save(fig, "fig6_rates.png")

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for axis, key in zip(axes, ("roll", "pitch", "yaw")):
        for name, c in data.items():
            line, = axis.plot(c["time_s"], np.degrees(c[f"{key}_rad"]), label=f"{name}")
            axis.plot(c["time_s"], np.degrees(c[f"{key}_sp_rad"]), ":", color=line.get_color(),
                      label=f"{name} commanded")
        axis.set_ylabel(f"{key} (deg)")
        axis.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize="x-small", ncol=2)
    axes[0].set_title("Attitudes, measured and commanded by (23) (cf. paper Fig. 4)")
    axes[-1].set_xlabel("time (s)")
    save(fig, "fig4_attitudes.png")

    fig, axis = plt.subplots(figsize=(8, 4.5))
    start = None
    for name, c in data.items():
        norms = np.linalg.norm(np.column_stack([c["ex_m"], c["ey_m"], c["ez_m"]]), axis=1)
        in_formation = c["phase"] == "formation"
        if in_formation.any():
            start = c["time_s"][in_formation][0] if start is None else min(start, c["time_s"][in_formation][0])
        axis.semilogy(c["time_s"][in_formation], norms[in_formation], label=f"{name} ‖e_i‖ over MAVLink")
    reference = _reference(run_dir / "reference.csv")
    if reference is not None and start is not None:
        axis.semilogy(reference[0] + start, reference[1], "k--", label="pure simulation max_i ‖e_i‖")
    axis.set_xlabel("time (s)")
    axis.set_ylabel("formation error ‖e_i‖ (m)")
    axis.set_title("Formation error (11) during the formation phase")
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize="small")
    save(fig, "formation_error.png")

    fig, axis = plt.subplots(figsize=(8, 3.5))
    for name, c in data.items():
        axis.plot(c["time_s"], c["thrust_sp"], label=name)
    axis.set_xlabel("time (s)")
    axis.set_ylabel("normalized thrust (0..1)")
    axis.set_title("Thrust sent in SET_ATTITUDE_TARGET")
    axis.grid(True, alpha=0.3)
    axis.legend(fontsize="small")
    save(fig, "thrust.png")
    return written


def run(args: argparse.Namespace) -> int:
    """Draw the figures and list them."""
    run_dir: Path = args.run_dir
    if not run_dir.is_dir():
        raise UsageError(f"{run_dir}: not a run directory")
    for path in plot_run(run_dir):
        print(path)
    return 0
