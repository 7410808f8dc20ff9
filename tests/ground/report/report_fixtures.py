"""A synthetic run with known answers, shared by the report tests."""

import math

import numpy as np

from ground.report.record import HolderRecord, RunRecord

DT_S = 0.05
T_END_S = 200.0
YAW = math.radians(30.0)
R_WN = np.array([[math.cos(YAW), -math.sin(YAW), 0.0], [math.sin(YAW), math.cos(YAW), 0.0], [0.0, 0.0, 1.0]])
WIND_NED = np.array([1.0, 0.5, 0.0])
CENTER_W = np.array([1000.0, 1000.0, -100.0])
HEIGHT_ABOVE_M = 3.0
"""UAV 3's height above CENTER_W on its measured orbits."""
OTHER_MAX_W = np.array([-800.0, 0.0, -100.0])
T_FOUND_S = 20.0
OMEGA = 0.2
"""rad/s: UAV 3's bearing rate around CENTER_W after the hand-off."""
T_ORBIT_DONE_S = T_FOUND_S + 2.0 * math.pi / OMEGA
CLOSEST_T_S = 49.65
CLOSEST_M = math.hypot(3.5, 3.5)


def synthetic_paths_w(t):
    """(T, 3, 3) wind-frame paths: UAVs 1 and 2 cross with a closest approach of 4.95 m at
    t = 49.65 s; UAV 3 circles CENTER_W from T_FOUND_S, at 120 m during its first orbit, then at
    80 + 2 sin(7 theta) m (mean 80, std sqrt(2)) and 3 m above it."""
    p = np.zeros((t.size, 3, 3))
    p[:, 0] = np.stack([-500.0 + 10.0 * t, np.zeros_like(t), np.full_like(t, -100.0)], -1)
    p[:, 1] = np.stack([np.zeros_like(t), -493.0 + 10.0 * t, np.full_like(t, -100.0)], -1)
    theta = OMEGA * np.maximum(t - T_FOUND_S, 0.0)
    r = np.where(t < T_ORBIT_DONE_S, 120.0, 80.0 + 2.0 * np.sin(7.0 * theta))
    up = np.where(t < T_ORBIT_DONE_S, 0.0, HEIGHT_ABOVE_M)
    p[:, 2] = CENTER_W + np.stack([r * np.cos(theta), r * np.sin(theta), -up], -1)
    before = t < T_FOUND_S  # flying in from the north, along the radius the circle starts on
    p[before, 2] = CENTER_W + np.stack([120.0 + 5.0 * (T_FOUND_S - t[before]), 0.0 * t[before],
                                        0.0 * t[before]], -1)
    return p


def synthetic_record(converged_t_s=60.0, wall_time_s=10.0) -> RunRecord:
    t = np.round(np.arange(0.0, T_END_S + DT_S / 2, DT_S), 10)
    p_w = synthetic_paths_w(t)
    p_ned = p_w @ R_WN.T + t[:, None, None] * WIND_NED  # Eq. (2): p^n = p_nw(t) + R_w^n p^w
    p_ned[t < 5.0, 1] = np.nan  # UAV 2 unknown for the first 5 s
    return RunRecord(
        t_s=t,
        pos_ned_m=p_ned,
        uav_ids=np.array([1, 2, 3]),
        R_wn=R_WN,
        wind_vel_ned_mps=WIND_NED,
        maxima_true_w_m=np.stack([OTHER_MAX_W, CENTER_W]),
        holders=(HolderRecord(3, CENTER_W + np.array([0.5, -0.5, 0.0]), T_FOUND_S),),
        r_d_m=80.0,
        r_o_m=20.0,
        converged_t_s=converged_t_s,
        wall_time_s=wall_time_s,
    )
