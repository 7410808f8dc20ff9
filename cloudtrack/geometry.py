"""Small geometry (and the one gravity constant) that both middle packages need: companion's
control laws and the SITL's airframes. Pure numpy, vectorised over leading axes."""

from __future__ import annotations

import math

import numpy as np

GRAVITY_MPS2 = 9.80665
"""Standard gravity, m/s^2: the one gravity constant of the project."""


def wrap_pi(angle_rad):
    """The same angle in [-pi, pi), rad; scalars or arrays (a float stays a float, computed in
    float arithmetic: the same IEEE operations, without numpy's per-call cost)."""
    if isinstance(angle_rad, float):
        return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def euler_rpy_from_R(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad, aerospace Z-Y-X order) of R = Rz(yaw) Ry(pitch) Rx(roll), the
    rotation of body vectors into NED; (..., 3, 3) -> (..., 3)."""
    R = np.asarray(R, dtype=float)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], -1)
