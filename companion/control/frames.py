"""Reference frames of Section 2: the cross-product operator, elementary rotations, the drifting
wind frame (Eq. 2-4) and the heading / flight-path angle of a velocity frame.

Every function broadcasts over leading axes: vectors are (..., 3), rotations (..., 3, 3).
NED is the inertial frame (x north, y east, z down). `R_ab` rotates frame-a vectors into frame b
(the paper's R_a^b).
"""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from cloudtrack.scenario import WindConfig


def skew(v: np.ndarray) -> np.ndarray:
    """S(v) of Eq. (1), so that S(v1) v2 = v1 x v2; (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    return (v @ _SKEW_OF).reshape(v.shape[:-1] + (3, 3))


_SKEW_OF = np.array([[0, 0, 0, 0, 0, -1, 0, 1, 0], [0, 0, 1, 0, 0, 0, -1, 0, 0],
                     [0, -1, 0, 1, 0, 0, 0, 0, 0]], dtype=float)
"""v @ _SKEW_OF = S(v) flattened row by row: each entry one signed component of v, exactly."""


def rot_z(a: np.ndarray | float) -> np.ndarray:
    """Rotation by angle a about z (Eq. 22, first factor); (...) -> (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def rot_y(a: np.ndarray | float) -> np.ndarray:
    """Rotation by angle a about y (Eq. 22, second factor): x tips towards -z for a > 0, so
    with z down a positive flight-path angle climbs; (...) -> (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 1, 1], R[..., 2, 0], R[..., 2, 2] = c, s, 1.0, -s, c
    return R


def heading(R: np.ndarray) -> np.ndarray:
    """Heading chi of the frame's x axis (the velocity direction for a velocity frame), rad,
    from north towards east; (..., 3, 3) -> (...)."""
    R = np.asarray(R, dtype=float)
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def flight_path_angle(R: np.ndarray) -> np.ndarray:
    """Flight-path angle gamma of the frame's x axis, rad, positive climbing:
    sin gamma = -R[..., 2, 0] (Eq. 20 with z down); (..., 3, 3) -> (...)."""
    R = np.asarray(R, dtype=float)
    return np.arcsin(np.minimum(np.maximum(-R[..., 2, 0], -1.0), 1.0))


def _apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R v for one rotation (3, 3) and vectors (..., 3)."""
    return np.asarray(v, dtype=float) @ R.T


@dataclass(frozen=True)
class WindFrame:
    """The wind frame of Section 2.2: constant orientation R_w^n and constant drift v_{n,w}^n.
    Its origin is the NED origin at t = 0 and moves as p_{n,w}^n(t) = vel_ned_mps * t."""

    R_wn: np.ndarray
    """R_w^n, (3, 3): rotates wind-frame vectors into NED."""
    vel_ned_mps: np.ndarray
    """v_{n,w}^n, (3,): the wind velocity in NED, m/s."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "R_wn", np.asarray(self.R_wn, dtype=float).reshape(3, 3))
        object.__setattr__(self, "vel_ned_mps", np.asarray(self.vel_ned_mps, dtype=float).reshape(3))

    @classmethod
    def from_config(cls, wind: WindConfig) -> "WindFrame":
        """The scenario's [wind]: R_w^n = Rz(frame_yaw), drifting with its velocity."""
        return cls(R_wn=np.asarray(wind.R_wn), vel_ned_mps=np.asarray(wind.velocity_ned_mps))

    @classmethod
    def still(cls) -> "WindFrame":
        """No wind, wind frame = NED."""
        return cls(R_wn=np.eye(3), vel_ned_mps=np.zeros(3))

    def origin_ned(self, t_s: float) -> np.ndarray:
        """p_{n,w}^n(t), (3,), m."""
        return self.vel_ned_mps * t_s

    def pos_to_ned(self, pos_w: np.ndarray, t_s: float) -> np.ndarray:
        """p^n = p_{n,w}^n(t) + R_w^n p^w (Eq. 2); (..., 3) m."""
        return self.origin_ned(t_s) + _apply(self.R_wn, pos_w)

    def pos_from_ned(self, pos_ned: np.ndarray, t_s: float) -> np.ndarray:
        """Inverse of `pos_to_ned`; (..., 3) m."""
        return _apply(self.R_wn.T, np.asarray(pos_ned, dtype=float) - self.origin_ned(t_s))

    def vel_to_ned(self, vel_w: np.ndarray) -> np.ndarray:
        """v^n = v_{n,w}^n + R_w^n v^w (Eq. 3); (..., 3) m/s."""
        return self.vel_ned_mps + _apply(self.R_wn, vel_w)

    def vel_from_ned(self, vel_ned: np.ndarray) -> np.ndarray:
        """Inverse of `vel_to_ned`: velocity relative to the air mass, in wind axes."""
        return _apply(self.R_wn.T, np.asarray(vel_ned, dtype=float) - self.vel_ned_mps)

    def vec_to_ned(self, v_w: np.ndarray) -> np.ndarray:
        """Pure rotation R_w^n v (Eq. 4): accelerations, gradients, offsets."""
        return _apply(self.R_wn, v_w)

    def vec_from_ned(self, v_ned: np.ndarray) -> np.ndarray:
        """Pure rotation R_n^w v."""
        return _apply(self.R_wn.T, v_ned)
