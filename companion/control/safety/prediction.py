"""Predicted paths over the horizon (companion.control.safety): the constant velocity-frame
acceleration motion every path is, the closest approach along sampled chords, the distance to
a holder's circle, and the cheap bound that clears a pair without predicting it."""

from __future__ import annotations

import numpy as np

from companion.control.safety.params import SafetyParams


def norm(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...i,...i->...", x, x))


def motion(p: np.ndarray, v: np.ndarray, a: np.ndarray, t_s: np.ndarray,
           prm: SafetyParams) -> tuple[np.ndarray, np.ndarray]:
    """(positions, velocities) at the times t_s (from 0, increasing; (T,)) under a constant
    velocity-frame acceleration a: along-track dV/dt with the speed held in [v_min, v_max]
    (or where it is if outside), and a constant turn at |a_perp| / V in the plane of v and
    a_perp. (..., 3) each -> (..., T, 3) twice. A vehicle at rest (a stale neighbour) stays
    where it is. Positions by the trapezoid rule over the given times."""
    t = np.asarray(t_s, dtype=float)
    V = norm(v)
    moving = V > 1e-9
    Vs = np.where(moving, V, 1.0)
    e_v = v / Vs[..., None]
    a_t = np.einsum("...i,...i->...", a, e_v)
    a_perp = a - a_t[..., None] * e_v
    lat = norm(a_perp)
    e_y = a_perp / np.where(lat > 1e-12, lat, 1.0)[..., None]
    th = (lat / Vs)[..., None] * t
    lo, hi = np.minimum(V, prm.v_min_mps), np.maximum(V, prm.v_max_mps)
    speed = np.clip(V[..., None] + a_t[..., None] * t, lo[..., None], hi[..., None])
    speed = np.where(moving[..., None], speed, 0.0)
    vel = speed[..., None] * (np.cos(th)[..., None] * e_v[..., None, :]
                              + np.sin(th)[..., None] * e_y[..., None, :])
    steps = (0.5 * np.diff(t))[:, None] * (vel[..., 1:, :] + vel[..., :-1, :])
    pos = np.empty(vel.shape)
    pos[..., 0, :] = p
    np.cumsum(steps, axis=-2, out=pos[..., 1:, :])
    pos[..., 1:, :] += p[..., None, :]
    return pos, vel


def horizon_times(prm: SafetyParams, t0_s: float = 0.0) -> np.ndarray:
    """t0, t0 + step, ..., t0 + T."""
    return t0_s + np.arange(prm.n_steps + 1) * prm.step_s


def chord_min_distance(rel: np.ndarray) -> np.ndarray:
    """Smallest |r| over the piecewise-linear path through the samples rel (..., K + 1, 3),
    each chord's minimum exact; -> (...)."""
    r0, u = rel[..., :-1, :], np.diff(rel, axis=-2)
    uu = np.einsum("...i,...i->...", u, u)
    s = np.clip(-np.einsum("...i,...i->...", r0, u) / np.where(uu > 0, uu, 1.0), 0.0, 1.0)
    return norm(r0 + s[..., None] * u).min(axis=-1)


def ring_distance(paths: np.ndarray, centres: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Distance of points to horizontal circles (the torus distance: radial and vertical),
    broadcast over paths (..., 3), centres (..., 3), radius (...)."""
    d = paths - centres
    rho = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    return np.sqrt((rho - radius) ** 2 + d[..., 2] ** 2)

