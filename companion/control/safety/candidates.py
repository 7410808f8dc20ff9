"""The candidate commands of the safety filter and the rule that picks one
(companion.control.safety, steps 2-3): turn rates over [-omega_max, omega_max] times
along-track accelerations within the airframe's limits, ranked by tier, side and distance from
the nominal command."""

from __future__ import annotations

import numpy as np

from companion.control.safety.params import SafetyParams
from companion.control.safety.prediction import norm

N_TURN_RATES = 9
"""Candidate turn rates, evenly spaced over [-omega_max, omega_max] (0 and both limits in)."""
_TURN_GRID = np.linspace(-1.0, 1.0, N_TURN_RATES)
REFINE_POINTS = 4
"""Points tried on the segment from the nominal to the chosen candidate (step 2)."""
SENSE_AXIS = np.array([2.0, 1.0, 0.0]) / np.sqrt(5.0)
"""The horizontal direction of the vertical rule (vertical_sense): off the cardinal and
diagonal axes, along which scripted and surveyed tracks line up (an east-west head-on has no
north component to compare)."""



def vertical_sense(vel_ned_mps: np.ndarray, other_vel_ned_mps: np.ndarray) -> np.ndarray:
    """The vertical rule, (n,): -1 (climb: up along the velocity frame's z) for the UAV whose
    velocity has the larger component along SENSE_AXIS than the other's, +1 (descend) for the
    other. Antisymmetric, so the two of a pair, each deciding alone, part vertically instead
    of mirroring each other (the semicircular rule of cruising levels, on the pair's relative
    velocity)."""
    d = (np.asarray(vel_ned_mps, dtype=float) - other_vel_ned_mps) @ SENSE_AXIS
    return np.where(d > 0.0, -1.0, 1.0)


def path_room(R_vn: np.ndarray, speed: np.ndarray, a_y: np.ndarray,
              prm: SafetyParams) -> tuple[np.ndarray, np.ndarray]:
    """one.path_room for n frames (n, 3, 3), speeds (n,) and lateral accelerations (n, R):
    (lo, hi), (n, R) each."""
    r20, r21, r22 = (R_vn[:, 2, j][:, None] for j in range(3))
    k = (speed / prm.horizon_s)[:, None]
    up = k * (prm.sin_path_max - np.maximum(-r20, 0.0))
    down = k * (prm.sin_path_max - np.maximum(r20, 0.0))
    pos = r22 > 0.0
    den = np.where(pos, r22, 1.0)
    return (np.where(pos, (-up - r21 * a_y) / den, -np.inf),
            np.where(pos, (down - r21 * a_y) / den, np.inf))


def candidates(R_vn: np.ndarray, speed: np.ndarray, a_nom: np.ndarray, sense: np.ndarray,
               prm: SafetyParams) -> np.ndarray:
    """Velocity-frame accelerations within the limits (module docstring, step 3), (n, C, 3) NED:
    along-track {nominal, brake, thrust} x vertical {nominal, the rate limit's room in the
    `sense` (n,) of the vertical rule} x the turn rates, the vertical part within the flight
    path's room over the horizon (one.path_room: the allocation keeps the path inside
    +-gamma_max, so a climb or dive predicted beyond it would be an escape never flown)."""
    w, V = prm.omega_max_rps, speed[:, None]
    a_v = np.einsum("nji,nj->ni", R_vn, a_nom)
    r = w * _TURN_GRID[None, :]
    q_room = np.sqrt(np.maximum(w * w - r * r, 0.0)) * V  # |a_z| the turn leaves, (n, R)
    a_z = np.stack([np.clip(a_v[:, 2:3], -q_room, q_room), sense[:, None] * q_room], 1)
    lo, hi = path_room(R_vn, speed, V * r, prm)  # (n, R) each
    a_z = np.clip(np.clip(a_z, lo[:, None], hi[:, None]), -q_room[:, None], q_room[:, None])
    brake = prm.drag_coeff_per_m * speed**2
    push = prm.thrust_accel_mps2 - brake
    vdots = np.stack([np.clip(a_v[:, 0], -brake, push), -brake, push], 1)  # (n, 3)
    n = len(speed)
    cand_v = np.empty((n, 3, 2, N_TURN_RATES, 3))
    cand_v[..., 0] = vdots[:, :, None, None]
    cand_v[..., 1] = (V * r)[:, None, None, :]
    cand_v[..., 2] = a_z[:, None]
    return np.einsum("nij,ncj->nci", R_vn, cand_v.reshape(n, -1, 3))


TIERS = ("all", "pairs", "d_s", "least-bad")
"""What a candidate is asked to meet, in order: every threshold (rings included); the pairs'
thresholds; d_s on every pair (a pair already inside d_s: not closing); the largest d_s slack."""


def cost(R_vn: np.ndarray, cand: np.ndarray, a0: np.ndarray, prm: SafetyParams) -> np.ndarray:
    """|a - a_nom|, plus 2 V omega_max (more than any turn costs) for turning left of the
    nominal command: the rule of the air, so that two UAVs resolving a conflict at once (each
    predicting the other on its present path) both turn right, tick after tick, instead of
    mirroring each other's choice; (n, C)."""
    return (norm(cand - a0[:, None])
            + np.where(left_of(R_vn, cand, a0), 2.0 * prm.omega_max_rps * prm.v_max_mps, 0.0))


def left_of(R_vn: np.ndarray, cand: np.ndarray, a0: np.ndarray) -> np.ndarray:
    """(n, C): the candidate turns left of the nominal command."""
    right = R_vn[..., 1]  # the velocity frame's y axis in NED, (n, 3)
    lat = np.einsum("nj,ncj->nc", right, cand)
    return lat < np.einsum("nj,nj->n", right, a0)[:, None] - 1e-9


def pick(slack: np.ndarray, cost: np.ndarray, left: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row (the candidate, the tier it meets): the nearest the nominal among the candidates
    of the first pool any candidate is in, the pools in order (every tier but the last) x
    (turning right of the nominal or straight on, turning left): the margin before the side;
    else the largest d_s slack (ties: the nearest). Measured with the side first: a UAV
    passing a neighbour on its right climbed past it at d_s rather than turn left at d_s +
    margin, and the climb's loss of speed to gravity (not in the prediction) took it 9 mm
    inside d_s."""
    met = slack[..., :-1] >= 0.0  # (n, C, 3)
    pools = np.stack([met & ~left[..., None], met & left[..., None]], axis=3)  # (n, C, 3, 2)
    any_met = pools.reshape(met.shape[:2] + (-1,)).any(axis=1)  # (n, 6): tier-major
    first = np.where(any_met.any(axis=1), any_met.argmax(axis=1), -1)
    rows = np.arange(slack.shape[0])
    hard = slack[..., -1]
    least = hard >= hard.max(axis=1, keepdims=True) - 1e-6
    f = np.maximum(first, 0)
    pool = np.where((first >= 0)[:, None], pools[rows, :, f // 2, f % 2], least)
    tier = np.where(first >= 0, f // 2, len(TIERS) - 1)
    return np.where(pool, cost, np.inf).argmin(axis=1), tier
