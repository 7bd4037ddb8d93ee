"""Frame conversions: round trips (hypothesis), agreement with rotation matrices, and physics."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ftf_offboard import frames

finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
vectors = arrays(np.float64, (5, 3), elements=finite)
angle = st.floats(-np.pi, np.pi, allow_nan=False)
# Pitch away from ±90°, where Z-Y-X Euler angles are singular and a round trip is not unique.
pitch = st.floats(-1.5, 1.5, allow_nan=False)
euler_triples = st.tuples(angle, pitch, angle).map(np.array)

T_NED_FROM_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
T_FLU_FROM_FRD = np.diag([1.0, -1.0, -1.0])


def _matrix_from_quaternion(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _same_rotation(q1: np.ndarray, q2: np.ndarray) -> bool:
    return bool(abs(abs(float(np.dot(q1, q2))) - 1.0) < 1e-9)


@given(vectors)
def test_world_and_body_vector_conversions_round_trip(v: np.ndarray) -> None:
    np.testing.assert_allclose(frames.ned_to_enu(frames.enu_to_ned(v)), v)
    np.testing.assert_allclose(frames.frd_to_flu(frames.flu_to_frd(v)), v)
    np.testing.assert_allclose(frames.enu_to_ned(v), v @ T_NED_FROM_ENU.T)


@given(euler_triples)
def test_euler_quaternion_round_trip(euler: np.ndarray) -> None:
    back = frames.euler_from_quaternion(frames.quaternion_from_euler(euler))
    np.testing.assert_allclose(frames.wrap_angle(back - euler), 0.0, atol=1e-9)


@given(euler_triples)
def test_quaternion_matches_the_rotation_matrix_of_model_2(euler: np.ndarray) -> None:
    q = frames.quaternion_from_euler(euler)
    np.testing.assert_allclose(_matrix_from_quaternion(q), frames.rotation_matrix_from_euler(euler), atol=1e-12)


@given(euler_triples)
def test_ned_quaternion_is_the_same_physical_attitude(euler_enu: np.ndarray) -> None:
    """q_NED←FRD must equal T_NED←ENU · R_ENU←FLU · T_FLU←FRD, the composition of §13.2."""
    expected = T_NED_FROM_ENU @ frames.rotation_matrix_from_euler(euler_enu) @ T_FLU_FROM_FRD
    got = _matrix_from_quaternion(frames.attitude_quaternion_ned(euler_enu))
    np.testing.assert_allclose(got, expected, atol=1e-12)
    back = frames.euler_enu_from_quaternion_ned(frames.attitude_quaternion_ned(euler_enu))
    assert _same_rotation(frames.quaternion_from_euler(back), frames.quaternion_from_euler(euler_enu))


def test_nose_down_pitch_in_ned_tilts_thrust_north() -> None:
    """PX4's pitch −10° (nose down) with yaw 0 (facing north) must push the vehicle north."""
    euler_ned = np.array([0.0, np.radians(-10.0), 0.0])
    euler_enu = frames.euler_ned_to_enu(euler_ned)
    thrust_direction_enu = frames.rotation_matrix_from_euler(euler_enu)[:, 2]
    assert thrust_direction_enu[1] > 0.17 and abs(thrust_direction_enu[0]) < 1e-12
    np.testing.assert_allclose(frames.attitude_quaternion_ned(euler_enu), [0.99619, 0.0, -0.08716, 0.0], atol=1e-5)


def test_mavsdk_measured_quaternion() -> None:
    """MAVSDK's Attitude(10°, −5°, 90°) went out as q = (0.7011, 0.0923, 0.0308, 0.7064)."""
    q = frames.quaternion_from_euler(np.radians([10.0, -5.0, 90.0]))
    np.testing.assert_allclose(q, [0.7011, 0.0923, 0.0308, 0.7064], atol=1e-4)


def test_yaw_east_in_enu_is_yaw_90_in_ned() -> None:
    np.testing.assert_allclose(frames.euler_enu_to_ned([0.0, 0.0, 0.0]), [0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(frames.euler_enu_to_ned([0.0, 0.0, np.pi / 2]), [0.0, 0.0, 0.0])


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_wrap_angle_range_and_identity(a: float) -> None:
    w = float(frames.wrap_angle(a))
    assert -np.pi < w <= np.pi
    assert abs(np.sin(w) - np.sin(a)) < 1e-6 and abs(np.cos(w) - np.cos(a)) < 1e-6


def test_wrap_angle_edges() -> None:
    np.testing.assert_allclose(frames.wrap_angle([np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0]), [np.pi] * 4 + [0.0])
    assert frames.wrap_angle(1e-17) == 1e-17 and frames.wrap_angle(-0.5) == -0.5  # in range: untouched


@settings(max_examples=200)
@given(arrays(np.float64, (4, 3), elements=st.floats(-5000.0, 5000.0, allow_nan=False)))
def test_geodetic_round_trip_is_millimetre_exact(enu: np.ndarray) -> None:
    origin = frames.PX4_SITL_HOME
    lat, lon, alt = frames.geodetic_from_enu(enu, origin)
    np.testing.assert_allclose(frames.enu_from_geodetic(lat, lon, alt, origin), enu, atol=1e-6)


def test_geodetic_north_is_latitude() -> None:
    origin = frames.GeodeticOrigin(0.0, 0.0, 0.0)
    lat, lon, alt = frames.geodetic_from_enu([0.0, frames.EARTH_RADIUS_M * np.radians(1e-3), 5.0], origin)
    np.testing.assert_allclose([lat, lon, alt], [1e-3, 0.0, 5.0], atol=1e-12)


quaternion_components = st.floats(-1.0, 1.0, allow_nan=False)


@given(st.tuples(quaternion_components, quaternion_components, quaternion_components, quaternion_components)
       .filter(lambda q: sum(c * c for c in q) > 1e-6), st.floats(1e-3, 1e3))
def test_the_one_quaternion_conversion_is_the_array_one(q: tuple[float, float, float, float], scale: float) -> None:
    scaled = tuple(scale * c for c in q)
    one = frames.euler_enu_from_unit_quaternion_ned(*scaled)
    array = frames.euler_enu_from_quaternion_ned(np.array(scaled))
    assert -np.pi < one[2] <= np.pi and -np.pi / 2 <= one[1] <= np.pi / 2
    # Compared as rotations: near ±90° pitch the angles themselves are ill-conditioned.
    np.testing.assert_allclose(frames.rotation_matrix_from_euler(np.array(one)),
                               frames.rotation_matrix_from_euler(array), atol=1e-9)
    if abs(array[1]) < 1.5:
        np.testing.assert_allclose(np.cos(np.array(one) - array), 1.0, atol=1e-12)
