"""``ftf-offboard plot RUN_DIR [RUN_DIR ...]``: the paper's figures drawn from a flight's logs.

Reads each run directory's ``controller.csv`` and ``run.json`` (and ``reference.csv`` when the
demo wrote the pure simulation's curve beside it). Several directories are drawn together: the
runs of the agents of one distributed flight, one directory per agent, each aligned on its own
formation start. The figures go into ``--out`` (default: the first RUN_DIR):

- ``fig2_trajectories.png``: 3D paths of the vehicles and the leader (the paper's Figure 2);
- ``fig3_positions.png``: x, y, z of each vehicle against time, with the leader's p_d (Figure 3);
- ``fig4_attitudes.png``: roll, pitch, yaw measured and commanded, yaw unwrapped (Figure 4);
- ``fig5_velocities.png``: velocities, with the leader's velocity (differenced from p_d) (Figure 5);
- ``fig6_rates.png``: body angular rates p, q, r from ATTITUDE (Figure 6 shows the Euler-angle
  rates, equal to these near level flight);
- ``formation_error.png``: ‖e_i‖ of (11) per vehicle on a log axis, with the pure simulation's
  max_i ‖e_i‖ when available: the objective (5) and the comparison the demo reports;
- ``thrust.png``: the normalized thrust sent.

Time is formation time: seconds since the formation phase started (``formation_start_s`` of
run.json), negative during takeoff; the phases are shaded, the formation's end at rest before
the landing (run.json ``settle``) as a phase ``settle`` of its own. Positions and velocities are in the
formation frame, ENU (x East, y North, z Up); angles in degrees, yaw from East counter-clockwise
(ENU); body rates about the FLU axes. A run that never reached the formation phase (a failed
connect, a refused takeoff) is refused with one line: there is no formation to draw.
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftf_offboard.errors import UsageError

FIGURE_DPI = 110

TIME_LABEL = "formation time (s, 0 = formation start)"

#: phase -> shading colour; the phases before takeoff share one. ``settle`` is the end of the
#: formation phase where the formation holds at the leader's last point, at rest, before landing
#: (run.json ``settle``).
PHASE_COLOURS = {"takeoff": "tab:blue", "formation": "tab:green", "settle": "tab:purple", "land": "tab:red"}
PRE_FLIGHT_COLOUR = "0.6"
PRE_FLIGHT = "pre-flight"
"""The name above the axes of the phases before takeoff (connect, stream, offboard, arm), shaded alike."""
PRE_FLIGHT_LABEL_COLOUR = "0.35"
PHASE_ALPHA = 0.08
LABEL_GAP_PX = 4.0
"""Least gap between two phase names above the axes, pixels: a name that would come closer to
one already placed (the wider phases are named first) is left out."""


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare ``plot``'s arguments."""
    parser.add_argument("run_dirs", metavar="RUN_DIR", type=Path, nargs="+",
                        help="a run directory written by fly, agent or demo; several (e.g. one per agent "
                             "of one flight) are drawn together")
    parser.add_argument("--out", metavar="DIR", type=Path, default=None,
                        help="where to write the figures (default: the first RUN_DIR)")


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


@dataclass
class Run:
    """One run directory, on formation time."""

    directory: Path
    vehicles: dict[str, dict[str, np.ndarray]]
    formation_start_s: float
    #: (phase, start, end) in formation time
    phases: list[tuple[str, float, float]] = field(default_factory=list)
    reference: tuple[np.ndarray, np.ndarray] | None = None


def _summary(run_dir: Path) -> dict[str, Any]:
    """run.json, or {} when it is missing (an older or killed run); refuse a broken one."""
    path = run_dir / "run.json"
    if not path.exists():
        return {}
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise UsageError(f"{path}: not a run.json ({error})") from None
    return summary if isinstance(summary, dict) else {}


