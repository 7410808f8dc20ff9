"""Predicted paths over the horizon (companion.control.safety): the constant velocity-frame
acceleration motion every path is, the closest approach along sampled chords, the distance to
a holder's circle; vectorised over followers, candidates, neighbours and samples (the accept
check of one follower predicts the same paths in plain floats: companion.control.safety.one)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from companion.control.safety.params import SafetyParams


def dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """x . y over the last axis (numpy's vecdot: a reduction over a last axis of 3 costs twice
    as much, einsum's dispatch more)."""
    return np.vecdot(x, y)


def norm(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.vecdot(x, x))


def motion(p: np.ndarray, v: np.ndarray, a: np.ndarray, grid: Grid,
           prm: SafetyParams) -> np.ndarray:
    """Positions at the grid's times (from 0, increasing; (T,)) under a constant velocity-frame
    acceleration a: along-track dV/dt = max(a_t, (v_min - V) / tau) (the allocation's speed
    floor, `_floored_speed`) with the speed held in [v_min, v_max] (or where it is if outside),
    and a constant turn at |a_perp| / V in the plane of v and a_perp. (..., 3) each
    -> (..., T, 3). A vehicle at rest (a stale neighbour) stays where it is (its a_t is 0, so
    its speed stays 0). Positions by the trapezoid rule over the grid.

    Written for the daemon's one follower, where numpy's per-call overhead is the cost, not the
    arithmetic: few calls, each on the whole batch."""
    t = grid.times_s
    V = norm(v)
    Vs = np.maximum(V, 1e-9)  # at rest: e_v = 0, so a_t = 0 and the speed stays 0
    e_v = v / Vs[..., None]
    a_t = dot(a, e_v)
    a_perp = a - a_t[..., None] * e_v
    lat = norm(a_perp)
    e_y = a_perp / np.maximum(lat, 1e-12)[..., None]
    th = (lat / Vs)[..., None] * t
    speed = np.minimum(np.maximum(_floored_speed(V, a_t, t, prm),
                                  np.minimum(V, prm.v_min_mps)[..., None]),
                       np.maximum(V, prm.v_max_mps)[..., None])
    vel = speed[..., None] * (np.cos(th)[..., None] * e_v[..., None, :]
                              + np.sin(th)[..., None] * e_y[..., None, :])
    return p[..., None, :] + grid.trapezoid @ vel


def _floored_speed(V: np.ndarray, a_t: np.ndarray, t: np.ndarray, prm: SafetyParams) -> np.ndarray:
    """The speed (..., T) at the times t (T,) from V (...) under dV/dt = max(a_t, (v_min - V) /
    tau), the allocation's floor (allocation.speed_floor_mps2, tau = prm.floor_tau_s), in closed
    form; V + a_t t where there is no floor (tau 0) or no speed (a vehicle at rest stays so).

    The floor binds below u = v_min - a_t tau, where it equals a_t. From V >= u the speed runs
    at a_t, down to u when a_t < 0 (at t1 = (V - u) / -a_t), then comes to v_min as
    v_min + (u - v_min) exp(-(t - t1) / tau); from V < u it comes to v_min as
    v_min + (V - v_min) exp(-t / tau), up to u when a_t > 0 (at t1 = tau ln((v_min - V) /
    (v_min - u))), then runs at a_t. `one._speed` is the same, compiled."""
    V, a, tt = V[..., None], a_t[..., None], t
    linear = V + a * tt
    tau = prm.floor_tau_s
    if tau <= 0.0:
        return linear
    v_min = prm.v_min_mps
    c = a * tau  # v_min - u
    above = V >= v_min - c
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t1_down = np.where(a < 0.0, (V - v_min + c) / np.where(a < 0.0, -a, 1.0), np.inf)
        up = (a > 0.0) & ~above
        t1_up = np.where(up, tau * np.log(np.where(up, (v_min - V) / np.where(up, c, 1.0), 1.0)),
                         np.inf)
        down = np.where(tt <= t1_down, linear, v_min - c * np.exp(-(tt - t1_down) / tau))
        rise = np.where(tt <= t1_up, v_min + (V - v_min) * np.exp(-tt / tau),
                        v_min - c + a * (tt - t1_up))
    return np.where(V <= 1e-9, linear, np.where(above, down, rise))


@dataclass(frozen=True, eq=False)
class Grid:
    """Sample times of a predicted path and the trapezoid rule over them."""

    times_s: np.ndarray
    """(T,) from 0, increasing."""
    trapezoid: np.ndarray
    """(T, T) W: W @ vel are the trapezoid rule's displacements from times_s[0] (one matrix
    product instead of the steps' sum and cumsum)."""

    @classmethod
    def of(cls, t_s: np.ndarray) -> "Grid":
        t = np.array(t_s, dtype=float)
        h = 0.5 * np.diff(t)
        w = np.zeros((len(t), len(t)))
        for k in range(1, len(t)):
            w[k, :k] += h[:k]
            w[k, 1:k + 1] += h[:k]
        t.flags.writeable = w.flags.writeable = False
        return cls(t, w)


@lru_cache(maxsize=16)
def horizon_times(prm: SafetyParams, t0_s: float = 0.0, from_now: bool = False) -> Grid:
    """t0, t0 + step, ..., t0 + T; with from_now, 0 before them (the path from now, compared
    from t0 on). Cached per (prm, t0)."""
    t = t0_s + np.arange(prm.n_steps + 1) * prm.step_s
    return Grid.of(np.concatenate([[0.0], t]) if from_now else t)


def chord_min_distance(rel: np.ndarray) -> np.ndarray:
    """Smallest |r| over the piecewise-linear path through the samples rel (..., K + 1, 3),
    each chord's minimum exact; -> (...)."""
    r0 = rel[..., :-1, :]
    u = rel[..., 1:, :] - r0
    uu = dot(u, u)
    s = np.minimum(np.maximum(dot(r0, u) / -np.maximum(uu, 1e-300), 0.0), 1.0)  # u = 0: s = 0
    d = r0 + s[..., None] * u
    return np.sqrt(dot(d, d).min(axis=-1))


def ring_distance(paths: np.ndarray, centres: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Distance of points to horizontal circles (the torus distance: radial and vertical),
    broadcast over paths (..., 3), centres (..., 3), radius (...)."""
    d = paths - centres
    rho = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    return np.sqrt((rho - radius) ** 2 + d[..., 2] ** 2)
