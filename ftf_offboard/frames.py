"""Frame conventions: the only place where the paper's frames meet MAVLink's.

Inside ftf-offboard everything is in the paper's frame: world **ENU** (x East, y North, z Up),
body **FLU** (Forward, Left, Up), Z-Y-X Euler angles (roll φ, pitch θ, yaw ψ) with
R = Rz(ψ)·Ry(θ)·Rx(φ), the rotation of the model (2), and ψ measured from East,
counter-clockwise. On MAVLink the world is local **NED** and the body **FRD**; quaternions are
(w, x, y, z), Hamilton, rotating body FRD vectors into NED.

    x_ned = y_enu,  y_ned = x_enu,  z_ned = −z_enu        (vectors, and back the same way)
    FRD = (x, −y, −z)_FLU                                   (body vectors, and back)
    roll_ned = roll_enu, pitch_ned = −pitch_enu, yaw_ned = π/2 − yaw_enu

Geodetic positions use PX4's own local projection (azimuthal equidistant on a sphere of radius
6 371 000 m, PX4 ``src/lib/geo/geo.cpp`` ``MapProjection``), so a vehicle's GLOBAL_POSITION_INT
and LOCAL_POSITION_NED agree here exactly as they do on PX4.

All functions take arrays of any leading shape: ``(..., 3)`` vectors and Euler triples,
``(..., 4)`` quaternions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

EARTH_RADIUS_M = 6_371_000.0
"""Spherical Earth radius of PX4's local map projection, metres (``CONSTANTS_RADIUS_OF_EARTH``)."""

_ENU_NED_SWAP = np.array([1, 0, 2])


_TWO_PI = 2.0 * np.pi


def wrap_angle(angle: ArrayLike) -> np.ndarray:
    """Wrap angles in radians to (−π, π].

    Subtracts the nearest whole turn (``rint``, about 3× cheaper than ``np.mod`` at n = 1000,
    and exact for angles already in range), then moves −π to π.
    """
    a = np.asarray(angle, dtype=float)
    wrapped = a - _TWO_PI * np.rint(a * (1.0 / _TWO_PI))
    return np.where(wrapped <= -np.pi, wrapped + _TWO_PI, wrapped)


def enu_to_ned(vector: ArrayLike) -> np.ndarray:
    """World vector(s) ENU → NED: (x_e, y_n, z_u) ↦ (y_n, x_e, −z_u)."""
    v = np.asarray(vector, dtype=float)[..., _ENU_NED_SWAP].copy()
    v[..., 2] = -v[..., 2]
    return v


def ned_to_enu(vector: ArrayLike) -> np.ndarray:
    """World vector(s) NED → ENU; the same swap as :func:`enu_to_ned` (it is an involution)."""
    return enu_to_ned(vector)


def flu_to_frd(vector: ArrayLike) -> np.ndarray:
    """Body vector(s) FLU → FRD: (x, y, z) ↦ (x, −y, −z). Rates transform the same way."""
    v = np.array(vector, dtype=float)
    v[..., 1:] = -v[..., 1:]
    return v


def frd_to_flu(vector: ArrayLike) -> np.ndarray:
    """Body vector(s) FRD → FLU; the same flip as :func:`flu_to_frd`."""
    return flu_to_frd(vector)


def euler_enu_to_ned(euler: ArrayLike) -> np.ndarray:
    """Z-Y-X Euler angles of body FLU in ENU → of body FRD in NED, radians.

    roll is unchanged, pitch changes sign and yaw_ned = π/2 − yaw_enu (wrapped to (−π, π]).
    """
    e = np.array(euler, dtype=float)
    e[..., 1] = -e[..., 1]
    e[..., 2] = wrap_angle(0.5 * np.pi - e[..., 2])
    return e


def euler_ned_to_enu(euler: ArrayLike) -> np.ndarray:
    """Z-Y-X Euler angles of body FRD in NED → of body FLU in ENU; inverse of :func:`euler_enu_to_ned`."""
    return euler_enu_to_ned(euler)


