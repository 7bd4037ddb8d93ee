"""Pre-flight checks of a parsed config: the planned flight against its safety limits, and the
machine's resources (UDP ports, serial devices). Each failure is one UsageError line naming
the config file and the field, like every other config error.
"""

from __future__ import annotations

import errno
import math
import socket
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ftf_offboard.errors import UsageError
from ftf_offboard.laws.thrust import STANDARD_GRAVITY_MPS2
from ftf_offboard.mavlink.connection import ConnectionSpec
from ftf_offboard.trajectories import Trajectory


class PlannedFlight(Protocol):
    """What the checks read of a parsed config (:class:`ftf_offboard.config.FlightConfig`),
    named here so that this module does not import the config module that calls it."""

    source: Path
    vehicles: Sequence[Any]
    """Each with ``name``, ``origin_enu_m``, ``actuator_limits``, ``connection`` and ``url``."""
    safety: Any
    """``geofence_min_m``, ``geofence_max_m``, ``min_altitude_m``, ``max_speed_mps``."""
    takeoff_altitude_m: float
    duration_s: float | None
    offsets: np.ndarray
    leader: Trajectory

PLAN_SAMPLES_PER_S = 20.0
"""Samples per second of the leader trajectory when the plan is checked against the limits."""
MAX_PLAN_SAMPLES = 12_000
"""At most this many samples (a flight longer than 600 s is sampled more sparsely)."""
UNBOUNDED_PLAN_HORIZON_S = 600.0
"""Horizon checked for a trajectory without an end, seconds (periodic ones repeat within it)."""


def check_plan_fits_safety(config: PlannedFlight) -> None:
    """The planned flight must respect ``[safety]``:

    - the takeoff altitude inside the geofence's z range and at least the minimum altitude;
    - each configured local origin, climbed to the takeoff altitude, inside the geofence;
    - the formation's targets p_d(t) + Δ_i − Δ̄ inside the geofence and above the minimum
      altitude, the leader slower than the maximum speed and its acceleration p̈_d within
      every vehicle's acceleration limits, sampled over the flight
      (:data:`PLAN_SAMPLES_PER_S`, at most :data:`MAX_PLAN_SAMPLES` samples, the end included).
    """
    safety, where = config.safety, f"{config.source}"
    fence_min, fence_max = np.array(safety.geofence_min_m), np.array(safety.geofence_max_m)
    takeoff = config.takeoff_altitude_m
    if not (fence_min[2] < takeoff < fence_max[2] and takeoff >= safety.min_altitude_m):
        raise UsageError(
            f"{where}: mission.takeoff_altitude_m: expected an altitude inside the geofence's z range "
            f"({fence_min[2]:g}, {fence_max[2]:g}) and at least safety.min_altitude_m = "
            f"{safety.min_altitude_m:g}, got {takeoff:g}"
        )
    for k, vehicle in enumerate(config.vehicles):
        if vehicle.origin_enu_m is None:
            continue
        point = np.array(vehicle.origin_enu_m) + np.array([0.0, 0.0, takeoff])
        if np.any((point < fence_min) | (point > fence_max)):
            raise UsageError(
                f"{where}: vehicles[{k}].origin_enu_m: vehicle {vehicle.name!r} would take off to "
                f"{point.tolist()}, outside safety's geofence"
            )
    horizon = config.duration_s if config.duration_s is not None else UNBOUNDED_PLAN_HORIZON_S
    centred = config.offsets - config.offsets.mean(axis=0)
    samples = min(int(horizon * PLAN_SAMPLES_PER_S), MAX_PLAN_SAMPLES) + 2
    for t in np.linspace(0.0, horizon, samples):
        position, velocity, acceleration = config.leader.sample(float(t))
        _check_leader_acceleration_is_flyable(config, float(t), acceleration)
        speed = float(np.linalg.norm(velocity))
        if speed > safety.max_speed_mps:
            raise UsageError(
                f"{where}: leader: the leader moves at {speed:.3g} m/s at t = {t:.1f} s, "
                f"above safety.max_speed_mps = {safety.max_speed_mps:g}"
            )
        targets = position + centred
        outside = np.any((targets < fence_min) | (targets > fence_max), axis=1)
        if outside.any():
            first = int(np.argmax(outside))
            raise UsageError(
                f"{where}: leader: the formation leaves safety's geofence at t = {t:.1f} s "
                f"({config.vehicles[first].name!r} at {np.round(targets[first], 2).tolist()})"
            )
        if np.any(targets[:, 2] < safety.min_altitude_m):
            raise UsageError(
                f"{where}: leader: the formation goes below safety.min_altitude_m = "
                f"{safety.min_altitude_m:g} at t = {t:.1f} s"
            )


def _check_leader_acceleration_is_flyable(config: PlannedFlight, t: float, acceleration: np.ndarray) -> None:
    """p̈_d itself must fit every vehicle's acceleration limits: once in formation each vehicle
    needs μ_i = p̈_d, so a leader beyond them can never be followed without saturating."""
    force = acceleration + np.array([0.0, 0.0, STANDARD_GRAVITY_MPS2])
    tilt = math.atan2(math.hypot(force[0], force[1]), force[2])
    magnitude = float(np.linalg.norm(force))
    for vehicle in config.vehicles:
        limits = vehicle.actuator_limits
        too_steep, too_strong = tilt > limits.max_tilt_rad, magnitude > limits.max_accel_mps2
        if too_steep or too_strong or force[2] < limits.min_vertical_accel_mps2:
            raise UsageError(
                f"{config.source}: leader: at t = {t:.1f} s the leader accelerates at "
                f"{(np.round(acceleration, 2) + 0.0).tolist()} m/s² (tilt {math.degrees(tilt):.1f}°, "
                f"|μ+g| {magnitude:.3g} m/s²), beyond the limits of vehicle {vehicle.name!r} "
                f"(tilt {math.degrees(limits.max_tilt_rad):.1f}°, |μ+g| {limits.max_accel_mps2:.3g} m/s², "
                f"μz+g ≥ {limits.min_vertical_accel_mps2:.3g} m/s²)"
            )


def check_connections_available(config: PlannedFlight) -> None:
    """Bind every distinct ``udpin`` address for a moment (a shared URL once) and check that
    every serial device exists; raise UsageError naming the first vehicle and URL that fails."""
    probed: set[ConnectionSpec] = set()
    for k, vehicle in enumerate(config.vehicles):
        spec = vehicle.connection
        if spec in probed:
            continue
        probed.add(spec)
        where = f"{config.source}: vehicles[{k}].url"
        if spec.scheme == "udpin":
            try:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
                    probe.bind(spec.address)
            except OSError as error:
                reason = "port in use" if error.errno == errno.EADDRINUSE else (error.strerror or str(error))
                raise UsageError(f"{where}: {reason}: vehicle {vehicle.name!r} cannot listen on {vehicle.url}") from None
        elif spec.scheme == "serial" and not Path(spec.device).exists():
            raise UsageError(f"{where}: serial device {spec.device} does not exist (vehicle {vehicle.name!r})")
