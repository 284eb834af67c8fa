import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from perception.frames import (
    CameraMount,
    GeoReference,
    camera_to_body,
    camera_to_ned,
    euler_from_quat,
    geodetic_to_ned,
    ned_to_geodetic,
    quat_from_euler,
    quat_from_yaw,
    quat_multiply,
    quat_slerp,
    quat_to_rotmat,
    rotmat_to_quat,
    transform_points,
    yaw_from_quat,
)
from perception.types import Pose


def _wxyz(rot: Rotation) -> np.ndarray:
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z])


def test_quaternion_helpers_match_scipy():
    rng = np.random.default_rng(1)
    for rot in Rotation.random(20, random_state=rng):
        q = _wxyz(rot)
        np.testing.assert_allclose(quat_to_rotmat(q), rot.as_matrix(), atol=1e-12)
        back = rotmat_to_quat(rot.as_matrix())
        assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-9
        yaw, pitch, roll = rot.as_euler("ZYX")
        np.testing.assert_allclose(euler_from_quat(q), (roll, pitch, yaw), atol=1e-9)
        np.testing.assert_allclose(quat_to_rotmat(quat_from_euler(roll, pitch, yaw)), rot.as_matrix(), atol=1e-12)


def test_quat_multiply_composes_rotations():
    a, b = Rotation.random(2, random_state=3)
    np.testing.assert_allclose(quat_to_rotmat(quat_multiply(_wxyz(a), _wxyz(b))), (a * b).as_matrix(), atol=1e-12)


def test_slerp_matches_scipy_and_takes_the_short_way():
    rots = Rotation.random(2, random_state=5)
    ref = Slerp([0.0, 1.0], rots)
    for f in (0.0, 0.25, 0.5, 0.9):
        q = quat_slerp(_wxyz(rots[0]), _wxyz(rots[1]), f)
        np.testing.assert_allclose(quat_to_rotmat(q), ref([f]).as_matrix()[0], atol=1e-9)
    # Across ±180° of heading: halfway between 170° and -170° is 180°, not 0°.
    mid = quat_slerp(quat_from_yaw(math.radians(170)), quat_from_yaw(math.radians(-170)), 0.5)
    assert abs(abs(yaw_from_quat(mid)) - math.pi) < 1e-9


def test_forward_camera_axes_in_body_frd():
    r, t = camera_to_body(CameraMount(offset_frd_m=(0.1, 0.0, 0.05)))
    np.testing.assert_allclose(r @ [0, 0, 1], [1, 0, 0])  # optical forward = body forward
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0])  # optical right = body right
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, 1])  # optical down = body down
    np.testing.assert_allclose(t, [0.1, 0.0, 0.05])


def test_pitched_up_mount_looks_up():
    r, _ = camera_to_body(CameraMount(pitch_rad=math.radians(20)))
    fwd = r @ [0, 0, 1]
    assert fwd[2] < 0 and math.isclose(math.degrees(math.atan2(-fwd[2], fwd[0])), 20.0, abs_tol=1e-9)


def test_camera_to_ned_with_heading_east():
    pose = Pose(0.0, np.array([10.0, 5.0, -1.5]), quat_from_yaw(math.pi / 2))
    rt = camera_to_ned(pose, CameraMount(offset_frd_m=(0.1, 0.0, 0.0)))
    # A point 3 m ahead of the camera is 3.1 m east of the vehicle.
    np.testing.assert_allclose(transform_points(rt, np.array([[0.0, 0.0, 3.0]])), [[10.0, 8.1, -1.5]], atol=1e-12)
    # A point to the camera's right (optical +x) is to the south when facing east.
    np.testing.assert_allclose(transform_points(rt, np.array([[1.0, 0.0, 0.0]])), [[9.0, 5.1, -1.5]], atol=1e-12)


def test_geodetic_round_trip_and_scale():
    ref = GeoReference(47.397742, 8.545594, 488.0)  # PX4 SITL's default home
    ned = np.array([[0.0, 0.0, 0.0], [120.0, -35.0, -10.0], [-800.0, 640.0, 3.0]])
    lat, lon, alt = ned_to_geodetic(ned, ref)
    np.testing.assert_allclose(geodetic_to_ned(lat, lon, alt, ref), ned, atol=1e-6)
    # One arc-minute of latitude is R·π/10800 ≈ 1853.2 m north on PX4's sphere.
    north = geodetic_to_ned(ref.lat_deg + 1 / 60, ref.lon_deg, ref.alt_m, ref)
    assert north[0] == pytest.approx(6371000.0 * math.pi / 10800, rel=1e-6) and abs(north[1]) < 1e-6
    assert geodetic_to_ned(ref.lat_deg, ref.lon_deg, ref.alt_m + 10.0, ref)[2] == pytest.approx(-10.0)
