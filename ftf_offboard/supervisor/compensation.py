"""Per-vehicle state of the inner-loop compensation: the lag model, the predictor and the
translational fixed-time disturbance observer.

Each tick, for every commanded vehicle, :class:`InnerLoopCompensator`

1. advances the model of the achieved acceleration a (a first-order lag of the acceleration
   commanded one dead time earlier, :func:`~ftf_offboard.laws.inner_loop.lagged_acceleration_step`,
   less the airframe's linear drag k·v);
2. advances the paper's fixed-time disturbance observer (24), here on the translational axes:
   the measured velocity v plays ω, the modelled acceleration a plays the control's
   acceleration, and d̂ estimates what (2) adds that the command does not explain (a hover-thrust
   error, drag, wind, a model error of the lag): dv̂/dt = a + d̂ + ρ1 sig^½(v − v̂) + ρ2 sig^α(v − v̂),
   dd̂/dt = ρ3 sign(v − v̂);
3. gives the state carried ahead with a + d̂, each axis by its own horizon (dead time plus
   that axis's lag, :func:`~ftf_offboard.laws.inner_loop.predict_state`), on which (10) is
   evaluated against the leader at the same future times; and d̂, which the tick subtracts from μ before the limits, as (27)
   subtracts its own observer's estimate.

Before all that, the measured velocity is made consistent with the measured position
(:class:`VelocityBias`): PX4's EKF2 reports velocities that disagree with the derivative of its
own positions by up to ≈ 0.5 m/s for seconds at a time (measured on PX4 v1.16 SIH, where a
hover "moving" west at 0.4 m/s drifted east at 0.2 m/s). A PD law trusting that velocity holds
a position error of kd/kp times the bias, and the paper's law does the same; the formation is
judged on positions, so velocities are corrected by their mean disagreement with the positions
over a short window (``[control.inner_loop] velocity_window_s``, 0.25 s for PX4): the slope of
the positions over the window, plus what the reported velocity adds faster than the window (a
complementary filter crossing over at about 1/window). On real PX4 SIH a 1 s window left the
formation 0.15 m (mean of the worst vehicle over the last 30 s), 0.25 s left 0.077 m.

The observer only runs while a vehicle is clear of the ground (its reaction force is no
disturbance to cancel), and |d̂| is capped per axis, so no telemetry, however wrong, makes the
cancellation steer a vehicle by more than that cap.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ftf_offboard.laws import ObserverGains, observer_step
from ftf_offboard.laws.inner_loop import InnerLoopModel, lagged_acceleration_step, predict_state

AIRBORNE_HEIGHT_M = 0.5
"""The observer runs for a vehicle only this far above where it started the takeoff, m."""
MAX_VELOCITY_BIAS_MPS = 1.0
"""Cap on each axis of the velocity correction, m/s."""


class VelocityBias:
    """Per-vehicle bias of the reported velocity against the reported positions.

    Over the last window of samples, b = Δp/Δt − (∫v dt)/Δt (the trapezoid rule on the sample
    times): zero when velocity and position agree, whatever the vehicle does; the velocity the
    law uses is v + b. A window shorter than half its nominal length (just after a start or a
    gap) keeps the previous b. A window of 0 s corrects nothing (b = 0).
    """

    def __init__(self, count: int, period_s: float, window_s: float) -> None:
        self.enabled = window_s > 0.0
        self._length = max(2, int(round(window_s / period_s)))
        self._min_span_s = 0.5 * window_s
        self._times = np.full((self._length, count), np.nan)
        self._positions = np.zeros((self._length, count, 3))
        self._integrals = np.zeros((self._length, count, 3))
        self._last_velocity = np.zeros((count, 3))
        self._index = -1
        self.bias = np.zeros((count, 3))

    def update(self, sample_times_s: np.ndarray, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """Record this tick's latest samples (``(n,)`` sample times, ``(n, 3)`` ENU positions
        and velocities) and return the corrected velocities v + b."""
        if not self.enabled:
            return velocities
        previous = self._index % self._length
        self._index += 1
        current = self._index % self._length
        valid = np.isfinite(sample_times_s) & np.isfinite(positions).all(axis=1) & np.isfinite(velocities).all(axis=1)
        last_time = self._times[previous]
        step = np.where(valid & np.isfinite(last_time), sample_times_s - last_time, 0.0)
        step = np.maximum(step, 0.0)
        integral = self._integrals[previous] + step[:, None] * 0.5 * (velocities + self._last_velocity)
        self._times[current] = np.where(valid, sample_times_s, np.nan)
        self._positions[current] = np.where(valid[:, None], positions, 0.0)
        self._integrals[current] = np.where(valid[:, None], integral, 0.0)
        self._last_velocity = np.where(valid[:, None], velocities, self._last_velocity)
        oldest = (self._index + 1) % self._length
        span = self._times[current] - self._times[oldest]
        usable = np.isfinite(span) & (span >= self._min_span_s)
        if usable.any():
            change = (self._positions[current, usable] - self._positions[oldest, usable]
                      - (self._integrals[current, usable] - self._integrals[oldest, usable]))
            self.bias[usable] = np.clip(change / span[usable, None], -MAX_VELOCITY_BIAS_MPS, MAX_VELOCITY_BIAS_MPS)
        self.bias[~valid] = 0.0
        return velocities + self.bias


@dataclass(frozen=True)
class Compensation:
    """What the law needs from the compensator this tick, rows = the plan's vehicles.

    Attributes:
        leads_s: ``(3,)`` how far ahead each axis was predicted (and the leader must be
            sampled), s; zeros without prediction.
        disturbance: ``(n, 3)`` d̂ to subtract from μ, m/s².
    """

    leads_s: np.ndarray
    disturbance: np.ndarray

    @property
    def lead_s(self) -> float:
        """The horizontal (longest) lead, s: neighbours heard over the bus are carried forward
        by it."""
        return float(self.leads_s.max())


class InnerLoopCompensator:
    """Lag model, predictor and disturbance observer for ``count`` vehicles (indexed as the fleet).

    Args:
        count: fleet size.
        model: the autopilot's inner loop (dead time, lags).
        observer: gains of the translational observer (24), or None to estimate nothing.
        max_disturbance_mps2: cap on each axis of d̂, m/s².
        predict: False evaluates (10) on the measured state (the lag model still runs).
    """

    def __init__(self, count: int, model: InnerLoopModel, observer: ObserverGains | None,
                 max_disturbance_mps2: float, predict: bool = True) -> None:
        self.model = model
        self.observer = observer
        self.max_disturbance_mps2 = max_disturbance_mps2
        self.leads_s = model.horizons_s if predict else np.zeros(3)
        self._accel = np.zeros((count, 3))
        self._velocity_estimate = np.zeros((count, 3))
        self._disturbance = np.zeros((count, 3))
        self._ground_z = np.full(count, np.inf)
        self._drag = np.zeros((count, 3))
        self._commands: deque[tuple[float, np.ndarray]] = deque()
        self._latest_command = np.zeros((count, 3))
        self._time_s: float | None = None

    def start(self, vehicles: np.ndarray, velocities: np.ndarray, heights: np.ndarray) -> None:
        """Reset ``vehicles``' rows as their takeoff begins: no acceleration, no disturbance,
        v̂ = v, and the heights (ENU z, m) above which they count as airborne."""
        self._accel[vehicles] = 0.0
        self._drag[vehicles] = 0.0
        self._latest_command[vehicles] = 0.0
        self._disturbance[vehicles] = 0.0
        self._velocity_estimate[vehicles] = velocities
        self._ground_z[vehicles] = heights

    def advance(self, now_s: float, velocities: np.ndarray, heights: np.ndarray) -> None:
        """Bring the lag model and the observer of every vehicle to ``now_s`` from the fleet's
        ``(n, 3)`` velocities and ``(n,)`` heights (rows with non-finite telemetry keep theirs)."""
        if self._time_s is None:
            self._time_s = now_s
            return
        if now_s <= self._time_s:
            return
        dt = now_s - self._time_s
        self._time_s = now_s
        command = self._command_in_effect(now_s)
        self._accel = lagged_acceleration_step(self._accel, command, dt, self.model.time_constants_s)
        valid = np.isfinite(velocities).all(axis=1) & np.isfinite(heights)
        self._drag[valid] = self.model.drag_per_s * velocities[valid]
        if self.observer is None:
            return
        airborne = valid & (heights > self._ground_z + AIRBORNE_HEIGHT_M)
        estimate, disturbance = observer_step(velocities[airborne], self._velocity_estimate[airborne],
                                              self._disturbance[airborne],
                                              self._accel[airborne] - self._drag[airborne],
                                              self.observer, dt)
        self._velocity_estimate[airborne] = estimate
        self._disturbance[airborne] = np.clip(disturbance, -self.max_disturbance_mps2,
                                              self.max_disturbance_mps2)
        grounded = valid & ~airborne
        self._velocity_estimate[grounded] = velocities[grounded]

    def _command_in_effect(self, now_s: float) -> np.ndarray:
        """The acceleration commanded one dead time before ``now_s`` (the latest one sent by
        then), for every vehicle, each axis after its own dead time."""
        cutoffs = now_s - self.model.delays_s
        earliest_cutoff = cutoffs.min()
        while self._commands and self._commands[0][0] <= earliest_cutoff:
            self._latest_command = self._commands.popleft()[1]
        in_effect = self._latest_command
        for sent_s, command in self._commands:
            arrived = sent_s <= cutoffs
            if not arrived.any():
                break
            in_effect = np.where(arrived, command, in_effect)
        return in_effect

    def compensation(self, vehicles: np.ndarray, leader_velocity: np.ndarray) -> Compensation:
        """The leads, and the acceleration ``vehicles`` will get that the law does not command:
        d̂ − k·ṗ_d, with ``leader_velocity`` ṗ_d ``(3,)`` m/s at the predicted time."""
        drag = self.model.drag_per_s * np.asarray(leader_velocity, dtype=float)
        return Compensation(self.leads_s.copy(), self._disturbance[vehicles] - drag)

    def predict(self, vehicles: np.ndarray, positions: np.ndarray,
                velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``vehicles``' positions and velocities ``leads_s`` ahead with the modelled acceleration,
        less drag, plus d̂ (rows as ``positions``, ``(len(vehicles), 3)``)."""
        accel = self._accel[vehicles] - self._drag[vehicles] + self._disturbance[vehicles]
        return predict_state(positions, velocities, accel, self.leads_s)

    def command(self, now_s: float, vehicles: np.ndarray, accelerations: np.ndarray) -> None:
        """Record the accelerations sent at ``now_s`` to ``vehicles`` (after the limits); the
        others are commanded nothing from now on (zero: level attitude at hover thrust)."""
        command = np.zeros_like(self._accel)
        command[vehicles] = np.nan_to_num(accelerations)
        self._commands.append((now_s, command))

    def disturbance_capped(self, vehicles: np.ndarray) -> np.ndarray:
        """``(len(vehicles),)`` True where d̂ sits at its cap on some axis (never without an
        observer)."""
        if self.observer is None:
            return np.zeros(len(vehicles), dtype=bool)
        return (np.abs(self._disturbance[vehicles]) >= self.max_disturbance_mps2 * (1.0 - 1e-9)).any(axis=1)

    def achieved_acceleration(self) -> np.ndarray:
        """``(n, 3)`` the acceleration every vehicle is modelled to have now: the lagged command,
        less drag, plus d̂ (what :meth:`predict` carries the state ahead with), ENU m/s²."""
        return self._accel - self._drag + self._disturbance

    def disturbance_estimate(self) -> np.ndarray:
        """``(n, 3)`` current d̂ of every vehicle, ENU m/s²."""
        return self._disturbance.copy()
