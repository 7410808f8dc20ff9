"""Collision avoidance by artificial potentials, Section 5: Eq. (35)-(42) and (A.1).

Every follower i is pulled to its desired trajectory by an attractive potential and pushed away
from each other UAV j (an obstacle p_{o,j}) inside the obstacle's radius r_o. The controller of
Eq. (40) returns the NED acceleration a_i of N followers with M obstacles each (arrays (N, M, 3)
with a validity mask (N, M)), compiled (cloudtrack.jit: numpy's cost per call on (N, 3) arrays
was most of its time) with the arithmetic of the vectorised potentials below, operation for
operation, so that it computes the same doubles.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from cloudtrack.jit import f64, njit, pow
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


# --------------------------------------------------------------------------- controller


def control(p: np.ndarray, v: np.ndarray, target: FormationTarget, obs_p: np.ndarray,
            obs_v: np.ndarray, obs_a: np.ndarray, obs_valid: np.ndarray,
            gains: AvoidanceConfig) -> np.ndarray:
    """The controller of Eq. (40): NED acceleration a_i of each follower, (N, 3), m/s^2
    (`control_parts`, its first part)."""
    return control_parts(p, v, target, obs_p, obs_v, obs_a, obs_valid, gains)[0]


def control_parts(p: np.ndarray, v: np.ndarray, target: FormationTarget, obs_p: np.ndarray,
                  obs_v: np.ndarray, obs_a: np.ndarray, obs_valid: np.ndarray,
                  gains: AvoidanceConfig) -> tuple[np.ndarray, np.ndarray]:
    """The controller of Eq. (40): NED acceleration a_i of each follower, (N, 3), m/s^2, and
    the sum of its repulsive terms in it, (N, 3) (a_i plus it is the formation's own law:
    a_d - xi (v - v_d) - the attraction).

    p, v: followers' NED position and velocity (N, 3). target: desired states with
    `.pos_ned_m`, `.vel_ned_mps`, `.acc_ned_mps2` (N, 3) (a FormationTarget). obs_p, obs_v,
    obs_a: each follower's M obstacles (N, M, 3); obs_valid (N, M) False for entries to ignore
    (self, stale, unknown; their values may be anything, NaN included).
    xi_i = gains.xi outside every valid obstacle's r_o and 0 inside Omega_o (Eq. 42).

    Compiled, follower by follower and pair by pair: Omega_o (`_omega_o`), the repulsive sums
    of the (few) pairs within r_o (`_repulsion`), the attraction (`_eq40`).
    """
    g = gains
    p, v = f64(p), f64(v)
    obs = f64(obs_p)
    n = p.shape[0]
    xi = np.empty(n)
    valid = f64(obs_valid, np.bool_)
    close = _omega_o(p, obs, valid, g.r_o**2, g.xi, xi)
    a_d = f64(target.acc_ned_mps2)
    v_d = f64(target.vel_ned_mps)
    acc = a_d
    repulsion = np.zeros((n, 3))
    if close:
        _repulsion(p, v, v_d, a_d, obs, f64(obs_v), f64(obs_a), valid, g.k, g.k_r, g.r_o,
                   repulsion)
        acc = a_d - repulsion
    out = np.empty((n, 3))
    _eq40(p, v, f64(target.pos_ned_m), v_d, acc, xi, g.k_a, g.r_a, out)
    return out, repulsion


@njit("b1(f8[:, ::1], f8[:, :, ::1], b1[:, ::1], f8, f8, f8[::1])")
def _omega_o(P, OBS, VALID, r_o2, xi_gain, xi):  # pragma: no cover (compiled)
    """Eq. (42): xi[i] = 0 for a follower within r_o of a valid obstacle (|d| <= r_o: in
    Omega_o), else xi_gain; whether any valid pair is strictly inside r_o (where the repulsive
    terms are not 0). |d|^2 in the order of the contraction of `_norm`."""
    close = False
    for i in range(P.shape[0]):
        xi[i] = xi_gain
        x, y, z = P[i, 0], P[i, 1], P[i, 2]
        for j in range(OBS.shape[1]):
            if VALID[i, j]:
                dx, dy, dz = x - OBS[i, j, 0], y - OBS[i, j, 1], z - OBS[i, j, 2]
                d2 = (dx * dx + dz * dz) + dy * dy
                if d2 <= r_o2:
                    xi[i] = 0.0
                    close = close or d2 < r_o2
    return close


@njit("void(f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[::1], f8, f8, f8[:, ::1])")
def _eq40(P, V, PD, VD, ACC, XI, k_a, r_a, out):  # pragma: no cover (compiled)
    """Eq. (40) with the attractive gradient of Eq. (36), as generalised above: a_d (less the
    repulsive sums: ACC) - xi (v - v_d) - k_a e min(1, r_a / |e|)."""
    for i in range(P.shape[0]):
        e0, e1, e2 = P[i, 0] - PD[i, 0], P[i, 1] - PD[i, 1], P[i, 2] - PD[i, 2]
        norm = math.sqrt((e0 * e0 + e2 * e2) + e1 * e1)
        pull = r_a / (norm if not r_a > norm else r_a)  # r_a / r_a = 1 inside
        out[i, 0] = (ACC[i, 0] - XI[i] * (V[i, 0] - VD[i, 0])) - k_a * e0 * pull
        out[i, 1] = (ACC[i, 1] - XI[i] * (V[i, 1] - VD[i, 1])) - k_a * e1 * pull
        out[i, 2] = (ACC[i, 2] - XI[i] * (V[i, 2] - VD[i, 2])) - k_a * e2 * pull


@njit("void(f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1], f8[:, :, ::1], "
      "f8[:, :, ::1], b1[:, ::1], f8, f8, f8, f8[:, ::1])")
def _repulsion(P, V, VD, AD, OBS, OV, OA, VALID, k, k_r, r_o, out):  # pragma: no cover (compiled)
    """Into out (zeros, (N, 3)): the sums over j of Eq. (40)'s repulsive terms,
    k nabla^2 P_r (v_i - v_o,j) |v_d,i - v_o,j|^2 + 2 k nabla P_r (v_d,i - v_o,j) . (a_d,i - a_o,j)
    + nabla P_r, with d = p_i - p_o,j, over the valid pairs within r_o (every term is zero
    outside). Eq. (37)'s gradient and (A.1)'s Hessian times a vector as `repulsive_gradient`
    and `_hessian_coefficients` compute them, operation for operation (|d| clamped to
    MIN_DISTANCE_M, x ** 3, 5, 6 as libm's pow, the 3-vectors' dot products in the order of
    `_norm`'s contraction)."""
    r_o2 = pow(r_o, 2.0)  # r_o ** 2, as the pairs were chosen (`control`)
    for i in range(P.shape[0]):
        for j in range(OBS.shape[1]):
            if not VALID[i, j]:
                continue
            d0, d1, d2 = P[i, 0] - OBS[i, j, 0], P[i, 1] - OBS[i, j, 1], P[i, 2] - OBS[i, j, 2]
            dd = (d0 * d0 + d2 * d2) + d1 * d1
            if not dd < r_o2:
                continue
            norm = math.sqrt(dd)
            norm = norm if not norm < MIN_DISTANCE_M else MIN_DISTANCE_M
            inside = norm < r_o
            f = 1.0 / norm - 1.0 / r_o if inside else 0.0
            n3 = pow(norm, 3.0)
            grad = -k_r * f / n3  # nabla P_r = grad d (Eq. 37)
            alpha = k_r * (1.0 / pow(norm, 6.0) + 3.0 * f / pow(norm, 5.0)) if inside else 0.0
            beta = k_r * f / n3  # (A.1): alpha d d^T - beta I
            w0, w1, w2 = V[i, 0] - OV[i, j, 0], V[i, 1] - OV[i, j, 1], V[i, 2] - OV[i, j, 2]
            u0, u1, u2 = VD[i, 0] - OV[i, j, 0], VD[i, 1] - OV[i, j, 1], VD[i, 2] - OV[i, j, 2]
            b0, b1, b2 = AD[i, 0] - OA[i, j, 0], AD[i, 1] - OA[i, j, 1], AD[i, 2] - OA[i, j, 2]
            dw = alpha * ((d0 * w0 + d2 * w2) + d1 * w1)
            uu = (u0 * u0 + u2 * u2) + u1 * u1
            ub = (u0 * b0 + u2 * b2) + u1 * b1
            h0, h1, h2 = (dw * d0 - beta * w0) * uu, (dw * d1 - beta * w1) * uu, (dw * d2 - beta * w2) * uu
            g0, g1, g2 = grad * d0, grad * d1, grad * d2
            out[i, 0] += k * h0 + 2.0 * k * (g0 * ub) + g0
            out[i, 1] += k * h1 + 2.0 * k * (g1 * ub) + g1
            out[i, 2] += k * h2 + 2.0 * k * (g2 * ub) + g2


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
    i < j (the first such pair; inf, -1, -1 for N < 2; NaN if a position is). Compiled
    (`_closest_pair`): the simulation asks at every physics step, for a few UAVs."""
    d2, i, j = _closest_pair(f64(np.asarray(p, dtype=float).reshape(-1, 3)))
    return math.sqrt(d2), i, j


@njit("Tuple((f8, i8, i8))(f8[:, ::1])")
def _closest_pair(P):  # pragma: no cover (compiled)
    """`closest_pair`'s squared distance and rows, |d|^2 in the order of `_norm`'s contraction;
    at the first NaN distance, NaN and that pair."""
    best, bi, bj = math.inf, -1, -1
    for i in range(P.shape[0]):
        x, y, z = P[i, 0], P[i, 1], P[i, 2]
        for j in range(i + 1, P.shape[0]):
            dx, dy, dz = x - P[j, 0], y - P[j, 1], z - P[j, 2]
            d2 = (dx * dx + dz * dz) + dy * dy
            if d2 < best:
                best, bi, bj = d2, i, j
            elif d2 != d2:
                return math.nan, i, j
    return best, bi, bj
