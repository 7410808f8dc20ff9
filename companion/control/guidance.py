"""The virtual leader's guidance: gradient to heading and climb commands, Eq. (11)-(26).

The leader lives in the wind frame, where the particle cloud is static (Section 2.2). From the
density gradient at the leader, Eq. (25)-(26) give the line-of-sight angle lambda and the
desired flight-path angle gamma_d; the look-ahead law (13) turns the leader onto the holding
circle of radius r_d around the maximum, (14) levels it at the maximum's altitude, and the
filters (16)-(17) with the kinematics (20) move it.

Eq. (13) is used with the sign that (12) gives with chi_d = lambda + pi/2 + phi,
sin(chi - lambda - pi/2 - phi) = -cos(chi - lambda - phi), so
    a_chi = +2 V^2 cos(chi - lambda - phi) / L1;
the printed minus sign makes the leader spiral away (DESIGN.md, tests/control/test_guidance.py).
On the circle chi = lambda + pi/2 and a_chi = 2 V^2 sin(phi) / L1 = V^2 / r_d: the turn rate
that flies exactly r_d.
"""

from __future__ import annotations

import math

import numpy as np

from cloudtrack.geometry import wrap_pi
from cloudtrack.scenario import GuidanceConfig
from companion.control.leader import LeaderState


class UndefinedDirectionError(ValueError):
    """The gradient is zero, so it gives no line of sight (Eq. 25-26)."""


# --------------------------------------------------------------------------- the laws


def los_angles(grad_w: np.ndarray) -> tuple[float, float]:
    """(lambda, gamma_d) from the gradient at one leader, shape (3,): Eq. (25) with atan2, Eq. (26).

    lambda = atan2(dP/dy, dP/dx) - pi is the bearing of the leader seen from the maximum;
    gamma_d = -asin(dP/dz / |grad P|) climbs towards a maximum above (z down).
    """
    gx, gy, gz = np.asarray(grad_w, dtype=float).reshape(3).tolist()
    norm = math.sqrt(gx * gx + gy * gy + gz * gz)
    if norm == 0.0 or not math.isfinite(norm):
        raise UndefinedDirectionError(f"gradient {grad_w!r} has no direction")
    lam = wrap_pi(math.atan2(gy / norm, gx / norm) - math.pi)  # Eq. (25)
    gamma_d = -math.asin(min(max(gz / norm, -1.0), 1.0))  # Eq. (26)
    return lam, gamma_d


def a_chi_circle(chi: float, lam: float, params: GuidanceConfig) -> float:
    """Eq. (13), sign corrected: lateral acceleration (m/s^2) onto the holding circle."""
    V = params.speed_mps
    return 2.0 * V**2 * math.cos(chi - lam - params.phi_rad) / params.L1_m


def a_chi_heading(chi: float, chi_d: float, params: GuidanceConfig) -> float:
    """Eq. (12): lateral acceleration (m/s^2) towards the commanded heading chi_d.

    The error is wrapped to [-pi, pi); beyond +-90 deg the command saturates at 2 V^2 / L1
    (where sin would fall back towards its unstable zero at 180 deg), so that a commanded
    reversal turns at the full rate instead of resting on the wrong heading.
    """
    e = wrap_pi(chi - chi_d)
    s = math.copysign(1.0, e) if abs(e) > math.pi / 2 else math.sin(e)
    return -2.0 * params.speed_mps**2 * s / params.L1_m


def a_gamma(gamma: float, gamma_d: float, params: GuidanceConfig) -> float:
    """Eq. (14): acceleration (m/s^2) normal to the path in the vertical plane towards gamma_d."""
    return -2.0 * params.speed_mps**2 * math.sin(gamma - gamma_d) / params.L2_m


# --------------------------------------------------------------------------- the leader's motion


def _filtered_angle(angle0: float, rate0: float, rate_r: float, T_s: float, t_s: float
                    ) -> tuple[float, float]:
    """Exact solution of Eq. (16)/(17) with rate_r held: (angle(t), rate(t))."""
    decay = math.exp(-t_s / T_s)
    rate = rate_r + (rate0 - rate_r) * decay
    angle = angle0 + rate_r * t_s + (rate0 - rate_r) * T_s * (1.0 - decay)
    return angle, rate


