"""The paper's Figures 2–7 (and two more: formation error, observer) from a :class:`PaperRun`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import LogLocator, NullLocator  # noqa: E402

from ftf_offboard.paper.scenario import (  # noqa: E402
    CONVERGENCE_THRESHOLDS_M,
    OBSERVER_THRESHOLD_RADPS2,
    PAPER_OFFSETS_M,
    PaperRun,
)
from ftf_offboard.paper.closed_loop import ClosedLoopResult  # noqa: E402

VEHICLE_COLOURS = ("tab:blue", "tab:orange", "tab:green")
AXIS_NAMES = ("x", "y", "z")
ANGLE_NAMES = ("roll φ", "pitch θ", "yaw ψ")
SCHEME_STYLES = {"fixed_time": ("fixed-time (10)", "o-"), "finite_time": ("finite-time (α1 terms)", "s--"),
                 "linear": ("linear PD (exponents 1)", "^:")}


MAX_PLOTTED_SAMPLES = 2500
"""Time series are thinned to about this many samples per line before drawing (speed only)."""

STACKED_MARGINS = {"left": 0.09, "right": 0.98, "bottom": 0.07, "top": 0.93, "hspace": 0.12}
SINGLE_MARGINS = {"left": 0.1, "right": 0.97, "bottom": 0.11, "top": 0.93}
GRID_MARGINS = {"left": 0.08, "right": 0.98, "bottom": 0.07, "top": 0.93, "hspace": 0.15,
                "wspace": 0.22}
"""Fixed subplot margins (fractions of the figure): ``tight_layout`` would draw every figure
twice to measure its labels, which cost more than the whole simulation."""

LOG_MAJOR_TICKS = 6
"""At most this many labelled decades on a log axis spanning many (no minor ticks there)."""


def _thinned(result: ClosedLoopResult) -> ClosedLoopResult:
    """Every k-th sample of ``result`` so that at most about :data:`MAX_PLOTTED_SAMPLES` remain."""
    stride = max(1, len(result.times) // MAX_PLOTTED_SAMPLES)
    return dataclasses.replace(result, **{
        f.name: getattr(result, f.name)[::stride] for f in dataclasses.fields(result)
        if isinstance(getattr(result, f.name), np.ndarray)})


def _save(figure: Figure, path: Path) -> Path:
    """Write ``figure`` as PNG and close it."""
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def _label(vehicle: int) -> str:
    return f"follower {vehicle + 1}"


def _desired_positions(result: ClosedLoopResult) -> np.ndarray:
    """p_d + Δ_i − mean Δ per vehicle, ``(K, n, 3)``: where objective (5) puts follower i."""
    centred = PAPER_OFFSETS_M - PAPER_OFFSETS_M.mean(axis=0)
    return result.leader_positions[:, None, :] + centred[None, :, :]


def figure_trajectories(result: ClosedLoopResult, path: Path) -> Path:
    """Figure 2: 3D trajectories of the followers and the leader."""
    figure = plt.figure(figsize=(8, 6.5))
    axes = figure.add_subplot(projection="3d")
    axes.plot(*result.leader_positions.T, "k--", linewidth=1.0, label="leader p_d (38)")
    for i in range(result.positions.shape[1]):
        track = result.positions[:, i]
        axes.plot(*track.T, color=VEHICLE_COLOURS[i], label=_label(i))
        axes.scatter(*track[0], color=VEHICLE_COLOURS[i], marker="o", s=30)
        axes.scatter(*track[-1], color=VEHICLE_COLOURS[i], marker="^", s=40)
    last = result.positions[-1]
    triangle = np.vstack([last, last[:1]])
    axes.plot(*triangle.T, color="grey", linewidth=0.8, label=f"formation at t = {result.times[-1]:g} s")
    axes.set_xlabel("x East (m)")
    axes.set_ylabel("y North (m)")
    axes.set_zlabel("z Up (m)")
    axes.set_title("Fig. 2 — 3D trajectories (o start, ^ end)")
    axes.legend(loc="upper left", fontsize=8)
    return _save(figure, path)


def _time_grid(result: ClosedLoopResult, series: np.ndarray, desired: np.ndarray | None,
               names: tuple[str, ...], unit: str, title: str, path: Path) -> Path:
    """Three stacked panels of per-vehicle series ``(K, n, 3)`` against time."""
    figure, panels = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for axis, panel in enumerate(panels):
        for i in range(series.shape[1]):
            panel.plot(result.times, series[:, i, axis], color=VEHICLE_COLOURS[i], label=_label(i))
            if desired is not None:
                panel.plot(result.times, desired[:, i, axis], color=VEHICLE_COLOURS[i],
                           linestyle="--", linewidth=0.9,
                           label=f"{_label(i)} desired" if axis == 0 else None)
        panel.set_ylabel(f"{names[axis]} ({unit})")
        panel.grid(alpha=0.3)
    panels[0].legend(ncol=2 if desired is not None else 3, fontsize=8, loc="upper right")
    panels[-1].set_xlabel("time t (s)")
    figure.suptitle(title)
    figure.subplots_adjust(**STACKED_MARGINS)
    return _save(figure, path)


def figure_positions(result: ClosedLoopResult, path: Path) -> Path:
    """Figure 3: positions against time, with p_d + Δ_i − Δ̄ dashed."""
    return _time_grid(result, result.positions, _desired_positions(result), AXIS_NAMES, "m",
                      "Fig. 3 — positions (dashed: p_d + Δ_i − mean Δ)", path)


def figure_attitudes(result: ClosedLoopResult, path: Path) -> Path:
    """Figure 4: Euler angles against time, degrees, with the commanded ones of (23) dashed."""
    return _time_grid(result, np.degrees(result.euler), np.degrees(result.attitude_desired),
                      ANGLE_NAMES, "deg", "Fig. 4 — attitudes (dashed: commanded by (23))", path)


def figure_velocities(result: ClosedLoopResult, path: Path) -> Path:
    """Figure 5: velocities against time."""
    return _time_grid(result, result.velocities, None, tuple(f"v_{a}" for a in AXIS_NAMES),
                      "m/s", "Fig. 5 — velocities", path)


def figure_rates(result: ClosedLoopResult, path: Path) -> Path:
    """Figure 6: Euler-angle rates against time, deg/s."""
    return _time_grid(result, np.degrees(result.rates), None,
                      tuple(f"d/dt {name}" for name in ANGLE_NAMES), "deg/s",
                      "Fig. 6 — angular rates", path)


def figure_convergence(run: PaperRun, path: Path) -> Path:
    """Figure 7: convergence time against X(0), log axis, one curve per scheme."""
    figure, axes = plt.subplots(figsize=(8, 5.5))
    initial = [row.initial_sum_m for row in run.sweep]
    for scheme in run.setup.sweep_schemes:
        label, style = SCHEME_STYLES[scheme]
        times = [row.convergence_times_s[scheme] for row in run.sweep]
        axes.plot(initial, [np.nan if t is None else t for t in times], style, label=label)
    if run.extension:
        joined = [*run.sweep[-1:], *run.extension]
        times = [row.convergence_times_s.get("fixed_time") for row in joined]
        axes.plot([row.initial_sum_m for row in joined],
                  [np.nan if t is None else t for t in times], "o:", color="tab:blue",
                  markerfacecolor="none", label="fixed-time only, X(0) up to 1e8 m: levels off")
    axes.set_xscale("log")
    axes.set_xlabel("initial error X(0) = Σ_i ‖p_i(0) − p_d(0)‖₁ (m)")
    axes.set_ylabel(f"convergence time to max_i ‖e_i‖ < {run.setup.sweep_threshold_m:g} m (s)")
    axes.set_title("Fig. 7 — convergence time against X(0) (position loop, double integrators)")
    axes.grid(alpha=0.3, which="both")
    axes.legend(loc="lower right")
    figure.subplots_adjust(**SINGLE_MARGINS)
    return _save(figure, path)


def figure_formation_error(run: PaperRun, path: Path) -> Path:
    """max_i ‖e_i‖ against time, log axis, with and without observer, with the thresholds."""
    figure, axes = plt.subplots(figsize=(9, 5))
    for result, label in ((run.with_observer, "with observer (24)"),
                          (run.without_observer, "without observer (d̂' = 0)")):
        axes.semilogy(result.times, result.max_error_norm, label=label)
    for threshold in CONVERGENCE_THRESHOLDS_M:
        axes.axhline(threshold, color="grey", linestyle=":", linewidth=1.0)
        axes.annotate(f"{threshold:g} m", (run.with_observer.times[-1], threshold),
                      textcoords="offset points", xytext=(-40, 3), fontsize=8, color="grey")
    axes.set_xlabel("time t (s)")
    axes.set_ylabel("max_i ‖e_i‖ (m)")
    axes.set_title(f"Fig. 8 — formation error (11) at dt = {run.setup.dt_s:g} s "
                   "(the floor under 1e-3 m shrinks with dt)")
    axes.grid(alpha=0.3, which="both")
    axes.legend()
    figure.subplots_adjust(**SINGLE_MARGINS)
    return _save(figure, path)


def figure_observer(run: PaperRun, path: Path) -> Path:
    """Follower 1's disturbance d/J and its estimate d̂' per axis, and the estimation error."""
    result = run.with_observer
    figure, panels = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for axis, name in enumerate(ANGLE_NAMES):
        truth = result.disturbance_true[:, 0, axis]
        estimate = result.disturbance_estimate[:, 0, axis]
        panels[axis, 0].plot(result.times, truth, "k", label="d/J (Table 1)")
        panels[axis, 0].plot(result.times, estimate, "tab:red", linewidth=0.8, label="d̂' (24)")
        panels[axis, 0].set_ylabel(f"{name} (rad/s²)")
        panels[axis, 1].semilogy(result.times, np.abs(truth - estimate) + 1e-12, "tab:red",
                                 linewidth=0.6)
        panels[axis, 1].axhline(OBSERVER_THRESHOLD_RADPS2, color="grey", linestyle=":")
        panels[axis, 1].yaxis.set_major_locator(LogLocator(numticks=LOG_MAJOR_TICKS))
        panels[axis, 1].yaxis.set_minor_locator(NullLocator())
        panels[axis, 1].set_ylabel("|d/J − d̂'| (rad/s²)")
        for panel in panels[axis]:
            panel.grid(alpha=0.3)
    panels[0, 0].legend(fontsize=8)
    for panel in panels[-1]:
        panel.set_xlabel("time t (s)")
    figure.suptitle("Fig. 9 — disturbance observer (24), follower 1 (dotted: 1e-2 rad/s²)")
    figure.subplots_adjust(**GRID_MARGINS)
    return _save(figure, path)


def write_figures(run: PaperRun, out_dir: Path) -> list[Path]:
    """Draw every figure into ``out_dir``; returns the files written."""
    result = _thinned(run.with_observer)
    thinned_run = dataclasses.replace(run, with_observer=result,
                                      without_observer=_thinned(run.without_observer))
    return [
        figure_trajectories(result, out_dir / "fig2_trajectories.png"),
        figure_positions(result, out_dir / "fig3_positions.png"),
        figure_attitudes(result, out_dir / "fig4_attitudes.png"),
        figure_velocities(result, out_dir / "fig5_velocities.png"),
        figure_rates(result, out_dir / "fig6_rates.png"),
        figure_convergence(thinned_run, out_dir / "fig7_convergence.png"),
        figure_formation_error(thinned_run, out_dir / "fig8_formation_error.png"),
        figure_observer(thinned_run, out_dir / "fig9_observer.png"),
    ]
