"""Every frame conversion of the stack, in one place.

Frames: camera optical (x right, y down, z forward), body FRD (x forward, y right, z down), local NED (x north,
y east, z down, origin at home), and geodetic (WGS-84 latitude/longitude in degrees, altitude in metres, only at
the GPS/MAVSDK boundary). Quaternions are (w, x, y, z) and rotate vectors of the named source frame into the
target frame: ``q_ned_frd`` maps body vectors into NED.

The quaternion helpers are written by hand (a few lines each) rather than through ``scipy.spatial.transform``:
they run per frame on single poses, where scipy's object overhead costs more than the arithmetic, and scipy's
scalar-first layout needs scipy >= 1.14. Tests check them against scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from perception.types import Pose

# Optical → FRD for a forward-looking camera: optical z (forward) is body x, optical x (right) is body y,
# optical y (down) is body z. Columns are the optical axes expressed in FRD.
R_FRD_OPTICAL = np.array([[0.0, 0.0, 1.0],
                          [1.0, 0.0, 0.0],
                          [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the airframe (the mount extrinsic). Zero angles = looking straight forward."""

    offset_frd_m: tuple[float, float, float] = field(default=(0.10, 0.0, 0.0), metadata={"min": -1.0, "max": 1.0})
    """Optical centre relative to the body origin, in FRD (m)."""
    roll_rad: float = field(default=0.0, metadata={"min": -math.pi, "max": math.pi})
    pitch_rad: float = field(default=0.0, metadata={"min": -math.pi / 2, "max": math.pi / 2})
    """Tilt of the camera about body y; positive looks up (FRD convention, like the vehicle's pitch)."""
    yaw_rad: float = field(default=0.0, metadata={"min": -math.pi, "max": math.pi})


# -- quaternions --------------------------------------------------------------------------------------------------
def quat_normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    n = float(np.linalg.norm(q))
    if not n > 1e-12:
        raise ValueError(f"quaternion {q} has no direction")
    return q / n


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b (apply b first, then a)."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]], dtype=float)


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """3 × 3 rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat_normalize(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def rotmat_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method, stable near 180°)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    k = int(np.argmax([tr, m[0, 0], m[1, 1], m[2, 2]]))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return quat_normalize(-q if q[0] < 0 else q)


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """q_ned_frd from aerospace Euler angles (yaw about down, then pitch, then roll: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy])


