"""Leader trajectories p_d(t) with exact analytic ṗ_d and p̈_d (the virtual leader of (10)).

Every trajectory is a frozen dataclass with

- ``sample(t) -> (position, velocity, acceleration)``: three float64 arrays of shape (3,),
  world ENU metres, m/s and m/s²;
- ``duration_s``: seconds after which the trajectory ends, ``None`` for unbounded.

Time runs from ``t = 0``. Before 0 a trajectory holds its start point at rest; after
``duration_s`` it holds its final point at rest (zero velocity and acceleration). Each one has
bounded p_d, ṗ_d and p̈_d, as Assumption 1 of the paper requires. Constructors raise
:class:`ValueError` on bad parameters; :mod:`ftf_offboard.config` validates the TOML first so
that a person sees the field name.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

Vector3 = tuple[float, float, float]
Sample = tuple[np.ndarray, np.ndarray, np.ndarray]

#: Peak of the quintic time scaling's first derivative s'(τ) = 30τ²(1−τ)², reached at τ = 1/2.
_QUINTIC_PEAK_RATE = 15.0 / 8.0


class Trajectory(Protocol):
    """What the consensus law needs from a leader: p_d, ṗ_d, p̈_d at a time, and an end."""

    @property
    def duration_s(self) -> float | None:
        """Seconds after which the trajectory holds its final point; None when unbounded."""
        ...

    def sample(self, t: float) -> Sample:
        """Position, velocity and acceleration at time ``t`` seconds."""
        ...


def _vector3(name: str, value: Sequence[float]) -> Vector3:
    """``value`` as a tuple of three finite floats, or a ValueError naming ``name``."""
    items = tuple(float(v) for v in value)
    if len(items) != 3 or not all(math.isfinite(v) for v in items):
        raise ValueError(f"{name} must be three finite numbers, got {value!r}")
    return items  # type: ignore[return-value]


def _check_periodic(size_m: float, size_name: str, angular_rate_rad_s: float, phase_rad: float) -> None:
    """A periodic curve's size, rate and phase are finite, and so is its peak acceleration
    (size·ω², up to twice that for the lemniscate): a rate like 1e154 rad/s would overflow."""
    if not (math.isfinite(size_m) and size_m > 0.0):
        raise ValueError(f"{size_name} must be > 0, got {size_m!r}")
    if not (math.isfinite(angular_rate_rad_s) and math.isfinite(phase_rad)):
        raise ValueError("angular_rate_rad_s and phase_rad must be finite")
    if not math.isfinite(2.0 * size_m * angular_rate_rad_s * angular_rate_rad_s):
        raise ValueError(f"{size_name} {size_m!r} at {angular_rate_rad_s!r} rad/s gives an infinite acceleration")


def _check_duration(duration_s: float | None) -> None:
    """Raise ValueError unless ``duration_s`` is None or a finite number > 0."""
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s must be > 0 seconds or None, got {duration_s!r}")


def _at_rest(position: np.ndarray) -> Sample:
    """``position`` with zero velocity and zero acceleration."""
    return position, np.zeros(3), np.zeros(3)


@dataclass(frozen=True)
class HoldTrajectory:
    """Stay at ``position``: p_d constant, ṗ_d = p̈_d = 0."""

    position: Vector3
    duration_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vector3("position", self.position))
        _check_duration(self.duration_s)

    def sample(self, t: float) -> Sample:
        """The held position at rest, whatever ``t``."""
        return _at_rest(np.array(self.position))


@dataclass(frozen=True)
class LineTrajectory:
    """Constant velocity from ``start``: p_d = start + v·t for 0 ≤ t ≤ duration_s."""

    start: Vector3
    velocity: Vector3
    duration_s: float | None

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _vector3("start", self.start))
        object.__setattr__(self, "velocity", _vector3("velocity", self.velocity))
        _check_duration(self.duration_s)

    def sample(self, t: float) -> Sample:
        """Position on the line; at rest before 0 and after ``duration_s``."""
        start = np.array(self.start)
        if t < 0.0:
            return _at_rest(start)
        velocity = np.array(self.velocity)
        if self.duration_s is not None and t >= self.duration_s:
            return _at_rest(start + velocity * self.duration_s)
        return start + velocity * t, velocity, np.zeros(3)


def _periodic_time(t: float, duration_s: float | None) -> float | None:
    """The time to evaluate a periodic curve at, or None when it holds its start (t < 0)."""
    if t < 0.0:
        return None
    return t if duration_s is None else min(t, duration_s)


@dataclass(frozen=True)
class CircleTrajectory:
    """Horizontal circle: p_d = center + R (cos(ωt+φ), sin(ωt+φ), 0).

    ω > 0 turns counter-clockwise seen from above (ENU). The paper's leader (38),
    p_d = (5 sin 0.2t, 5 cos 0.2t, 5), is center (0, 0, 5), R = 5, ω = −0.2, φ = π/2:
    see :func:`paper_leader`.
    """

    center: Vector3
    radius_m: float
    angular_rate_rad_s: float
    phase_rad: float = 0.0
    duration_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector3("center", self.center))
        _check_periodic(self.radius_m, "radius_m", self.angular_rate_rad_s, self.phase_rad)
        _check_duration(self.duration_s)

    def sample(self, t: float) -> Sample:
        """Point on the circle; its start point at rest before 0, its end point after."""
        tau = _periodic_time(t, self.duration_s)
        angle = self.angular_rate_rad_s * (0.0 if tau is None else tau) + self.phase_rad
        radial = np.array([math.cos(angle), math.sin(angle), 0.0])
        position = np.array(self.center) + self.radius_m * radial
        if tau is None or tau == self.duration_s:
            return _at_rest(position)
        tangent = np.array([-math.sin(angle), math.cos(angle), 0.0])
        omega = self.angular_rate_rad_s
        velocity = self.radius_m * omega * tangent
        acceleration = -self.radius_m * omega**2 * radial
        return position, velocity, acceleration


@dataclass(frozen=True)
class LemniscateTrajectory:
    """Horizontal figure eight, the lemniscate of **Gerono**, with s = ωt + φ:

    p_d = center + (a sin s, (a/2) sin 2s, 0)

    ``half_width_m`` is a: the curve spans ±a along x (East) and ±a/2 along y (North), and
    passes through the center at s = 0 and s = π. One loop takes 2π/|ω| seconds.
    """

    center: Vector3
    half_width_m: float
    angular_rate_rad_s: float
    phase_rad: float = 0.0
    duration_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector3("center", self.center))
        _check_periodic(self.half_width_m, "half_width_m", self.angular_rate_rad_s, self.phase_rad)
        _check_duration(self.duration_s)

    def sample(self, t: float) -> Sample:
        """Point on the figure eight; at rest before 0 and after ``duration_s``."""
        tau = _periodic_time(t, self.duration_s)
        s = self.angular_rate_rad_s * (0.0 if tau is None else tau) + self.phase_rad
        a, w = self.half_width_m, self.angular_rate_rad_s
        position = np.array(self.center) + np.array([a * math.sin(s), 0.5 * a * math.sin(2 * s), 0.0])
        if tau is None or tau == self.duration_s:
            return _at_rest(position)
        velocity = np.array([a * w * math.cos(s), a * w * math.cos(2 * s), 0.0])
        acceleration = np.array([-a * w**2 * math.sin(s), -2 * a * w**2 * math.sin(2 * s), 0.0])
        return position, velocity, acceleration


def _quintic(tau: float) -> tuple[float, float, float]:
    """Rest-to-rest time scaling s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on [0, 1] and its two derivatives."""
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, ds, dds


@dataclass(frozen=True)
class WaypointTrajectory:
    """Straight segments through ``points``, stopping at each, with a quintic time scaling.

    On the segment from P_k to P_(k+1) of length L and duration T, p_d = P_k + s(τ)(P_(k+1) − P_k)
    with τ = (t − t_k)/T and s(τ) = 10τ³ − 15τ⁴ + 6τ⁵: velocity and acceleration are continuous
    and zero at every waypoint. T = (15/8)·L/speed_mps, so the peak speed on every segment is
    exactly ``speed_mps``; the peak acceleration is (10/√3)·L/T² = (10/√3)(8/15)²·speed²/L.
    Consecutive equal points are a pause of zero length and are dropped. ``duration_s`` is the
    sum of the segment durations.
    """

    points: tuple[Vector3, ...]
    speed_mps: float
    duration_s: float = field(init=False)
    _segment_starts_s: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        points = tuple(_vector3(f"points[{k}]", p) for k, p in enumerate(self.points))
        if len(points) < 2:
            raise ValueError(f"points must hold at least 2 waypoints, got {len(points)}")
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0.0):
            raise ValueError(f"speed_mps must be > 0, got {self.speed_mps!r}")
        distinct = [points[0]] + [b for a, b in zip(points, points[1:]) if a != b]
        if len(distinct) < 2:
            raise ValueError("points must not all be the same point")
        starts = [0.0]
        for a, b in zip(distinct, distinct[1:]):
            length = math.dist(a, b)
            starts.append(starts[-1] + _QUINTIC_PEAK_RATE * length / self.speed_mps)
        object.__setattr__(self, "points", tuple(distinct))
        object.__setattr__(self, "_segment_starts_s", tuple(starts))
        object.__setattr__(self, "duration_s", starts[-1])

    def sample(self, t: float) -> Sample:
        """Point on the path; at rest on the first point before 0 and the last after the end."""
        if t <= 0.0:
            return _at_rest(np.array(self.points[0]))
        if t >= self.duration_s:
            return _at_rest(np.array(self.points[-1]))
        starts = self._segment_starts_s
        k = int(np.searchsorted(starts, t, side="right")) - 1
        segment_s = starts[k + 1] - starts[k]
        a, b = np.array(self.points[k]), np.array(self.points[k + 1])
        s, ds, dds = _quintic((t - starts[k]) / segment_s)
        chord = b - a
        return a + s * chord, chord * ds / segment_s, chord * dds / segment_s**2


def ramp_rate(u: float) -> tuple[float, float, float]:
    """The time warp's rate r(u) = 10u³ − 15u⁴ + 6u⁵ on u ∈ [0, 1] (0 → 1 with zero slope and
    curvature at both ends), its integral R(u) = ∫₀ᵘ r and its derivative r'(u)."""
    u = min(max(u, 0.0), 1.0)
    rate = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    integral = u**4 * (2.5 - 3.0 * u + u**2)
    slope = 30.0 * u**2 * (1.0 - u) ** 2
    return rate, integral, slope


