"""Deconfliction by rule around a holder's circle (companion.control.safety): a searcher whose
way leads into a known holder's circle flies around it as a roundabout, before the filter.

Every holder circles its maximum clockwise seen from above: Eq. (12)-(13) put its heading at
chi_d = lambda + pi/2 + phi, a quarter turn clockwise of the bearing lambda from the maximum
(guidance.py), so the centre is always on its right. The circle's centre and r_d are on the bus
(`Rings`). The rule, for a follower bound by a ring (not its holder, not the group that released
it) that is outside the circle and within its altitude band:

- its *way* is its own position to its formation slot p_d, then the slot's own way over the
  filter's horizon T (p_d + (v_d - w) T, relative to the circle drifting with the wind w);
- when the way enters the keep-out disc of radius r_d + c about the centre, with the clearance
  c = 2 (d_s + margin), the lateral part of Eq. (40)'s command is replaced by a turn onto the
  disc's clockwise tangent (the centre on the right, as the holder has it): outside the disc
  the tangent from where it is, on the disc's edge its tangent, inside the keep-out (but outside
  the circle itself) the tangent turned outwards in proportion to how deep it is;
- the turn is Eq. (12) with its look-ahead chosen so that a right angle of heading error asks
  for the rate limit: a_lat = V omega_max sin(e) (saturated beyond 90 deg); the along-track and
  vertical parts of Eq. (40)'s command are kept;
- once the way clears the disc, Eq. (40) flies alone again: at the tangent the heading to the
  slot and the tangent agree, so nothing jumps;
- a follower inside the keep-out whose way ends farther from the centre than it is (a searcher
  just released on the circle, leaving) is left to Eq. (40): turning it onto the tangent would
  keep it beside the holder (over MAVLink, where its own group's release of the patch may come
  a tick after the holder's circle, that brought a searcher to 13.4 m of the new holder).

Why these choices. One sense for everyone (the holder's) makes the ring a roundabout: two
searchers going around the same ring never meet head-on on it, and a searcher on the ring only
overtakes the holder or is overtaken, at c from its circle. Starting when the way (not the
UAV) reaches the disc starts the turn a horizon early, when the tangent is a small heading
change, instead of meeting the holder at the last second. The clearance leaves the pair
threshold d_s + margin again between the route and the filter's wall (d_s + margin from the
circle), so the filter, which still guards every pair and the wall, rarely has to act.
Passing at another altitude band is allowed: beyond c above or below the circle the ring does
not bind.

Pure numpy, no I/O, no clock.
"""

from __future__ import annotations

import numpy as np

from companion.control.safety.params import Rings, SafetyParams


def clearance_m(prm: SafetyParams) -> float:
    """c: how far outside a holder's circle the roundabout runs, m."""
    return 2.0 * (prm.min_separation_m + prm.margin_m)


def _segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Horizontal distance of the points c from the segments a -> b, (..., 3) -> (...)."""
    u = (b - a)[..., :2]
    w = (c - a)[..., :2]
    uu = np.einsum("...i,...i->...", u, u)
    s = np.clip(np.einsum("...i,...i->...", w, u) / np.where(uu > 0, uu, 1.0), 0.0, 1.0)
    d = w - s[..., None] * u
    return np.sqrt(np.einsum("...i,...i->...", d, d))


def route_around_rings(pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, speed_mps: np.ndarray,
                       target_pos_ned_m: np.ndarray, target_vel_ned_mps: np.ndarray,
                       a_nom: np.ndarray, rings: Rings | None, prm: SafetyParams) -> np.ndarray:
    """Eq. (40)'s command a_nom (N, 3) with the roundabout rule (module docstring) applied to
    the followers whose way enters a bound ring's keep-out disc; the very array a_nom when it
    applies to none. p, v, target p_d, v_d (N, 3), speed (N,); rings (N, K, ...)."""
    if rings is None:
        return a_nom
    p = np.asarray(pos_ned_m, dtype=float)[:, None]  # (N, 1, 3)
    c = np.nan_to_num(np.asarray(rings.centre_ned_m, dtype=float))  # (N, K, 3)
    w = np.nan_to_num(np.asarray(rings.vel_ned_mps, dtype=float))
    r_d = np.asarray(rings.radius_m, dtype=float)
    cl = clearance_m(prm)
    r_k = r_d + cl
    d = p - c
    rho = np.hypot(d[..., 0], d[..., 1])
    bound = np.asarray(rings.valid, dtype=bool) & (rho >= r_d) & (np.abs(d[..., 2]) < cl)
    if not bound.any():
        return a_nom
    pd = np.asarray(target_pos_ned_m, dtype=float)[:, None]
    ahead = pd + (np.asarray(target_vel_ned_mps, dtype=float)[:, None] - w) * prm.horizon_s
    gap = np.minimum(_segment_distance(np.broadcast_to(p, c.shape), np.broadcast_to(pd, c.shape), c),
                     _segment_distance(np.broadcast_to(pd, c.shape), np.broadcast_to(ahead, c.shape), c))
    rho_ahead = np.hypot(ahead[..., 0] - c[..., 0], ahead[..., 1] - c[..., 1])
    leaving = (rho < r_k) & (rho_ahead > rho)  # a searcher released on the circle, going away
    enters = bound & (gap < r_k) & ~leaving
    rows = enters.any(axis=1)
    if not rows.any():
        return a_nom
    # the nearest ring whose disc the way enters, per follower
    k = np.where(enters, rho, np.inf).argmin(axis=1)[rows]
    i = np.nonzero(rows)[0]
    rho_i, rk_i, rd_i = rho[i, k], r_k[i, k], r_d[i, k]
    to_centre = -d[i, k]
    beta = np.arctan2(to_centre[:, 1], to_centre[:, 0])  # bearing of the centre
    outside = rho_i >= rk_i
    depth = np.clip((rk_i - rho_i) / np.maximum(rk_i - rd_i, 1e-9), 0.0, 1.0)
    chi_c = np.where(outside, beta - np.arcsin(np.minimum(rk_i / np.maximum(rho_i, 1e-9), 1.0)),
                     beta - 0.5 * np.pi - 0.5 * np.pi * depth)
    v = np.asarray(vel_ned_mps, dtype=float)[i]
    chi = np.arctan2(v[:, 1], v[:, 0])
    e = (chi - chi_c + np.pi) % (2.0 * np.pi) - np.pi
    s = np.where(np.abs(e) > 0.5 * np.pi, np.sign(e), np.sin(e))
    V = np.asarray(speed_mps, dtype=float)[i]
    a_lat = -V * prm.omega_max_rps * s
    right = np.stack([-np.sin(chi), np.cos(chi), np.zeros_like(chi)], -1)  # horizontal, right of v
    a = np.array(a_nom, dtype=float, copy=True)
    a_i = a[i]
    a[i] = a_i + (a_lat - np.einsum("ni,ni->n", a_i, right))[:, None] * right
    return a