def load_run(run_dir: Path) -> Run:
    """Read one run directory; refuse it in one line if it holds no formation phase."""
    if not run_dir.is_dir():
        raise UsageError(f"{run_dir}: not a run directory")
    summary = _summary(run_dir)
    csv_path = run_dir / "controller.csv"
    if not csv_path.exists():
        outcome = summary.get("failure") or summary.get("outcome")
        raise UsageError(f"{run_dir}: no controller.csv, no flight to plot"
                         + (f" (run.json: {outcome})" if outcome else ""))
    vehicles = _columns(csv_path)
    start = summary.get("formation_start_s")
    if not isinstance(start, (int, float)):
        starts = [c["time_s"][c["phase"] == "formation"][0] for c in vehicles.values()
                  if (c["phase"] == "formation").any()]
        start = min(starts) if starts else None
    if start is None:
        outcome = summary.get("failure") or summary.get("outcome")
        raise UsageError(f"{run_dir}: the run never reached the formation phase, nothing to plot"
                         + (f" (run.json: {outcome})" if outcome else ""))
    start = float(start)
    for columns in vehicles.values():
        columns["t_s"] = columns["time_s"] - start
    end = max(float(c["t_s"][-1]) for c in vehicles.values())
    raw = [(str(name), float(t)) for name, t in summary.get("phases") or []]
    if not raw:  # no run.json: the phases as the CSV shows them
        first = next(iter(vehicles.values()))
        changes = np.flatnonzero(np.r_[True, first["phase"][1:] != first["phase"][:-1]])
        raw = [(str(first["phase"][i]), float(first["time_s"][i])) for i in changes]
    phases = []
    for i, (name, t) in enumerate(raw):
        if name == "done":
            continue
        stop = raw[i + 1][1] - start if i + 1 < len(raw) else end
        phases.append((name, t - start, stop))
    return Run(run_dir, vehicles, start, _with_settle(phases, summary.get("settle"), start),
               _reference(run_dir / "reference.csv"))


def _with_settle(phases: list[tuple[str, float, float]], settle: Any,
                 start_s: float) -> list[tuple[str, float, float]]:
    """``phases`` with the formation phase's end at rest (run.json ``settle``: ``start_s`` clock
    time, until the landing) shown as a phase ``settle`` of its own."""
    if not isinstance(settle, dict) or not isinstance(settle.get("start_s"), (int, float)):
        return phases
    settle_s = float(settle["start_s"]) - start_s
    split: list[tuple[str, float, float]] = []
    for name, t0, t1 in phases:
        if name == "formation" and t0 <= settle_s < t1:
            split += [(name, t0, settle_s), ("settle", settle_s, t1)]
        else:
            split.append((name, t0, t1))
    return split


def _merge(runs: list[Run]) -> dict[str, dict[str, np.ndarray]]:
    """Every vehicle of every run; a name seen in two runs is told apart by its directory."""
    counts: dict[str, int] = defaultdict(int)
    for run in runs:
        for name in run.vehicles:
            counts[name] += 1
    merged: dict[str, dict[str, np.ndarray]] = {}
    for run in runs:
        for name, columns in run.vehicles.items():
            merged[f"{run.directory.name}/{name}" if counts[name] > 1 else name] = columns
    return merged


def _leader(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray] | None:
    """The leader's p_d during the formation phase, and its velocity by differencing."""
    keys = ("leader_x_m", "leader_y_m", "leader_z_m")
    if not all(k in columns and columns[k].dtype.kind == "f" for k in keys):
        return None
    mask = (columns["phase"] == "formation") & np.all(np.isfinite([columns[k] for k in keys]), axis=0)
    t = columns["t_s"][mask]
    if t.size < 2:
        return None
    keep = np.r_[True, np.diff(t) > 0]  # one sample per time, for the differences
    leader = {"t_s": t[keep]}
    for axis, key in zip("xyz", keys):
        leader[f"{axis}_m"] = columns[key][mask][keep]
        leader[f"v{axis}_mps"] = np.gradient(leader[f"{axis}_m"], leader["t_s"]) if leader["t_s"].size >= 2 \
            else np.zeros_like(leader["t_s"])
    return leader


