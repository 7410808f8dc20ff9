"""The safety layer: a filter between Eq. (40)'s nominal acceleration and the allocation
(Eq. 34) that keeps every pair at least d_s apart, changing the command as little as it can.

Why not a plain distance barrier. Eq. (40)'s repulsion, and a control barrier function on the
distance alone, act on how close a pair is now; a fixed-wing can neither stop nor turn inside
its turn radius V / omega_max, so by the time the distance says "too close" no command may be
left that helps (two UAVs closing head-on at 2 x 16 m/s cover 2 turn radii in 1.4 s). The
barrier here is on the *closest approach over a horizon* of the pair's predicted paths, each a
constant turn:

- every path (own candidates and neighbours alike) is the motion under a constant
  acceleration *in the velocity frame*: along-track dV/dt (the speed held in [v_min, v_max]:
  no stopping, the speed floor) and a constant turn rate omega = |a_perp| / V in the plane of v
  and a_perp (a neighbour's a is the acceleration it reports, the one its limited command
  produces; a circling holder is predicted on its circle, a straight flyer on its line);
- h_j(a) = min over t in [0, T] of |p(t) - p_j(t)| - reach_j - d_s, where the paths are
  sampled every `step_s` and the minimum over each chord is taken exactly;
  reach_j is the radius of neighbour j's worst-case reachable set beyond its extrapolation
  (a stale neighbour: v_max x the time it was not extrapolated over; 0 for a fresh one);
- the horizon T = pi / omega_max is the time of a half-turn at the rate limit: whatever the
  geometry, a fixed-wing's escape (turning onto the reverse heading, or away from a crossing
  track) is complete within it; a longer horizon only constrains on less certain predictions;
- the acceptance margin is 2 v_max dt (one control period of the worst closing speed: the
  neighbours' states are a tick old and the command is held for a tick), and the sampling
  step keeps the chord error of both arcs (sagitta V step^2 omega / 8 each) below half of it.

The filter (per follower, vectorised over followers, candidates, neighbours and samples), a
backup ("gatekeeper") safety filter rather than a one-step barrier condition:

1. Gate: if no valid neighbour is within d_s + reach + margin + 2 v_max T (the farthest two
   UAVs can close over the horizon) and no ring is within reach, the nominal command is
   returned, the very array.
2. Accept: the nominal command (as Eq. 34's limits make of it) flown for one control period,
   then a backup manoeuvre from where it leads: first the nominal command held on, else any
   candidate turning right of it or straight on. When one keeps every threshold (d_s + margin;
   a pair already closer than that may not close further) the nominal command is returned
   unchanged, bit for bit: Eq. (40) stays the law while an escape exists.
3. Otherwise the command is chosen from candidates within the limits: turn rates across
   [-omega_max, omega_max] (the vertical part of the nominal command kept as far as the rate
   limit leaves room) times along-track accelerations {nominal, full brake, full thrust}
   (the airframe's own: drag V^2 with the throttle closed, thrust - drag V^2 at full throttle;
   the speed floor v_min holds in the prediction: a fixed-wing cannot stop). Tiers in order:
   every threshold (rings included), the pairs' thresholds, d_s on every pair; within a tier
   right turns (relative to the nominal) before left ones, then the one nearest the nominal
   acceleration, refined towards the nominal on the segment between them. This is the QP
   "min |a - a_nom|^2 subject to h_j(a) >= 0", solved by enumeration because h_j is not
   affine in a for a turning vehicle. The right-turn rule is the rule of the air: two UAVs
   resolving one conflict at once, each predicting the other on its present path, would
   otherwise mirror each other's last choice tick after tick (measured: a 135 deg crossing
   at 16 m/s closed to 0.04 m; with the rule 11.5 m).
4. When no candidate keeps every pair at d_s, the least-bad one (the largest smallest
   predicted separation, ties to the nearest the nominal) is returned and the follower is
   flagged `unsafe` (the caller counts, logs and reports it).

Deconfliction by rule: a holder's circle (centre, r_d, drifting with the wind) is known to
everyone (`Rings`). A UAV outside a ring treats its circle as a wall: it may not
come nearer the circle than d_s + margin (the distance to the circle, not to its centre: above
or below the circle's altitude it may cross). It plans around the circle over the horizon
instead of meeting the holder at the last second. The group that released the holder starts
on the circle and is not bound by it (control.tick.holding_rings); the rings are a plan, so
they never make a command `unsafe`: when only the pair constraints can be met, they give way.

Pure numpy, no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from cloudtrack.scenario import VehicleConfig
from companion.control.speed_loop import SpeedLoopParams

if TYPE_CHECKING:  # tick imports this module
    from companion.control.tick import Obstacles

N_TURN_RATES = 9
"""Candidate turn rates, evenly spaced over [-omega_max, omega_max] (0 and both limits in)."""
_TURN_GRID = np.linspace(-1.0, 1.0, N_TURN_RATES)
REFINE_POINTS = 4
"""Points tried on the segment from the nominal to the chosen candidate (step 2)."""


@dataclass(frozen=True)
class SafetyParams:
    min_separation_m: float
    """d_s: no pair closer than this, m."""
    horizon_s: float
    """T: how far ahead the paths are predicted, s."""
    step_s: float
    """Sampling step of the predicted paths, s."""
    margin_m: float
    """Added to d_s for a command to be accepted as it is, m."""
    v_min_mps: float
    v_max_mps: float
    omega_max_rps: float
    thrust_accel_mps2: float
    """Along-track acceleration at full throttle, before drag, m/s^2."""
    drag_coeff_per_m: float
    """Drag deceleration = drag_coeff V^2, 1/m."""

    @classmethod
    def derive(cls, min_separation_m: float, limits: VehicleConfig, speed_loop: SpeedLoopParams,
               dt_s: float) -> "SafetyParams":
        """The constants from the physics (module docstring): `limits` the airframe's speed and
        rate limits, `speed_loop` its thrust and drag, dt_s the control period."""
        w, v_max = float(limits.omega_max_rps), float(limits.v_max_mps)
        horizon = math.pi / w
        margin = 2.0 * v_max * dt_s
        step_max = math.sqrt(2.0 * margin / (v_max * w))  # each sagitta <= margin / 4
        n = max(1, math.ceil(horizon / step_max))
        return cls(float(min_separation_m), horizon, horizon / n, margin,
                   float(limits.v_min_mps), v_max, w, float(speed_loop.thrust_accel_mps2),
                   float(speed_loop.drag_coeff_per_m))

    @property
    def n_steps(self) -> int:
        return int(round(self.horizon_s / self.step_s))

    @property
    def reach_gate_m(self) -> float:
        """Beyond this distance (plus a neighbour's reach) no pair can be at risk."""
        return self.min_separation_m + self.margin_m + 2.0 * self.v_max_mps * self.horizon_s


@dataclass(frozen=True)
class Rings:
    """Holders' circles, to be kept clear of (deconfliction by rule); (N, K, ...) per follower."""

    centre_ned_m: np.ndarray
    """(N, K, 3) the circle's centre now, m."""
    vel_ned_mps: np.ndarray
    """(N, K, 3) how the centre moves (the wind: the circle is held in the wind frame), m/s."""
    radius_m: np.ndarray
    """(N, K) r_d, m."""
    valid: np.ndarray
    """(N, K) bool: False for the holder itself and for unused entries."""


@dataclass(frozen=True)
class SafetyResult:
    acc_ned_mps2: np.ndarray
    """(N, 3) the command for Eq. (34): the nominal array itself where no follower is filtered."""
    active: np.ndarray
    """(N,) bool: the command was changed."""
    unsafe: np.ndarray
    """(N,) bool: no command within the limits keeps d_s; the least-bad one was taken."""
    closest_m: np.ndarray
    """(N,) smallest predicted separation under the returned command (minus reach), m; inf
    where nothing was predicted (no neighbour in reach)."""
    closest_neighbour: np.ndarray
    """(N,) index of the neighbour that `closest_m` is to (-1: none)."""


def _norm(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...i,...i->...", x, x))


def motion(p: np.ndarray, v: np.ndarray, a: np.ndarray, t_s: np.ndarray,
           prm: SafetyParams) -> tuple[np.ndarray, np.ndarray]:
    """(positions, velocities) at the times t_s (from 0, increasing; (T,)) under a constant
    velocity-frame acceleration a: along-track dV/dt with the speed held in [v_min, v_max]
    (or where it is if outside), and a constant turn at |a_perp| / V in the plane of v and
    a_perp. (..., 3) each -> (..., T, 3) twice. A vehicle at rest (a stale neighbour) stays
    where it is. Positions by the trapezoid rule over the given times."""
    t = np.asarray(t_s, dtype=float)
    V = _norm(v)
    moving = V > 1e-9
    Vs = np.where(moving, V, 1.0)
    e_v = v / Vs[..., None]
    a_t = np.einsum("...i,...i->...", a, e_v)
    a_perp = a - a_t[..., None] * e_v
    lat = _norm(a_perp)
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
    return _norm(r0 + s[..., None] * u).min(axis=-1)


def _ring_distance(paths: np.ndarray, centres: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Distance of points to horizontal circles (the torus distance: radial and vertical),
    broadcast over paths (..., 3), centres (..., 3), radius (...)."""
    d = paths - centres
    rho = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    return np.sqrt((rho - radius) ** 2 + d[..., 2] ** 2)


def _limited(R_vn: np.ndarray, speed: np.ndarray, a: np.ndarray, prm: SafetyParams) -> np.ndarray:
    """The acceleration Eq. (34) with the Section 4 limits makes of `a` (rates scaled to
    omega_max, dV/dt to what the airframe can do at its speed), (n, 3)."""
    a_v = np.einsum("nji,nj->ni", R_vn, a)
    lat = a_v[:, 1:]
    scale = np.minimum(1.0, prm.omega_max_rps * speed / np.maximum(_norm(lat), 1e-300))
    vdot = np.clip(a_v[:, 0], -prm.drag_coeff_per_m * speed**2,
                   prm.thrust_accel_mps2 - prm.drag_coeff_per_m * speed**2)
    return np.einsum("nij,nj->ni", R_vn, np.concatenate([vdot[:, None], lat * scale[:, None]], 1))


def _candidates(R_vn: np.ndarray, speed: np.ndarray, a_nom: np.ndarray,
                prm: SafetyParams) -> np.ndarray:
    """Velocity-frame accelerations within the limits (module docstring, step 2), (n, C, 3) NED."""
    w, V = prm.omega_max_rps, speed[:, None]
    a_v = np.einsum("nji,nj->ni", R_vn, a_nom)
    r = w * _TURN_GRID[None, :]
    q_room = np.sqrt(np.maximum(w * w - r * r, 0.0)) * V  # |a_z| the turn leaves, (n, R)
    a_z = np.clip(a_v[:, 2:3], -q_room, q_room)
    brake = prm.drag_coeff_per_m * speed**2
    push = prm.thrust_accel_mps2 - brake
    vdots = np.stack([np.clip(a_v[:, 0], -brake, push), -brake, push], 1)  # (n, 3)
    n = len(speed)
    cand_v = np.empty((n, 3, N_TURN_RATES, 3))
    cand_v[..., 0] = vdots[:, :, None]
    cand_v[..., 1] = (V * r)[:, None, :]
    cand_v[..., 2] = a_z[:, None, :]
    return np.einsum("nij,ncj->nci", R_vn, cand_v.reshape(n, -1, 3))


@dataclass(frozen=True)
class _World:
    """What own paths starting at t0 are checked against (rows: the followers checked)."""

    nb_paths: np.ndarray
    """(n, 1, M, K+1, 3) the neighbours' predicted paths at t0 + k step."""
    reach: np.ndarray
    """(n, 1, M)"""
    pair_thr: np.ndarray
    """(n, 1, M) smallest allowed predicted separation per pair (minus reach); -inf: ignored."""
    ring_paths: np.ndarray | None
    """(n, 1, R, K+1, 3) the rings' centres at t0 + k step."""
    ring_radius: np.ndarray | None
    """(n, 1, R, 1)"""
    ring_thr: np.ndarray | None
    """(n, 1, R) smallest allowed distance to each circle; -inf: ignored."""

    def rows(self, keep: np.ndarray) -> "_World":
        return _World(*(None if x is None else x[keep] for x in self.__dict__.values()))


TIERS = ("all", "pairs", "d_s", "least-bad")
"""What a candidate is asked to meet, in order: every threshold (rings included); the pairs'
thresholds; d_s on every pair (a pair already inside d_s: not closing); the largest d_s slack."""


def _slacks(p: np.ndarray, v: np.ndarray, acc: np.ndarray, world: _World,
            prm: SafetyParams) -> tuple[np.ndarray, np.ndarray]:
    """Own paths from (p, v) (n, 3) under the accelerations acc (n, C, 3), against `world`:
    (the slack of each tier, (n, C, len(TIERS)), >= 0 when met; the predicted separation from
    each neighbour (n, C, M))."""
    shape = acc.shape
    own, _ = motion(np.broadcast_to(p[:, None], shape), np.broadcast_to(v[:, None], shape), acc,
                    horizon_times(prm), prm)  # (n, C, K+1, 3)
    sep = chord_min_distance(own[:, :, None] - world.nb_paths) - world.reach  # (n, C, M)
    pair = (sep - world.pair_thr).min(axis=-1, initial=np.inf)
    floor = np.minimum(world.pair_thr, prm.min_separation_m)  # -inf entries stay ignored
    hard = (sep - floor).min(axis=-1, initial=np.inf)
    ring = np.full(pair.shape, np.inf)
    if world.ring_paths is not None:
        dist = _ring_distance(own[:, :, None], world.ring_paths, world.ring_radius).min(-1)
        ring = (dist - world.ring_thr).min(axis=-1, initial=np.inf)
    return np.stack([np.minimum(pair, ring), pair, hard, hard], -1), sep


def _threshold(now_m: np.ndarray, prm: SafetyParams) -> np.ndarray:
    """d_s + margin; a pair already inside it may not close further (the margin is not spent
    on the way in: the filter then slides along the pair's present distance)."""
    return np.minimum(prm.min_separation_m + prm.margin_m, now_m)


def filter_acceleration(pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, R_vn: np.ndarray,
                        speed_mps: np.ndarray, a_nom: np.ndarray, obstacles: Obstacles,
                        prm: SafetyParams, rings: Rings | None = None,
                        dt_s: float = 0.0) -> SafetyResult:
    """The filter (module docstring) for N followers: p, v, a_nom (N, 3), R_vn (N, 3, 3),
    speed (N,); `obstacles` with (N, M, ...) `pos_ned_m`, `vel_ned_mps`, `acc_ned_mps2`,
    `valid` and optional `reach_m` (N, M) (a control.tick.Obstacles); dt_s the control period
    over which the nominal command would be held before a backup manoeuvre."""
    p, v = np.asarray(pos_ned_m, dtype=float), np.asarray(vel_ned_mps, dtype=float)
    n = p.shape[0]
    none = np.zeros(n, dtype=bool)
    result = SafetyResult(a_nom, none, none, np.full(n, np.inf), np.full(n, -1))
    valid = np.asarray(obstacles.valid, dtype=bool)
    reach = getattr(obstacles, "reach_m", None)
    reach = np.zeros(valid.shape) if reach is None else np.asarray(reach, dtype=float)
    dist_now = _norm(p[:, None] - np.asarray(obstacles.pos_ned_m, dtype=float))
    near = valid & (dist_now - reach < prm.reach_gate_m)  # NaN (masked entries) compares False
    ring_near = None
    if rings is not None:
        c_now = np.asarray(rings.centre_ned_m, dtype=float)
        d = p[:, None] - c_now
        rho = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
        # a wall for those outside the circle, within what they can fly over the horizon
        ring_near = (np.asarray(rings.valid, dtype=bool) & (rho >= rings.radius_m)
                     & (_ring_distance(p[:, None], c_now, rings.radius_m)
                        < prm.min_separation_m + prm.margin_m + prm.v_max_mps * prm.horizon_s))
    rows = near.any(axis=1) if ring_near is None else near.any(axis=1) | ring_near.any(axis=1)
    if not rows.any():
        return result
    idx = np.nonzero(rows)[0]
    Ri, si = np.asarray(R_vn, dtype=float)[idx], np.asarray(speed_mps, dtype=float)[idx]
    a0 = _limited(Ri, si, np.asarray(a_nom, dtype=float)[idx], prm)
    # the nominal command for one period, then a backup manoeuvre from where it leads: the
    # nominal command held on (checked first: it almost always does), else any candidate
    # turning right of it or straight on
    v1 = v[idx] + a0 * dt_s
    p1 = p[idx] + (v[idx] + 0.5 * a0 * dt_s) * dt_s
    ahead = _world(idx, p, obstacles, near, reach, dist_now, rings, ring_near, prm, dt_s)
    held, sep1 = _slacks(p1, v1, a0[:, None], ahead, prm)
    ok = held[:, 0, 0] >= 0.0
    closest, closest_nb = result.closest_m.copy(), result.closest_neighbour.copy()
    _record(closest, closest_nb, idx, sep1[:, 0], near[idx])
    if not ok.all():
        rest = np.nonzero(~ok)[0]
        cand1 = _candidates(Ri[rest], si[rest], a0[rest], prm)
        backup, _ = _slacks(p1[rest], v1[rest], cand1, ahead.rows(rest), prm)
        ok[rest] = ((backup[..., 0] >= 0.0) & ~_left_of(Ri[rest], cand1, a0[rest])).any(axis=1)
    if ok.all():
        return SafetyResult(a_nom, none, none, closest, closest_nb)
    bad = ~ok
    rows_bad = idx[bad]
    now = _world(rows_bad, p, obstacles, near, reach, dist_now, rings, ring_near, prm, 0.0)
    chosen, unsafe, sep = _choose(p[rows_bad], v[rows_bad], Ri[bad], si[bad], a0[bad], now, prm)
    acc = np.array(a_nom, dtype=float, copy=True)
    acc[rows_bad] = chosen
    active, flag = none.copy(), none.copy()
    active[rows_bad] = True
    flag[rows_bad] = unsafe
    _record(closest, closest_nb, rows_bad, sep, near[rows_bad])
    return SafetyResult(acc, active, flag, closest, closest_nb)


def _record(closest: np.ndarray, closest_nb: np.ndarray, rows: np.ndarray, sep: np.ndarray,
            near: np.ndarray) -> None:
    """The smallest predicted separation over the neighbours in reach, per follower row."""
    if sep.shape[-1] == 0:
        return
    s = np.where(near, sep, np.inf)
    j = s.argmin(axis=-1)
    closest[rows] = s[np.arange(len(rows)), j]
    closest_nb[rows] = np.where(np.isfinite(closest[rows]), j, -1)


def _world(idx: np.ndarray, p: np.ndarray, obstacles: Obstacles, near: np.ndarray, reach: np.ndarray,
           dist_now: np.ndarray, rings: Rings | None, ring_near: np.ndarray | None,
           prm: SafetyParams, t0_s: float) -> _World:
    """The neighbours' paths from t0_s over the horizon and every threshold, for the rows idx."""
    sel = lambda x: np.nan_to_num(np.asarray(x, dtype=float)[idx])  # noqa: E731 (masked: NaN ok)
    t = horizon_times(prm, t0_s)
    if t0_s > 0.0:
        t = np.concatenate([[0.0], t])
    nb, _ = motion(sel(obstacles.pos_ned_m), sel(obstacles.vel_ned_mps), sel(obstacles.acc_ned_mps2), t, prm)
    nb = nb[..., -(prm.n_steps + 1):, :]  # (n, M, K+1, 3)
    now = np.where(near[idx], dist_now[idx] - reach[idx], np.inf)
    thr = np.where(near[idx], _threshold(now, prm), -np.inf)
    ring_paths = ring_radius = ring_thr = None
    if rings is not None:
        tr = horizon_times(prm, t0_s)
        c = np.nan_to_num(np.asarray(rings.centre_ned_m, dtype=float)[idx])
        w = np.nan_to_num(np.asarray(rings.vel_ned_mps, dtype=float)[idx])
        ring_paths = (c[:, :, None] + w[:, :, None] * tr[:, None])[:, None]  # (n, 1, R, K+1, 3)
        radius = np.asarray(rings.radius_m, dtype=float)[idx]
        ring_radius = radius[:, None, :, None]
        r_now = _ring_distance(p[idx][:, None], c, radius)
        ring_thr = np.where(ring_near[idx], np.minimum(prm.min_separation_m + prm.margin_m, r_now),
                            -np.inf)[:, None]
    return _World(nb[:, None], reach[idx][:, None], thr[:, None], ring_paths, ring_radius, ring_thr)


def _choose(p: np.ndarray, v: np.ndarray, R_vn: np.ndarray, speed: np.ndarray, a0: np.ndarray,
            world: _World, prm: SafetyParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 2 and 3 for followers whose nominal command leaves no backup: (the command (n, 3),
    unsafe (n,), its predicted separations (n, M))."""
    cand = _candidates(R_vn, speed, a0, prm)  # (n, C, 3)
    slack, sep = _slacks(p, v, cand, world, prm)
    rows = np.arange(len(p))
    best, tier = _pick(slack, _cost(R_vn, cand, a0, prm), _left_of(R_vn, cand, a0))
    chosen, sep_out = cand[rows, best], sep[rows, best]
    unsafe = slack[rows, best, TIERS.index("d_s")] < 0.0
    # refine: the nearest point on the segment from the nominal to the chosen candidate that
    # meets the same tier (the least-bad one is not refined)
    lam = np.arange(1, REFINE_POINTS + 1) / (REFINE_POINTS + 1)
    seg = a0[:, None] + lam[None, :, None] * (chosen - a0)[:, None]
    seg_slack, seg_sep = _slacks(p, v, seg, world, prm)
    fits = np.take_along_axis(seg_slack, np.minimum(tier, 2)[:, None, None], axis=2)[..., 0] >= 0.0
    fits &= (tier < len(TIERS) - 1)[:, None]
    take = fits.any(axis=1)
    first = fits.argmax(axis=1)
    out = chosen.copy()
    out[take] = seg[rows[take], first[take]]
    sep_out[take] = seg_sep[rows[take], first[take]]
    return out, unsafe, sep_out


def _cost(R_vn: np.ndarray, cand: np.ndarray, a0: np.ndarray, prm: SafetyParams) -> np.ndarray:
    """|a - a_nom|, plus 2 V omega_max (more than any turn costs) for turning left of the
    nominal command: the rule of the air, so that two UAVs resolving a conflict at once (each
    predicting the other on its present path) both turn right, tick after tick, instead of
    mirroring each other's choice; (n, C)."""
    return (_norm(cand - a0[:, None])
            + np.where(_left_of(R_vn, cand, a0), 2.0 * prm.omega_max_rps * prm.v_max_mps, 0.0))


def _left_of(R_vn: np.ndarray, cand: np.ndarray, a0: np.ndarray) -> np.ndarray:
    """(n, C): the candidate turns left of the nominal command."""
    right = R_vn[..., 1]  # the velocity frame's y axis in NED, (n, 3)
    lat = np.einsum("nj,ncj->nc", right, cand)
    return lat < np.einsum("nj,nj->n", right, a0)[:, None] - 1e-9


def _pick(slack: np.ndarray, cost: np.ndarray, left: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row (the candidate, the tier it meets): the nearest the nominal among the candidates
    of the first of (every tier but the last, turning right of the nominal or straight on),
    then (the same, turning left), that any candidate meets; else the largest d_s slack
    (ties: the nearest)."""
    met = slack[..., :-1] >= 0.0  # (n, C, 3)
    pools = np.concatenate([met & ~left[..., None], met & left[..., None]], axis=2)  # (n, C, 6)
    any_met = pools.any(axis=1)
    first = np.where(any_met.any(axis=1), any_met.argmax(axis=1), -1)
    rows = np.arange(slack.shape[0])
    hard = slack[..., -1]
    least = hard >= hard.max(axis=1, keepdims=True) - 1e-6
    pool = np.where((first >= 0)[:, None], pools[rows, :, np.maximum(first, 0)], least)
    tier = np.where(first >= 0, first % (len(TIERS) - 1), len(TIERS) - 1)
    return np.where(pool, cost, np.inf).argmin(axis=1), tier
