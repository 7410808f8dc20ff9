"""MAVLink units at the edge of the program, in one place.

Inside the program: metres, seconds, radians, NED, quaternions (w, x, y, z). On the wire:
degrees * 1e7 (lat/lon), millimetres (altitude), centimetres per second (GLOBAL_POSITION_INT
velocities), centidegrees (heading), milliseconds or microseconds of time.

Positions on the globe and NED offsets from a reference point convert here and nowhere else
(the SITL's GLOBAL_POSITION_INT, the daemon's [origin] frame, the tlog reader, the PX4 launch
points): on the WGS-84 ellipsoid, north along the meridian by its radius of curvature M and
east along the parallel by N cos(lat), both taken at the mid latitude of the reference and the
point (an equirectangular projection; its distances agree with the geodesic to the cube of
distance over the Earth's radius squared: millimetres over 10 km), and down as the altitude
difference, as autopilots keep their local z (PX4, ArduPilot), not a tangent plane's (which
falls below a level flight by d^2 / 2R: 8 cm at 1 km).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WGS84_A_M = 6_378_137.0
"""WGS-84 semi-major axis."""
WGS84_F = 1.0 / 298.257223563
"""WGS-84 flattening."""
_E2 = WGS84_F * (2.0 - WGS84_F)


@dataclass(frozen=True)
class GeoPoint:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    """Altitude above mean sea level, metres (MAVLink's `alt`)."""

    @classmethod
    def of_origin(cls, origin) -> "GeoPoint":
        """The scenario's [origin] (cloudtrack.scenario.OriginConfig: lat_deg, lon_deg, alt_m)."""
        return cls(origin.lat_deg, origin.lon_deg, origin.alt_m)


def _metres_per_radian(lat_rad: np.ndarray, alt_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(north, east) metres per radian of latitude and of longitude at `lat_rad`, `alt_m`
    above the ellipsoid: M + h and (N + h) cos(lat), M = a (1 - e^2) / w^3, N = a / w,
    w = sqrt(1 - e^2 sin^2 lat). Heights above mean sea level stand in for the ellipsoid's
    (the geoid is within 110 m of it: 2e-5 of the scale)."""
    w = np.sqrt(1.0 - _E2 * np.sin(lat_rad) ** 2)
    return WGS84_A_M * (1.0 - _E2) / w ** 3 + alt_m, (WGS84_A_M / w + alt_m) * np.cos(lat_rad)


def ned_to_geo(pos_ned_m: np.ndarray, home: GeoPoint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat_deg, lon_deg, alt_amsl_m) of NED offsets (..., 3) from `home` (module docstring);
    the inverse of `geo_to_ned` to well under a micrometre (two fixed-point steps for the mid
    latitude, each gaining the factor dM/M ~ 1e-5)."""
    p = np.asarray(pos_ned_m, dtype=float)
    lat0, h = math.radians(home.lat_deg), home.alt_amsl_m
    lat = lat0 + p[..., 0] / _metres_per_radian(lat0, h)[0]
    for _ in range(2):
        lat = lat0 + p[..., 0] / _metres_per_radian(0.5 * (lat0 + lat), h)[0]
    east_m_per_rad = _metres_per_radian(0.5 * (lat0 + lat), h)[1]
    lon = home.lon_deg + np.degrees(p[..., 1] / east_m_per_rad)
    return np.degrees(lat), lon, home.alt_amsl_m - p[..., 2]


def geo_to_ned(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_amsl_m: np.ndarray,
               home: GeoPoint) -> np.ndarray:
    """NED offsets (..., 3) from `home` of points on the globe (module docstring)."""
    lat0, lat = math.radians(home.lat_deg), np.radians(np.asarray(lat_deg, dtype=float))
    north_m_per_rad, east_m_per_rad = _metres_per_radian(0.5 * (lat0 + lat), home.alt_amsl_m)
    n = (lat - lat0) * north_m_per_rad
    e = np.radians(np.asarray(lon_deg, dtype=float) - home.lon_deg) * east_m_per_rad
    d = home.alt_amsl_m - np.asarray(alt_amsl_m, dtype=float)
    return np.stack(np.broadcast_arrays(n, e, d), -1)


def deg_e7(deg: float) -> int:
    """Degrees to MAVLink's int32 degrees * 1e7."""
    return int(round(deg * 1e7))


def from_deg_e7(value: int) -> float:
    return value * 1e-7


def m_to_mm(m: float) -> int:
    return int(round(m * 1000.0))


def mps_to_cmps(mps: float) -> int:
    return int(round(mps * 100.0))


def heading_cdeg(vel_n_mps: float, vel_e_mps: float) -> int:
    """Course over ground in centidegrees 0..35999 (GLOBAL_POSITION_INT.hdg); 65535 when the
    velocity is too small to give one."""
    if math.hypot(vel_n_mps, vel_e_mps) < 1e-6:
        return 65535
    return int(round(math.degrees(math.atan2(vel_e_mps, vel_n_mps)) * 100.0)) % 36000


def s_to_ms(t_s: float) -> int:
    """Seconds to integer milliseconds (time_boot_ms), rounding to nearest."""
    return int(round(t_s * 1000.0))


def us_to_ms(t_us: int) -> int:
    """Integer microseconds to integer milliseconds, rounding down (time_boot_ms)."""
    return int(t_us) // 1000


# --------------------------------------------------------------------------- attitude


def quat_from_R(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of rotations (..., 3, 3) -> (..., 4)
    (Shepperd's method: the largest of the four candidates is divided by, never a small one)."""
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    cand = np.stack(
        [
            np.stack([1 + m00 + m11 + m22, R[..., 2, 1] - R[..., 1, 2],
                      R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1),
            np.stack([R[..., 2, 1] - R[..., 1, 2], 1 + m00 - m11 - m22,
                      R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1),
            np.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0],
                      1 - m00 + m11 - m22, R[..., 1, 2] + R[..., 2, 1]], -1),
            np.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0],
                      R[..., 1, 2] + R[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )  # row k is 4 q_k q (up to sign), largest when |q_k| is largest
    k = np.argmax(np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                            1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1), axis=-1)
    q = np.take_along_axis(cand, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def _quat_products_to_R() -> np.ndarray:
    """C (16, 9) with R - I = 2 (q q^T).ravel() @ C for a unit quaternion q = (w, x, y, z):
    each entry of R is 1 or 0 plus twice a sum of two products q_a q_b with signs (below), so
    one small matrix product builds R for any number of quaternions (the same values, bit for
    bit, as the nine entries written out, in a third of the time of stacking them)."""
    w, x, y, z = range(4)
    terms = {(0, 0): [(-1, y, y), (-1, z, z)], (0, 1): [(1, x, y), (-1, w, z)],
             (0, 2): [(1, x, z), (1, w, y)], (1, 0): [(1, x, y), (1, w, z)],
             (1, 1): [(-1, x, x), (-1, z, z)], (1, 2): [(1, y, z), (-1, w, x)],
             (2, 0): [(1, x, z), (-1, w, y)], (2, 1): [(1, y, z), (1, w, x)],
             (2, 2): [(-1, x, x), (-1, y, y)]}
    C = np.zeros((4, 4, 3, 3))
    for (i, j), products in terms.items():
        for sign, a, b in products:
            C[a, b, i, j] += sign
    return C.reshape(16, 9)


_QQ_TO_R = _quat_products_to_R()


def R_from_quat(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) of quaternions (..., 4) in (w, x, y, z) order (normalised first)."""
    q = np.asarray(q_wxyz, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    lead = q.shape[:-1]
    qq = (q[..., :, None] * q[..., None, :]).reshape(*lead, 16)
    return np.eye(3) + 2.0 * (qq @ _QQ_TO_R).reshape(*lead, 3, 3)


def R_from_quat_one(w: float, x: float, y: float, z: float) -> np.ndarray:
    """`R_from_quat` of one quaternion (a tick's attitude), in plain floats: the same nine
    entries without numpy's per-call cost (equal to it within 1e-12, tests/control/
    test_vehicle_model.py); (3, 3)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1.0 + 2.0 * (-(y * y) - z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
                     [2.0 * (x * y + w * z), 1.0 + 2.0 * (-(x * x) - z * z), 2.0 * (y * z - w * x)],
                     [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 + 2.0 * (-(x * x) - y * y)]])
