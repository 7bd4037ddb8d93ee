"""results.json and results.md of ``ftf-offboard paper``: every parameter and every number."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ftf_offboard import __version__
from ftf_offboard.paper.scenario import (
    OBSERVER_THRESHOLD_RADPS2,
    OPEN_CHOICES,
    PAPER_GRAPH,
    PAPER_INITIAL_POSITIONS_M,
    PAPER_OFFSETS_M,
    PaperRun,
    closed_loop_summary,
    literal_summary,
    observer_summary,
    paper_initial_error_sum,
    sweep_ratio,
)


def _plain(value: object) -> object:
    """``value`` with numpy arrays/scalars and tuples turned into JSON types, and non-finite
    numbers (a diverged run's) into ``None`` so that the file stays strict JSON."""
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _gains(obj: object) -> dict[str, object]:
    """A frozen dataclass's fields (and its derived exponents) as plain values."""
    fields = {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}  # type: ignore[arg-type]
    for derived in ("alpha2", "alpha2_prime", "beta2", "beta2_prime"):
        if hasattr(obj, derived):
            fields[derived] = getattr(obj, derived)
    return fields


def results_dict(run: PaperRun) -> dict[str, Any]:
    """Everything results.json holds."""
    setup = run.setup
    leader = setup.leader
    limits = setup.limits
    results: dict[str, Any] = _plain({  # type: ignore[assignment]
        "ftf_offboard_version": __version__,
        "scenario": {
            "followers": PAPER_GRAPH.n,
            "graph": {"edges": [[int(i) + 1, int(j) + 1, float(w)] for i, j, w in
                                zip(PAPER_GRAPH.edges_i, PAPER_GRAPH.edges_j, PAPER_GRAPH.weights)],
                      "pins_b": PAPER_GRAPH.pins},
            "offsets_m_(37)": PAPER_OFFSETS_M,
            "initial_positions_m_(39)": PAPER_INITIAL_POSITIONS_M,
            "initial_error_sum_X0_m": paper_initial_error_sum(setup),
            "leader_(38)": {"center": leader.center, "radius_m": leader.radius_m,
                            "angular_rate_rad_s": leader.angular_rate_rad_s,
                            "phase_rad": leader.phase_rad,
                            "reads_as": "p_d = (5 sin 0.2t, 5 cos 0.2t, 5)"},
            "disturbance_Nm_(Table 1)": ["0.003 sin(0.8t + 5)", "0.002 cos(1.5t + 3)",
                                         "0.005 sin(0.5t + 2)"],
        },
        "parameters": {
            "model_(Table 1)": _gains(setup.params),
            "consensus_(10)": _gains(setup.consensus),
            "attitude_(27)": _gains(setup.attitude),
            "observer_(24)": _gains(setup.observer),
            "differentiator_tc_s_(30)": setup.differentiator_tc_s,
            "scheme": setup.scheme,
            "yaw_rad": setup.yaw_rad,
            "duration_s": setup.duration_s,
            "dt_s": setup.dt_s,
            "limits": {"max_tilt_deg": math.degrees(limits.max_tilt_rad),
                       "max_tilt_rad": limits.max_tilt_rad,
                       "max_accel_mps2 (ceiling on |μ + g e_z| = T/m)": limits.max_accel_mps2,
                       "min_vertical_accel_mps2 (floor on μ_z + g)":
                           limits.min_vertical_accel_mps2,
                       "applied": "to μ of (10), before (23)"},
        },
        "open_choices": OPEN_CHOICES,
        "closed_loop_with_observer": closed_loop_summary(run.with_observer),
        "closed_loop_without_observer": closed_loop_summary(run.without_observer),
        "closed_loop_without_limits": literal_summary(run.without_limits, setup.params.g),
        "observer": {"threshold_radps2": OBSERVER_THRESHOLD_RADPS2,
                     "initial_estimate": "d̂'(0) = 0, ω̂(0) = ω(0)",
                     "axes": observer_summary(run.with_observer, setup)},
        "figure7": {
            "dynamics": "double integrators p̈_i = μ_i (Theorem 1 as stated): position loop only, "
                        "no attitude loop, no limits, no disturbance",
            "initial_positions": "p_d(0) + s·((39) − p_d(0)), s chosen so X(0) takes each value",
            "threshold_m": setup.sweep_threshold_m,
            "dt_s": setup.sweep_dt_s,
            "duration_s": setup.sweep_duration_s,
            "rows": [{"X0_m": row.initial_sum_m, **{f"{k}_s": v for k, v in
                                                   row.convergence_times_s.items()},
                      "ratio_finite_over_fixed": sweep_ratio(row)} for row in run.sweep],
            "fixed_time_extension": [{"X0_m": row.initial_sum_m,
                                      "fixed_time_s": row.convergence_times_s["fixed_time"]}
                                     for row in run.extension],
        },
        "step_study": None if run.double_step is None else [
            {"dt_s": setup.dt_s, **closed_loop_summary(run.with_observer)},
            {"dt_s": 2 * setup.dt_s, **closed_loop_summary(run.double_step)}],
        "wall_time_s": run.wall_time_s,
    })
    return results


def _seconds(value: object) -> str:
    return "not reached" if value is None else f"{float(value):.3f} s"  # type: ignore[arg-type]


def results_markdown(results: dict[str, Any]) -> str:
    """results.md: the numbers of :func:`results_dict` as tables."""
    parameters = results["parameters"]
    with_obs = results["closed_loop_with_observer"]
    without = results["closed_loop_without_observer"]
    literal = results["closed_loop_without_limits"]
    limits = parameters["limits"]
    lines = [
        "# Section 4 reproduced",
        "",
        f"ftf-offboard {results['ftf_offboard_version']}: 3 followers, path graph 1–2–3 with "
        "b1 = 1, triangle (37), leader (38), initial positions (39), Table 1, the paper's gains. "
        f"Step {parameters['dt_s']:g} s, duration {parameters['duration_s']:g} s, "
        f"scheme {parameters['scheme']}.",
        "",
        "## Formation error max_i ‖e_i‖",
        "",
        "| | with observer | without observer |",
        "| --- | --- | --- |",
    ]
    for threshold in with_obs["convergence_time_s"]:
        lines.append(f"| stays below {threshold} m from | "
                     f"{_seconds(with_obs['convergence_time_s'][threshold])} | "
                     f"{_seconds(without['convergence_time_s'][threshold])} |")
    lines += [
        f"| steady-state max over the last 5 s | {with_obs['steady_state_max_error_m']:.3g} m | "
        f"{without['steady_state_max_error_m']:.3g} m |",
        f"| at t = 0 | {with_obs['max_error_at_start_m']:.3g} m | "
        f"{without['max_error_at_start_m']:.3g} m |",
        "",
        "## Without limits (the paper's literal loop)",
        "",
        f"μ_z + g ≤ 0 first at t = {_seconds(literal['first_time_mu_z_plus_g_not_positive_s'])}, "
        f"|pitch| up to {literal['max_abs_pitch_deg']:.0f}°, max_i ‖e_i‖ = "
        f"{literal['max_error_m_at_1s']:.3g} m at 1 s; diverged (non-finite state) at "
        f"{_seconds(literal['diverged_at_s'])}.",
        "",
        "## Observer (24): |d/J − d̂'| < "
        f"{results['observer']['threshold_radps2']:g} rad/s² on every follower",
        "",
        "| axis | L2 (rad/s³) | bound (25) | stays below from | steady-state max (rad/s²) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for row in results["observer"]["axes"]:
        lines.append(f"| {row['axis']} | {row['disturbance_rate_bound_radps3']:.3f} | "
                     f"{row['bound_25_s']:.3f} s | {_seconds(row['convergence_time_s'])} | "
                     f"{row['steady_state_max_error_radps2']:.2g} |")
    figure7 = results["figure7"]
    schemes = [key[:-2] for key in figure7["rows"][0] if key.endswith("_s")]
    lines += [
        "",
        f"## Figure 7: convergence time to max_i ‖e_i‖ < {figure7['threshold_m']:g} m",
        "",
        f"On {figure7['dynamics']}; step {figure7['dt_s']:g} s.",
        "",
        "| X(0) (m) | " + " | ".join(schemes) + " | finite / fixed |",
        "| --- | " + " | ".join("---" for _ in schemes) + " | --- |",
    ]
    for row in figure7["rows"]:
        ratio = row["ratio_finite_over_fixed"]
        lines.append(f"| {row['X0_m']:.4g} | "
                     + " | ".join(_seconds(row[f"{s}_s"]) for s in schemes)
                     + f" | {'—' if ratio is None else f'{ratio:.2f}'} |")
    if results["step_study"]:
        lines += ["", "## Step study: the error floor against the step", "",
                  "| dt | stays < 1e-2 m from | stays < 1e-3 m from | steady-state max |",
                  "| --- | --- | --- | --- |"]
        lines += [f"| {row['dt_s']:g} s | {_seconds(row['convergence_time_s']['0.01'])} | "
                  f"{_seconds(row['convergence_time_s']['0.001'])} | "
                  f"{row['steady_state_max_error_m']:.3g} m |" for row in results["step_study"]]
    if figure7["fixed_time_extension"]:
        lines += ["", "Fixed-time law alone, larger X(0): "
                  + ", ".join(f"{row['X0_m']:.0e} m → {_seconds(row['fixed_time_s'])}"
                              for row in figure7["fixed_time_extension"]) + "."]
    lines += ["", "## Limits (applied to μ before (23))", "",
              f"- tilt ≤ {limits['max_tilt_deg']:.1f}°",
              f"- |μ + g e_z| ≤ {limits['max_accel_mps2 (ceiling on |μ + g e_z| = T/m)']:.2f} m/s²",
              f"- μ_z + g ≥ {limits['min_vertical_accel_mps2 (floor on μ_z + g)']:.3f} m/s²",
              "", "## Choices where the paper is silent", ""]
    lines += [f"- **{name}**: {reason}" for name, reason in results["open_choices"].items()]
    lines += ["", f"Wall time: {results['wall_time_s']:.1f} s.", ""]
    return "\n".join(lines)


def write_results(run: PaperRun, out_dir: Path) -> list[Path]:
    """Write results.json and results.md into ``out_dir``; returns both paths."""
    results = results_dict(run)
    json_path = out_dir / "results.json"
    json_path.write_text(json.dumps(results, indent=2, ensure_ascii=False, allow_nan=False) + "\n",
                         encoding="utf-8")
    markdown_path = out_dir / "results.md"
    markdown_path.write_text(results_markdown(results), encoding="utf-8")
    return [json_path, markdown_path]
