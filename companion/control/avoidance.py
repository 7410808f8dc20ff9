"""Collision avoidance by artificial potentials, Section 5: Eq. (35)-(42) and (A.1).

Every follower i is pulled to its desired trajectory by an attractive potential and pushed away
from each other UAV j (an obstacle p_{o,j}) inside the obstacle's radius r_o. The controller of
Eq. (40) returns the NED acceleration a_i of N followers with M obstacles each (arrays (N, M, 3)
with a validity mask (N, M)): the pairs and the attraction in plain floats per follower, the
repulsive sums of the close pairs vectorised.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from cloudtrack.scenario import AvoidanceConfig
from companion.control.formation import FormationTarget

MIN_DISTANCE_M = 1e-3
"""Distances below this are evaluated at this distance, so the repulsive terms stay finite
(their direction is zero at d = 0 exactly)."""


def _norm(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...i,...i->...", x, x))


# --------------------------------------------------------------------------- attractive


def attractive_potential(e: np.ndarray, k_a: float, r_a: float) -> np.ndarray:
    """Attractive potential of the tracking error e = p_i - p_{d,i}, (..., 3) -> (...).

    Eq. (35) generalised so that it is continuous in value and gradient for any r_a:
    1/2 k_a |e|^2 for |e| <= r_a, and k_a r_a |e| - 1/2 k_a r_a^2 outside. Its gradient equals
    Eq. (36)'s for r_a = 1 (the paper's choice); Eq. (35) as printed, k_a |e| outside, jumps in
    value at r_a unless r_a = 2 and in gradient unless r_a = 1.
    """
    n = _norm(np.asarray(e, dtype=float))
    return np.where(n <= r_a, 0.5 * k_a * n**2, k_a * r_a * n - 0.5 * k_a * r_a**2)


def attractive_gradient(e: np.ndarray, k_a: float, r_a: float) -> np.ndarray:
    """Gradient of `attractive_potential`: k_a e inside r_a, k_a r_a e / |e| outside (Eq. 36,
    generalised: the cone's pull is bounded by k_a r_a); (..., 3) -> (..., 3)."""
    e = np.asarray(e, dtype=float)
    return k_a * e * (r_a / np.maximum(_norm(e)[..., None], r_a))  # r_a / r_a = 1 inside


# --------------------------------------------------------------------------- repulsive


def _repulsive_parts(d: np.ndarray, r_o: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """|d| clamped to MIN_DISTANCE_M, f = 1/|d| - 1/r_o, and the mask |d| < r_o (Eq. 37)."""
    n = np.maximum(_norm(d), MIN_DISTANCE_M)
    inside = n < r_o
    return n, np.where(inside, 1.0 / n - 1.0 / r_o, 0.0), inside


def repulsive_potential(d: np.ndarray, k_r: float, r_o: float) -> np.ndarray:
    """Eq. (37): 1/2 k_r (1/|d| - 1/r_o)^2 inside r_o, else 0; d = p_i - p_{o,j}, (..., 3) -> (...)."""
    _, f, _ = _repulsive_parts(np.asarray(d, dtype=float), r_o)
    return 0.5 * k_r * f**2


def repulsive_gradient(d: np.ndarray, k_r: float, r_o: float) -> np.ndarray:
    """Gradient of Eq. (37): -k_r d / |d|^3 (1/|d| - 1/r_o) inside r_o, else 0; (..., 3)."""
    d = np.asarray(d, dtype=float)
    n, f, _ = _repulsive_parts(d, r_o)
    return (-k_r * f / n**3)[..., None] * d


def _hessian_coefficients(d: np.ndarray, k_r: float, r_o: float) -> tuple[np.ndarray, np.ndarray]:
    """(alpha, beta) with the Hessian of Eq. (37) = alpha d d^T - beta I (A.1):
    alpha = k_r (1/|d|^6 + 3 f / |d|^5), beta = k_r f / |d|^3, both 0 outside r_o.

    A.1 checked by differentiating the gradient -k_r f d / |d|^3 once more, with
    grad f = -d / |d|^3 and grad (d / |d|^3) = I / |d|^3 - 3 d d^T / |d|^5."""
    n, f, inside = _repulsive_parts(d, r_o)
    alpha = np.where(inside, k_r * (1.0 / n**6 + 3.0 * f / n**5), 0.0)
    return alpha, k_r * f / n**3


def repulsive_hessian(d: np.ndarray, k_r: float, r_o: float) -> np.ndarray:
    """nabla^2 P_r of Appendix A, Eq. (A.1); (..., 3) -> (..., 3, 3), 0 outside r_o."""
    d = np.asarray(d, dtype=float)
    alpha, beta = _hessian_coefficients(d, k_r, r_o)
    return alpha[..., None, None] * d[..., :, None] * d[..., None, :] - beta[..., None, None] * np.eye(3)


def _hessian_times(d: np.ndarray, w: np.ndarray, k_r: float, r_o: float) -> np.ndarray:
    """nabla^2 P_r(d) w without forming the matrices; (..., 3), (..., 3) -> (..., 3)."""
    alpha, beta = _hessian_coefficients(d, k_r, r_o)
    return (alpha * np.einsum("...i,...i->...", d, w))[..., None] * d - beta[..., None] * w


# --------------------------------------------------------------------------- controller


def control(p: np.ndarray, v: np.ndarray, target: FormationTarget, obs_p: np.ndarray,
            obs_v: np.ndarray, obs_a: np.ndarray, obs_valid: np.ndarray,
            gains: AvoidanceConfig) -> np.ndarray:
    """The controller of Eq. (40): NED acceleration a_i of each follower, (N, 3), m/s^2.

    p, v: followers' NED position and velocity (N, 3). target: desired states with
    `.pos_ned_m`, `.vel_ned_mps`, `.acc_ned_mps2` (N, 3) (a FormationTarget). obs_p, obs_v,
    obs_a: each follower's M obstacles (N, M, 3); obs_valid (N, M) False for entries to ignore
    (self, stale, unknown; their values may be anything, NaN included).
    xi_i = gains.xi outside every valid obstacle's r_o and 0 inside Omega_o (Eq. 42).

    Plain floats follower by follower (numpy's cost per call on (N, 3) arrays was most of the
    time), in the order of the vectorised form's contractions; the repulsive sums of the (few)
    close pairs stay vectorised (`_repulsion`).
    """
    g = gains
    p, v = np.asarray(p, dtype=float), np.asarray(v, dtype=float)
    n = p.shape[0]
    pf, vf = p.reshape(n * 3).tolist(), v.reshape(n * 3).tolist()
    pd, vd, ad = (np.asarray(x, dtype=float).reshape(n * 3).tolist()
                  for x in (target.pos_ned_m, target.vel_ned_mps, target.acc_ned_mps2))
    obs = np.asarray(obs_p, dtype=float)
    m = obs.shape[1]
    of, valid = obs.reshape(n * m * 3).tolist(), np.asarray(obs_valid, dtype=bool).reshape(n * m).tolist()
    r_o2 = g.r_o**2
    xi = [g.xi] * n
    close = False
    for i in range(n):
        x, y, z = pf[3 * i:3 * i + 3]
        for k in range(3 * m * i, 3 * m * (i + 1), 3):
            if valid[k // 3]:
                dx, dy, dz = x - of[k], y - of[k + 1], z - of[k + 2]
                d2 = (dx * dx + dz * dz) + dy * dy  # the order of the contraction
                if d2 <= r_o2:  # in Omega_o: Eq. (42)
                    xi[i] = 0.0
                    close = close or d2 < r_o2
    acc = ad
    if close:
        d_all = p[:, None, :] - obs  # p_i - p_o,j, (N, M, 3)
        dist2 = np.einsum("nmi,nmi->nm", d_all, d_all)
        pairs = np.asarray(obs_valid, dtype=bool) & (dist2 < r_o2)
        a_d = np.asarray(target.acc_ned_mps2, dtype=float)
        acc = (a_d - _repulsion(pairs, d_all, v, np.asarray(target.vel_ned_mps, dtype=float), a_d,
                                obs_v, obs_a, g)).reshape(n * 3).tolist()
    out = []
    for i in range(n):  # Eq. (40) with the attractive gradient of Eq. (36), as generalised above
        e0, e1, e2 = pf[3 * i] - pd[3 * i], pf[3 * i + 1] - pd[3 * i + 1], pf[3 * i + 2] - pd[3 * i + 2]
        norm = math.sqrt((e0 * e0 + e2 * e2) + e1 * e1)
        pull = g.r_a / (norm if not g.r_a > norm else g.r_a)  # r_a / r_a = 1 inside
        for c, e in zip(range(3 * i, 3 * i + 3), (e0, e1, e2)):
            out.append((acc[c] - xi[i] * (vf[c] - vd[c])) - g.k_a * e * pull)
    return np.array(out, dtype=float).reshape(n, 3)


def _repulsion(close: np.ndarray, d_all: np.ndarray, v: np.ndarray, v_d: np.ndarray,
               a_d: np.ndarray, obs_v: np.ndarray, obs_a: np.ndarray,
               g: AvoidanceConfig) -> np.ndarray:
    """The sums over j of Eq. (40)'s repulsive terms, (N, 3). Only the (few) close pairs are
    evaluated: every repulsive term is zero outside r_o."""
    i, j = np.nonzero(close)
    d = d_all[i, j]
    o_v, o_a = np.asarray(obs_v, dtype=float)[i, j], np.asarray(obs_a, dtype=float)[i, j]
    grad_r = repulsive_gradient(d, g.k_r, g.r_o)
    dv_d = v_d[i] - o_v  # v_d,i - v_o,j
    hess_term = _hessian_times(d, v[i] - o_v, g.k_r, g.r_o) * np.einsum("ki,ki->k", dv_d, dv_d)[:, None]
    coupling = grad_r * np.einsum("ki,ki->k", dv_d, a_d[i] - o_a)[:, None]
    repulsion = np.zeros_like(v)
    np.add.at(repulsion, i, g.k * hess_term + 2.0 * g.k * coupling + grad_r)
    return repulsion


def neighbours_all_pairs(p: np.ndarray, v: np.ndarray,
                         a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Everyone else as obstacles: (obs_p, obs_v, obs_a) of shape (N, N-1, 3) and an all-True
    obs_valid (N, N-1), row i holding UAVs i+1, ..., N-1, 0, ..., i-1."""
    n = np.asarray(p).shape[0]
    if n < 2:
        empty = np.zeros((n, 0, 3))
        return empty, empty, empty, np.zeros((n, 0), dtype=bool)
    rows, valid = _others(n)
    return (np.asarray(p, dtype=float)[rows], np.asarray(v, dtype=float)[rows],
            np.asarray(a, dtype=float)[rows], valid)


@functools.lru_cache(maxsize=64)
def _others(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row i: i+1, ..., n-1, 0, ..., i-1, (n, n-1); and an all-True (n, n-1) mask (both read-only)."""
    rows = (np.arange(n)[:, None] + np.arange(1, n)[None, :]) % n
    valid = np.ones((n, n - 1), dtype=bool)
    rows.flags.writeable = valid.flags.writeable = False
    return rows, valid


def min_pairwise_distance(p: np.ndarray) -> float:
    """Smallest distance between any two of the positions p (N, 3), m (inf for N < 2)."""
    return closest_pair(p)[0]


def closest_pair(p: np.ndarray) -> tuple[float, int, int]:
    """The smallest distance between any two of the positions p (N, 3), m, and their rows
    i < j (the first such pair; inf, -1, -1 for N < 2; NaN if a position is). Plain floats:
    the simulation asks at every physics step, for a few UAVs."""
    rows = np.asarray(p, dtype=float).reshape(-1, 3).tolist()
    best, bi, bj = math.inf, -1, -1
    for i, (x, y, z) in enumerate(rows):
        for j in range(i + 1, len(rows)):
            u, v, w = rows[j]
            dx, dy, dz = x - u, y - v, z - w
            d2 = (dx * dx + dz * dz) + dy * dy  # the order of _norm's contraction
            if d2 < best:
                best, bi, bj = d2, i, j
            elif d2 != d2:
                return math.nan, i, j
    return math.sqrt(best), bi, bj