@dataclass(frozen=True)
class RampedTrajectory:
    """``inner`` flown on a warped clock s(t) that starts and stops at rest, smoothly.

    p_d(t) = p_inner(s(t)), ṗ_d = ṗ_inner(s)·ṡ, p̈_d = p̈_inner(s)·ṡ² + ṗ_inner(s)·s̈, with
    ṡ(t) = r(t/T) rising from 0 to 1 over the first ``ramp_s`` = T seconds (r the quintic of
    :func:`ramp_rate`), 1 in between, and falling back to 0 over the last T seconds before
    ``end_s``. The path is the inner one; only the speed along it ramps. ṡ, s̈ and the jerk's
    factor s⃛ are continuous and bounded (|s̈| ≤ 15/(8T), |s⃛| ≤ 10/(√3 T²)), so a leader of speed
    v starts with acceleration at most 15v/(8T) and no velocity step. Over a ramp the inner
    clock advances T/2; ``end_s`` shorter than 2T shortens both ramps to end_s/2. ``end_s``
    None: unbounded, only the start ramps. ``ramp_start`` False: the start at full speed (as
    the paper's leader (38)), only the stop ramps (``end_s`` shorter than T shortens it to
    end_s). ``ramp_s`` 0: no ramp, the inner clock stopped at ``end_s`` (a velocity step).
    """

    inner: Trajectory
    ramp_s: float
    end_s: float | None = None
    ramp_start: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ramp_s) and self.ramp_s >= 0.0):
            raise ValueError(f"ramp_s must be >= 0 seconds, got {self.ramp_s!r}")
        if self.ramp_s == 0.0 and self.end_s is None:
            raise ValueError("a trajectory without a ramp needs an end_s")
        _check_duration(self.end_s)

    @property
    def duration_s(self) -> float | None:
        """The warped end: at rest from ``end_s`` on."""
        return self.end_s

    @property
    def stop_start_s(self) -> float | None:
        """When the ramp down to rest begins, s (None: unbounded)."""
        return None if self.end_s is None else self.end_s - self._ramp()

    def _ramp(self) -> float:
        if self.end_s is None:
            return self.ramp_s
        return min(self.ramp_s, 0.5 * self.end_s if self.ramp_start else self.end_s)

    def warp(self, t: float) -> tuple[float, float, float]:
        """s(t), ṡ(t), s̈(t): the inner clock, its rate and the rate's derivative."""
        ramp = self._ramp()
        if ramp == 0.0:
            assert self.end_s is not None
            return (t, 1.0, 0.0) if t < self.end_s else (self.end_s, 0.0, 0.0)
        lead = ramp if self.ramp_start else 0.0
        """Length of the start ramp, s; the inner clock advances half of it over the ramp."""
        if self.ramp_start and t <= 0.0:
            return 0.0, 0.0, 0.0
        if t < lead:
            rate, integral, slope = ramp_rate(t / ramp)
            return ramp * integral, rate, slope / ramp
        if self.end_s is None or t <= self.end_s - ramp:
            return 0.5 * lead + (t - lead), 1.0, 0.0
        inner_end = 0.5 * lead + (self.end_s - ramp - lead) + 0.5 * ramp
        if t >= self.end_s:
            return inner_end, 0.0, 0.0
        u = (self.end_s - t) / ramp
        rate, integral, slope = ramp_rate(u)
        return inner_end - ramp * integral, rate, -slope / ramp

    def sample(self, t: float) -> Sample:
        """The inner trajectory at s(t), its derivatives by the chain rule."""
        s, rate, rate_change = self.warp(t)
        position, velocity, acceleration = self.inner.sample(s)
        return position, velocity * rate, acceleration * rate * rate + velocity * rate_change