def leader_step(
    leader: LeaderState, chi_dot_r: float, gamma_dot_r: float, params: GuidanceConfig, dt_s: float
) -> LeaderState:
    """Advance the leader by dt_s with the reference rates of Eq. (15) held over the step.

    The filters (16)-(17) are integrated exactly; the position integral of (20) over the
    exact angle trajectories uses Simpson's rule (error O(dt^5) a step, so the holding circle
    closes). gamma is held within +-gamma_max: at the bound its rate is zeroed while the
    reference pushes outward. The returned state carries chi_ddot and gamma_ddot of (16)-(17)
    at the new time, as Eq. (19) needs. Scalar arithmetic: one leader, three Simpson nodes.
    """
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
    g_max, V = params.gamma_max_rad, leader.speed_mps
    v = []  # Eq. (20) at the Simpson nodes 0, dt/2, dt
    for tau in (0.0, 0.5 * dt_s, dt_s):
        chi, chi_dot = _filtered_angle(leader.chi, leader.chi_dot, chi_dot_r, params.T_chi_s, tau)
        gamma, gamma_dot = _filtered_angle(leader.gamma, leader.gamma_dot, gamma_dot_r,
                                           params.T_gamma_s, tau)
        gamma = min(max(gamma, -g_max), g_max)
        cg = math.cos(gamma)
        v.append((V * (math.cos(chi) * cg), V * (math.sin(chi) * cg), V * -math.sin(gamma)))
    h = dt_s / 6.0
    pos = np.array([p + h * (a + 4.0 * b + c)
                    for p, a, b, c in zip(np.asarray(leader.pos_w_m, dtype=float).tolist(), *v)])

    gamma_ddot = -(gamma_dot - gamma_dot_r) / params.T_gamma_s  # Eq. (17)
    if abs(gamma) >= g_max and gamma_dot_r * gamma > 0.0:
        gamma_dot = gamma_ddot = 0.0
    return LeaderState(
        t_s=leader.t_s + dt_s,
        pos_w_m=pos,
        chi=wrap_pi(chi),
        gamma=gamma,
        chi_dot=chi_dot,
        gamma_dot=gamma_dot,
        chi_ddot=-(chi_dot - chi_dot_r) / params.T_chi_s,  # Eq. (16)
        gamma_ddot=gamma_ddot,
        speed_mps=leader.speed_mps,
    )


def floor_gamma(leader: LeaderState, floor_m: float, params: GuidanceConfig) -> float:
    """The steepest descent a leader may be asked for at its height above `floor_m` (the
    lowest altitude, -z, it may reach): -dh / (4 V tau), climbing back where dh < 0.

    Eq. (14) turns gamma towards gamma_d at the rate 2 V / L2 and Eq. (17) lags it by T_gamma,
    so gamma follows gamma_d with tau = L2 / (2 V) + T_gamma; with dh' = V gamma and
    gamma_d = -dh / (V T_a), dh obeys tau dh'' + dh' + dh / T_a = 0, critically damped for
    T_a = 4 tau: a leader diving at gamma_max levels off onto the floor without passing it,
    and within gamma_max (4 V tau) of it, 67 m on the paper's leader (L2 80 m, V 16 m/s,
    T_gamma 0.5 s), it is not asked to dive any steeper than that. Above, the bound is past
    -gamma_max and changes nothing."""
    dh = -float(leader.pos_w_m[2]) - floor_m
    return -dh / (2.0 * params.L2_m + 4.0 * leader.speed_mps * params.T_gamma_s)


def _bounded_gamma_d(gamma_d: float, leader: LeaderState, params: GuidanceConfig,
                     floor_m: float) -> float:
    """gamma_d within +-gamma_max and above the floor's bound (`floor_gamma`)."""
    g_max = params.gamma_max_rad
    return min(max(gamma_d, -g_max, floor_gamma(leader, floor_m, params)), g_max)