def _named_spans(phases: list[tuple[str, float, float]]) -> list[tuple[str, float, float]]:
    """The phases as named above the axes: those before takeoff merged into one ``pre-flight``."""
    spans: list[tuple[str, float, float]] = []
    for name, t0, t1 in phases:
        label = name if name in PHASE_COLOURS else PRE_FLIGHT
        if spans and label == PRE_FLIGHT and spans[-1][0] == PRE_FLIGHT:
            spans[-1] = (PRE_FLIGHT, spans[-1][1], t1)
        else:
            spans.append((label, t0, t1))
    return spans


def _shade(axes: Any, run: Run, label: bool = True) -> None:
    """Shade the phases of ``run`` on every axis; name those in view on the first, widest first,
    each where it does not crowd a name already placed (call it once the axes' limits are set);
    mark the formation's start and the landing."""
    import matplotlib.transforms as transforms

    for axis in np.atleast_1d(axes):
        for name, t0, t1 in run.phases:
            axis.axvspan(t0, t1, color=PHASE_COLOURS.get(name, PRE_FLIGHT_COLOUR), alpha=PHASE_ALPHA, lw=0)
        for name, t0, _ in run.phases:
            if name in ("formation", "land"):
                axis.axvline(t0, color="k", lw=0.8, ls="-." if name == "formation" else ":")
    if not label:
        return
    top = np.atleast_1d(axes)[0]
    renderer = top.figure.canvas.get_renderer()
    blended = transforms.blended_transform_factory(top.transData, top.transAxes)
    left, right = top.get_xlim()
    in_view = [(name, max(t0, left), min(t1, right)) for name, t0, t1 in _named_spans(run.phases)]
    placed: list[Any] = []
    for name, t0, t1 in sorted((s for s in in_view if s[2] > s[1]), key=lambda s: s[1] - s[2]):
        text = top.text((t0 + t1) / 2, 1.01, name, transform=blended, ha="center", va="bottom", fontsize="small",
                        color=PHASE_COLOURS.get(name, PRE_FLIGHT_LABEL_COLOUR))
        box = text.get_window_extent(renderer).padded(LABEL_GAP_PX / 2)
        if any(box.overlaps(other) for other in placed):
            text.remove()
        else:
            placed.append(box)


def _legend_outside(axis: Any, count: int, extra: int = 0) -> None:
    """The legend to the right of ``axis``, out of the data; two columns for many entries."""
    legend = axis.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize="small",
                         ncol=1 if count + extra <= 14 else 2)
    legend.set_in_layout(False)  # see save() in _draw


def plot_runs(run_dirs: list[Path], out_dir: Path | None = None) -> list[Path]:
    """Draw every figure of the module docstring from ``run_dirs`` into ``out_dir``; return the paths."""
    import matplotlib

    matplotlib.use("Agg")

    if not run_dirs:
        raise UsageError("RUN_DIR: expected at least one run directory")
    runs = [load_run(d) for d in run_dirs]
    out = runs[0].directory if out_dir is None else out_dir
    if not out.is_dir():
        raise UsageError(f"--out: {out}: not a directory")
    data = _merge(runs)
    if not data:
        raise UsageError(f"{run_dirs[0] / 'controller.csv'}: no rows to plot")
    with matplotlib.rc_context({"axes.prop_cycle": _colour_cycle(len(data))}):
        return _draw(runs, data, out)


def _colour_cycle(count: int) -> Any:
    """A line style per vehicle: matplotlib's 10 colours, solid; for up to 20 vehicles the same
    10 again dash-dotted (tab20's light and dark pairs were not told apart at 12 vehicles; the
    leader is black dashed and a command dotted, so neither is mistaken for a vehicle); beyond
    that, samples of turbo."""
    import matplotlib
    from cycler import cycler

    tab10 = cycler(color=[matplotlib.colormaps["tab10"](i) for i in range(10)])
    if count <= 10:
        return tab10
    if count <= 20:
        return cycler(linestyle=["-", "-."]) * tab10
    return cycler(color=[matplotlib.colormaps["turbo"](x) for x in np.linspace(0.05, 0.95, count)])