def ramped(trajectory: Trajectory, ramp_s: float, end_s: float | None, ramp_start: bool = True) -> Trajectory:
    """``trajectory`` started and stopped at rest over ``ramp_s`` seconds, at rest from ``end_s``
    (None: the trajectory's own end, warped: duration + ramp_s). A hold is returned as it is,
    and so are waypoints (already rest to rest, quintic) unless ``end_s`` cuts them short; with
    ``ramp_s`` 0 only an ``end_s`` before the trajectory's own end stops it (with a step).
    ``ramp_start`` False: only the stop ramps."""
    own_end = trajectory.duration_s
    cut_short = end_s is not None and (own_end is None or end_s < own_end)
    if isinstance(trajectory, HoldTrajectory) or (isinstance(trajectory, WaypointTrajectory) and not cut_short):
        return trajectory
    if ramp_s == 0.0 and not cut_short:
        return trajectory
    if own_end is not None and not cut_short:
        end_s = own_end + (ramp_s if ramp_start else 0.5 * ramp_s)
    return RampedTrajectory(trajectory, ramp_s, end_s, ramp_start)


def cruise_end_s(trajectory: Trajectory, duration_s: float | None) -> float | None:
    """When a flight of ``duration_s`` on ``trajectory`` starts slowing to rest: the ramp down of
    a :class:`RampedTrajectory`, else the end (None: never)."""
    stop = trajectory.stop_start_s if isinstance(trajectory, RampedTrajectory) else None
    if stop is None:
        return duration_s
    return stop if duration_s is None else min(stop, duration_s)


#: The paper's leader speed: ω in (38), rad/s.
PAPER_LEADER_RATE_RAD_S = 0.2


def paper_leader(duration_s: float | None = None) -> CircleTrajectory:
    """The paper's leader (38): p_d(t) = (5 sin 0.2t, 5 cos 0.2t, 5)."""
    return CircleTrajectory(
        center=(0.0, 0.0, 5.0),
        radius_m=5.0,
        angular_rate_rad_s=-PAPER_LEADER_RATE_RAD_S,
        phase_rad=math.pi / 2,
        duration_s=duration_s,
    )