def track_gradient(
    leader: LeaderState, grad_w: np.ndarray, params: GuidanceConfig, dt_s: float,
    gamma_bias_rad: float = 0.0, floor_m: float = -math.inf,
) -> LeaderState:
    """One step of gradient following into the holding circle: (25)-(26) -> (13), (14) -> (15).
    gamma_bias_rad: added to Eq. (26)'s gamma_d (a flat formation's altitude weave,
    companion.control.weave); floor_m: the lowest altitude the leader is led to
    (`floor_gamma`)."""
    lam, gamma_d = los_angles(grad_w)
    gamma_d = _bounded_gamma_d(gamma_d + gamma_bias_rad, leader, params, floor_m)
    a_chi = a_chi_circle(leader.chi, lam, params)
    a_gam = a_gamma(leader.gamma, gamma_d, params)
    V = params.speed_mps
    return leader_step(leader, float(a_chi) / V, float(a_gam) / V, params, dt_s)  # Eq. (15)


def fly_heading(
    leader: LeaderState, chi_d: float, gamma_d: float, params: GuidanceConfig, dt_s: float,
    gamma_bias_rad: float = 0.0, floor_m: float = -math.inf,
) -> LeaderState:
    """One step towards a commanded heading and flight-path angle: (12), (14) -> (15);
    gamma_bias_rad and floor_m as in `track_gradient`."""
    gamma_d = _bounded_gamma_d(float(gamma_d) + gamma_bias_rad, leader, params, floor_m)
    a_chi = a_chi_heading(leader.chi, chi_d, params)
    a_gam = a_gamma(leader.gamma, gamma_d, params)
    V = params.speed_mps
    return leader_step(leader, float(a_chi) / V, float(a_gam) / V, params, dt_s)  # Eq. (15)


def initial_leader(
    pos_w_m: np.ndarray, chi: float, gamma: float, speed_mps: float, t_s: float
) -> LeaderState:
    """A leader at rest in its turn and climb rates (chi_dot = gamma_dot = 0)."""
    return LeaderState(
        t_s=float(t_s),
        pos_w_m=np.array(pos_w_m, dtype=float).reshape(3),
        chi=wrap_pi(chi),
        gamma=float(gamma),
        chi_dot=0.0,
        gamma_dot=0.0,
        speed_mps=float(speed_mps),
    )


# --------------------------------------------------------------------------- Section 3.1


def maximum_estimate(pos_w: np.ndarray, grad_w: np.ndarray, r_d: float) -> np.ndarray:
    """Section 3.1: p_m = p_l + r_d grad / |grad|, for a leader on the holding circle.

    Vectorised: pos_w and grad_w of shape (..., 3).
    """
    g = np.asarray(grad_w, dtype=float)
    norm = np.sqrt(np.add.reduce(g * g, axis=-1, keepdims=True))  # np.linalg.norm's own sum
    if (norm == 0.0).any():
        raise UndefinedDirectionError("a zero gradient points at no maximum")
    return np.asarray(pos_w, dtype=float) + r_d * g / norm


def patch_estimate(density, grad_w: np.ndarray, r_d: float) -> tuple:
    """(A, sigma) of the Gaussian patch, Eq. (23)-(24), seen at distance r_d from its centre.

    With P = A/2 exp(-r_d^2 / sigma^2), Eq. (24) gives |grad P| = 2 r_d P / sigma^2, so
    sigma^2 = 2 r_d P / |grad P| and A = 2 P exp(r_d^2 / sigma^2). Vectorised over (...,) / (..., 3).
    """
    P = np.asarray(density, dtype=float)
    gnorm = np.linalg.norm(np.asarray(grad_w, dtype=float), axis=-1)
    if np.any(P <= 0.0) or np.any(gnorm <= 0.0):
        raise ValueError("patch_estimate needs a positive density and a nonzero gradient")
    sigma2 = 2.0 * r_d * P / gnorm
    return 2.0 * P * np.exp(r_d**2 / sigma2), np.sqrt(sigma2)