def _draw(runs: list[Run], data: dict[str, dict[str, np.ndarray]], out: Path) -> list[Path]:
    """The figures of :func:`plot_runs`."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    count = len(data)
    first_run = runs[0]
    leader = next((lead for c in data.values() if (lead := _leader(c)) is not None), None)
    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        path = out / name
        fig.tight_layout()  # the axes, ignoring the legends outside them ...
        for axis in fig.axes:
            if axis.get_legend() is not None:
                axis.get_legend().set_in_layout(True)
        fig.savefig(path, dpi=FIGURE_DPI, bbox_inches="tight")  # ... which the saved figure includes
        plt.close(fig)
        written.append(path)

    fig = plt.figure(figsize=(8.5, 6))
    ax = fig.add_subplot(projection="3d")
    for name, c in data.items():
        ax.plot(c["x_m"], c["y_m"], c["z_m"], label=name)
        formation = c["phase"] == "formation"
        if formation.any():
            i, j = np.flatnonzero(formation)[[0, -1]]
            ax.scatter(c["x_m"][i], c["y_m"][i], c["z_m"][i], marker="o", color="k", s=12)
            ax.scatter(c["x_m"][j], c["y_m"][j], c["z_m"][j], marker="s", color="k", s=12)
    if leader is not None:
        ax.plot(leader["x_m"], leader["y_m"], leader["z_m"], "k--", label="leader p_d (formation phase)")
    ax.plot([], [], "ko", ms=3, ls="", label="formation start")
    ax.plot([], [], "ks", ms=3, ls="", label="formation end")
    ax.set_xlabel("x East, ENU (m)")
    ax.set_ylabel("y North, ENU (m)")
    ax.set_zlabel("z Up, ENU (m)")
    ax.set_title("Trajectories in the formation frame (cf. paper Fig. 2)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.05, 1.0), fontsize="small",
              ncol=1 if count <= 14 else 2).set_in_layout(False)
    save(fig, "fig2_trajectories.png")

    for filename, title, keys, unit in (
        ("fig3_positions.png", "Positions, ENU formation frame (cf. paper Fig. 3)", ("x_m", "y_m", "z_m"), "m"),
        ("fig5_velocities.png", "Velocities, ENU formation frame (cf. paper Fig. 5)",
         ("vx_mps", "vy_mps", "vz_mps"), "m/s"),
    ):
        fig, axes = plt.subplots(3, 1, figsize=(9.5, 7), sharex=True)
        _shade(axes, first_run)
        for axis, key, direction in zip(axes, keys, ("East", "North", "Up")):
            for name, c in data.items():
                axis.plot(c["t_s"], c[key], label=name)
            if leader is not None:
                axis.plot(leader["t_s"], leader[key], "k--", label="leader p_d" if unit == "m"
                          else "leader d(p_d)/dt")
            axis.set_ylabel(f"{key.split('_')[0]} {direction} ({unit})")
            axis.grid(True, alpha=0.3)
        _legend_outside(axes[0], count, 1)
        axes[0].set_title(title, pad=14)
        axes[-1].set_xlabel(TIME_LABEL)
        save(fig, filename)

    fig, axes = plt.subplots(3, 1, figsize=(9.5, 7), sharex=True)
    _shade(axes, first_run)
    for axis, key, label in zip(axes, ("p_radps", "q_radps", "r_radps"), ("p (roll rate)", "q (pitch rate)", "r (yaw rate)")):
        for name, c in data.items():
            axis.plot(c["t_s"], np.degrees(c[key]), label=name)
        axis.set_ylabel(f"{label} (deg/s)")
        axis.grid(True, alpha=0.3)
    _legend_outside(axes[0], count)
    axes[0].set_title("Body angular rates, FLU axes (cf. paper Fig. 6)", pad=14)
    axes[-1].set_xlabel(TIME_LABEL)
    save(fig, "fig6_rates.png")

    fig, axes = plt.subplots(3, 1, figsize=(9.5, 7), sharex=True)
    _shade(axes, first_run)
    for axis, key, label in zip(axes, ("roll", "pitch", "yaw"),
                                ("roll (deg)", "pitch (deg)", "yaw, ENU (deg from East, CCW)")):
        for name, c in data.items():
            measured, commanded = _angles(c[f"{key}_rad"], c[f"{key}_sp_rad"], unwrap=key == "yaw")
            line, = axis.plot(c["t_s"], measured, label=name)
            axis.plot(c["t_s"], commanded, ":", color=line.get_color())
        axis.set_ylabel(label)
        axis.grid(True, alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    handles += [Line2D([], [], color="k"), Line2D([], [], color="k", ls=":")]
    labels += ["measured", "commanded (roll, pitch: (23); yaw: ψ_d)"]
    axes[0].legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                   fontsize="small", ncol=1 if count + 2 <= 14 else 2).set_in_layout(False)
    axes[0].set_title("Attitudes, measured and commanded (cf. paper Fig. 4); yaw unwrapped", pad=14)
    axes[-1].set_xlabel(TIME_LABEL)
    save(fig, "fig4_attitudes.png")

    fig, axis = plt.subplots(figsize=(9.5, 4.5))
    flown: list[np.ndarray] = []
    for name, c in data.items():
        norms = np.linalg.norm(np.column_stack([c["ex_m"], c["ey_m"], c["ez_m"]]), axis=1)
        in_formation = c["phase"] == "formation"
        axis.semilogy(c["t_s"][in_formation], norms[in_formation], label=name)
        flown.append(c["t_s"][in_formation])
    if first_run.reference is not None:
        axis.semilogy(first_run.reference[0], first_run.reference[1], "k--", label="pure simulation max_i ‖e_i‖")
    times = np.concatenate(flown)
    if times.size:  # the formation phase only: the shading of the others would squeeze it
        axis.set_xlim(float(times.min()), float(times.max()))
    _shade(axis, first_run)
    axis.set_xlabel(TIME_LABEL)
    axis.set_ylabel("‖e_i‖ over MAVLink (m)")
    axis.set_title("Formation error (11) during the formation phase", pad=14)
    axis.grid(True, which="both", alpha=0.3)
    _legend_outside(axis, count, 1)
    save(fig, "formation_error.png")

    fig, axis = plt.subplots(figsize=(9.5, 3.5))
    _shade(axis, first_run)
    for name, c in data.items():
        axis.plot(c["t_s"], c["thrust_sp"], label=name)
    axis.set_xlabel(TIME_LABEL)
    axis.set_ylabel("normalized thrust (0..1)")
    axis.set_title("Thrust sent in SET_ATTITUDE_TARGET", pad=14)
    axis.grid(True, alpha=0.3)
    _legend_outside(axis, count)
    save(fig, "thrust.png")
    return written


def _angles(measured_rad: np.ndarray, commanded_rad: np.ndarray, unwrap: bool) -> tuple[np.ndarray, np.ndarray]:
    """Degrees; with ``unwrap``, both continuous (no ±180° jumps) and the command on the same turn."""
    if not unwrap:
        return np.degrees(measured_rad), np.degrees(commanded_rad)
    measured = _unwrap(measured_rad)
    commanded = _unwrap(commanded_rad)
    both = np.isfinite(measured) & np.isfinite(commanded)
    if both.any():
        i = np.flatnonzero(both)[0]
        commanded = commanded + 2 * np.pi * np.round((measured[i] - commanded[i]) / (2 * np.pi))
    return np.degrees(measured), np.degrees(commanded)


def _unwrap(angles_rad: np.ndarray) -> np.ndarray:
    """np.unwrap over the finite samples (nan stays nan)."""
    result = np.array(angles_rad, dtype=float)
    finite = np.isfinite(result)
    result[finite] = np.unwrap(result[finite])
    return result


def plot_run(run_dir: Path) -> list[Path]:
    """Draw one run directory's figures into it (what ``demo`` does after its flight)."""
    return plot_runs([run_dir], run_dir)


def run(args: argparse.Namespace) -> int:
    """Draw the figures and list them."""
    for path in plot_runs(list(args.run_dirs), args.out):
        print(path)
    return 0