def quaternion_from_euler(euler: ArrayLike) -> np.ndarray:
    """Quaternion (w, x, y, z) of the Z-Y-X Euler rotation Rz(yaw)·Ry(pitch)·Rx(roll).

    Frames are not changed: ENU/FLU angles give the ENU←FLU quaternion, NED/FRD angles the
    NED←FRD one. The result is a unit quaternion.
    """
    e = np.asarray(euler, dtype=float)
    half = 0.5 * e
    cr, cp, cy = np.cos(half[..., 0]), np.cos(half[..., 1]), np.cos(half[..., 2])
    sr, sp, sy = np.sin(half[..., 0]), np.sin(half[..., 1]), np.sin(half[..., 2])
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def euler_from_quaternion(quaternion: ArrayLike) -> np.ndarray:
    """Z-Y-X Euler angles (roll, pitch, yaw) in radians of a quaternion (w, x, y, z).

    The quaternion is normalized first; pitch is in [−π/2, π/2], roll and yaw in (−π, π].
    """
    q = np.asarray(quaternion, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def rotation_matrix_from_euler(euler: ArrayLike) -> np.ndarray:
    """Rotation matrix Rz(yaw)·Ry(pitch)·Rx(roll), shape (..., 3, 3); its third column is the
    thrust direction of the model (2)."""
    e = np.asarray(euler, dtype=float)
    cr, cp, cy = np.cos(e[..., 0]), np.cos(e[..., 1]), np.cos(e[..., 2])
    sr, sp, sy = np.sin(e[..., 0]), np.sin(e[..., 1]), np.sin(e[..., 2])
    rows = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def attitude_quaternion_ned(euler_enu: ArrayLike) -> np.ndarray:
    """The MAVLink attitude quaternion (w, x, y, z), body FRD → NED, of ENU/FLU Euler angles.

    This is what SET_ATTITUDE_TARGET.q and ATTITUDE_QUATERNION carry.
    """
    return quaternion_from_euler(euler_enu_to_ned(euler_enu))


def euler_enu_from_quaternion_ned(quaternion_ned: ArrayLike) -> np.ndarray:
    """ENU/FLU Euler angles (roll, pitch, yaw) of a MAVLink FRD → NED quaternion (w, x, y, z)."""
    return euler_ned_to_enu(euler_from_quaternion(quaternion_ned))


def euler_enu_from_unit_quaternion_ned(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """:func:`euler_enu_from_quaternion_ned` of one quaternion of norm > 0, in plain floats: the
    receive path of one setpoint (≈ 1 µs against ≈ 16 µs for a one-row array). The same formulas;
    equal to the array version to rounding."""
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw_ned = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    yaw = 0.5 * math.pi - yaw_ned
    yaw -= _TWO_PI * round(yaw * (1.0 / _TWO_PI))
    return roll, -pitch, yaw + _TWO_PI if yaw <= -math.pi else yaw


@dataclass(frozen=True)
class GeodeticOrigin:
    """The geodetic point where a local ENU/NED frame has its origin.

    Attributes:
        lat_deg: latitude, degrees north.
        lon_deg: longitude, degrees east.
        alt_m: altitude above mean sea level, metres (AMSL, as GLOBAL_POSITION_INT.alt).
    """

    lat_deg: float
    lon_deg: float
    alt_m: float

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat_deg <= 90.0 and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"geodetic origin out of range: lat {self.lat_deg}, lon {self.lon_deg}")
        if not np.isfinite(self.alt_m):
            raise ValueError(f"geodetic origin altitude must be finite, got {self.alt_m}")


PX4_SITL_HOME = GeodeticOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)
"""PX4 SITL's default home (Zurich), used by the built-in simulator by default."""


def geodetic_from_enu(enu: ArrayLike, origin: GeodeticOrigin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Latitude (deg), longitude (deg) and altitude AMSL (m) of ENU position(s) about ``origin``.

    The inverse of PX4's azimuthal equidistant projection (``MapProjection::reproject``).
    """
    p = np.asarray(enu, dtype=float)
    north_rad = p[..., 1] / EARTH_RADIUS_M
    east_rad = p[..., 0] / EARTH_RADIUS_M
    ref_lat = np.radians(origin.lat_deg)
    ref_lon = np.radians(origin.lon_deg)
    c = np.hypot(north_rad, east_rad)
    sin_c, cos_c = np.sin(c), np.cos(c)
    safe_c = np.where(c > 0.0, c, 1.0)
    lat = np.where(
        c > 0.0,
        np.arcsin(np.clip(cos_c * np.sin(ref_lat) + north_rad * sin_c * np.cos(ref_lat) / safe_c, -1.0, 1.0)),
        ref_lat,
    )
    lon = np.where(
        c > 0.0,
        ref_lon
        + np.arctan2(east_rad * sin_c, c * np.cos(ref_lat) * cos_c - north_rad * np.sin(ref_lat) * sin_c),
        ref_lon,
    )
    return np.degrees(lat), np.degrees(lon), origin.alt_m + p[..., 2]


def enu_from_geodetic(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, origin: GeodeticOrigin
) -> np.ndarray:
    """ENU position(s) in metres of geodetic point(s) about ``origin``, shape (..., 3).

    PX4's azimuthal equidistant projection (``MapProjection::project``).
    """
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    ref_lat = np.radians(origin.lat_deg)
    ref_lon = np.radians(origin.lon_deg)
    cos_d_lon = np.cos(lon - ref_lon)
    arg = np.clip(np.sin(ref_lat) * np.sin(lat) + np.cos(ref_lat) * np.cos(lat) * cos_d_lon, -1.0, 1.0)
    c = np.arccos(arg)
    k = np.where(np.abs(c) > 1e-12, c / np.where(np.abs(c) > 1e-12, np.sin(c), 1.0), 1.0)
    north = k * (np.cos(ref_lat) * np.sin(lat) - np.sin(ref_lat) * np.cos(lat) * cos_d_lon) * EARTH_RADIUS_M
    east = k * np.cos(lat) * np.sin(lon - ref_lon) * EARTH_RADIUS_M
    up = np.asarray(alt_m, dtype=float) - origin.alt_m
    return np.stack(np.broadcast_arrays(east, north, up), axis=-1)