def euler_from_quat(q: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of q_ned_frd (the inverse of :func:`quat_from_euler`)."""
    w, x, y, z = quat_normalize(q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_from_yaw(yaw_rad: float) -> np.ndarray:
    """A level attitude with heading ``yaw_rad`` (from north toward east)."""
    return np.array([math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)])


def yaw_from_quat(q: np.ndarray) -> float:
    return euler_from_quat(q)[2]


def quat_slerp(q0: np.ndarray, q1: np.ndarray, frac: float) -> np.ndarray:
    """Spherical linear interpolation from q0 (frac 0) to q1 (frac 1) along the shorter arc."""
    a, b = quat_normalize(q0), quat_normalize(q1)
    dot = float(np.dot(a, b))
    if dot < 0.0:  # q and -q are the same rotation: take the short way round
        b, dot = -b, -dot
    if dot > 0.9995:  # nearly parallel: lerp is exact to float precision and avoids dividing by sin(~0)
        return quat_normalize(a + frac * (b - a))
    theta = math.acos(dot)
    s = math.sin(theta)
    return (math.sin((1 - frac) * theta) * a + math.sin(frac * theta) * b) / s


# -- rigid transforms ---------------------------------------------------------------------------------------------
def camera_to_body(mount: CameraMount) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with p_frd = R p_optical + t for the mounted camera."""
    r_tilt = quat_to_rotmat(quat_from_euler(mount.roll_rad, mount.pitch_rad, mount.yaw_rad))
    return r_tilt @ R_FRD_OPTICAL, np.asarray(mount.offset_frd_m, dtype=float)


def body_to_ned(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with p_ned = R p_frd + t for the vehicle at ``pose``."""
    return quat_to_rotmat(pose.q_ned_frd), np.asarray(pose.pos_ned_m, dtype=float)


def compose(outer: tuple[np.ndarray, np.ndarray],
            inner: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The transform that applies ``inner`` first, then ``outer``."""
    r2, t2 = outer
    r1, t1 = inner
    return r2 @ r1, r2 @ t1 + t2


def camera_to_ned(pose: Pose, mount: CameraMount) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with p_ned = R p_optical + t: the camera's optical frame in local NED at ``pose``."""
    return compose(body_to_ned(pose), camera_to_body(mount))


def transform_points(rt: tuple[np.ndarray, np.ndarray], points: np.ndarray) -> np.ndarray:
    """Apply (R, t) to points (n, 3); keeps the points' float dtype."""
    r, t = rt
    pts = np.asarray(points)
    dtype = pts.dtype if pts.dtype in (np.float32, np.float64) else np.float64
    return (pts @ r.T.astype(dtype)) + t.astype(dtype)


# -- geodetic ↔ local NED -----------------------------------------------------------------------------------------
# PX4's own projection (lib/geo: MapProjection, azimuthal equidistant on a sphere of 6371 km), so that a goal given
# in latitude/longitude lands exactly where PX4's local NED puts it, which is what matters for flying to it. It is
# a flat-earth approximation: against a WGS-84 local tangent plane it differs by up to ~0.5 % of the distance
# (the sphere's radius vs WGS-84's radii of curvature), i.e. decimetres over a few hundred metres; altitude maps to
# down as z = -(alt - ref_alt), ignoring the earth's curvature (8 cm at 1 km).
EARTH_RADIUS_M = 6371000.0


@dataclass(frozen=True)
class GeoReference:
    """The local NED origin (PX4's home / EKF origin)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


def geodetic_to_ned(lat_deg: np.ndarray | float, lon_deg: np.ndarray | float, alt_m: np.ndarray | float,
                    ref: GeoReference) -> np.ndarray:
    """Local NED (m), shape (..., 3), of geodetic points, as PX4's MapProjection::project does it."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    lat0, lon0 = math.radians(ref.lat_deg), math.radians(ref.lon_deg)
    sin_lat, cos_lat = np.sin(lat), np.cos(lat)
    cos_dlon = np.cos(lon - lon0)
    arg = np.clip(math.sin(lat0) * sin_lat + math.cos(lat0) * cos_lat * cos_dlon, -1.0, 1.0)
    c = np.arccos(arg)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(np.abs(c) > 0.0, c / np.sin(c), 1.0)
    north = k * (math.cos(lat0) * sin_lat - math.sin(lat0) * cos_lat * cos_dlon) * EARTH_RADIUS_M
    east = k * cos_lat * np.sin(lon - lon0) * EARTH_RADIUS_M
    down = -(np.asarray(alt_m, dtype=float) - ref.alt_m)
    return np.stack(np.broadcast_arrays(north, east, down), axis=-1)


def ned_to_geodetic(ned_m: np.ndarray, ref: GeoReference) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat_deg, lon_deg, alt_m) of local NED points (..., 3): PX4's MapProjection::reproject."""
    ned = np.asarray(ned_m, dtype=float)
    x, y = ned[..., 0] / EARTH_RADIUS_M, ned[..., 1] / EARTH_RADIUS_M
    lat0, lon0 = math.radians(ref.lat_deg), math.radians(ref.lon_deg)
    c = np.hypot(x, y)
    sin_c, cos_c = np.sin(c), np.cos(c)
    with np.errstate(invalid="ignore", divide="ignore"):
        lat = np.arcsin(cos_c * math.sin(lat0) + np.where(c > 0, x * sin_c * math.cos(lat0) / c, 0.0))
        lon = lon0 + np.arctan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
    lat = np.where(c > 0, lat, lat0)
    lon = np.where(c > 0, lon, lon0)
    return np.degrees(lat), np.degrees(lon), ref.alt_m - ned[..., 2]
