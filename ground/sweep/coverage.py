"""The way the mission flies from maximum to maximum: the search allowance of a world's duration.

After a hand-off the searchers do not know where the next patch is (companion.control.mission,
release policy): they fly the forced leg, straight on the heading of approach from the release
point on the circle (r_d to the left of the centre, the orbit being clockwise: chi = lambda +
pi/2, guidance.py) until they are `MissionParams.leave_margin_for` past the found centre, then
the expanding square of companion.control.search about that centre, its first leg on the same
heading, legs L, L, 2L, 2L, ... turning clockwise, L = `MissionParams.search_leg_for` of the
group left (S = 2 sigma_min + W, mission_params.search_spacing_m). `square_reach_m` flies that
square as search.py defines it (each leg ends once the leader has made good its length from
where it began, the first from the centre, so a forced leg longer than L ends it at once), each
turn `turn_overshoot_m` past its leg's end, and returns the path until the leader first passes
within the patch's reach, `visibility_radius_m`: where its density stands
group_gradient.PATCH_MIN_DENSITY_SNR = 5 standard deviations of a reading clear, the floor of
the patch observer. A pair follows that observer and acquired seed 1's world 3's last patch
260 m out, where this gives 253 m; the free fit of three or more UAVs sees farther (worlds 2
and 3 flown for 2500 s, groups of 3-7: acquired 151-316 m out where this gives 111-283 m, 1.1-1.4
times as far), so the way is longer than theirs and the duration errs on the long side.

In the square's axes (a along its first leg, b 90 deg clockwise) ring k's legs lie about k L
from the centre, so the ring that passes a patch is the one at its Chebyshev distance
max(|a|, |b|), less its reach; a square of half-side R is a path of about (2 R)^2 / S. The
square's tracks leave holes: a point on the diagonal of its first ring's corner cell lies
(2 - sqrt 2) L = 0.59 L from every track, and where the forced leg ends past the first leg one
track is missing; a patch no track passes within its reach is taken where the square passes it
nearest, once two rings lie beyond it.

`mission_path` strings these together from the starts: the nearest maximum first (the starts
lie 0.5-2.5 sigma from it and see its gradient, so its way is the straight line), then after
each hand-off the maximum the square passes first; the next heading of approach is the bearing
from where the square passed the patch to its centre, and from there the way in to the circle
is straight. The square lives in the wind frame, where the patches are still (Section 2.2), and
so do these positions; the leader flies it at V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cloudtrack.sensor import SensorNoise
from companion.control.group_gradient import PATCH_MIN_DENSITY_SNR
from companion.control.mission_params import MissionParams
from companion.control.search import leg_progress_m, search_heading, start_search

TURN_NUDGE_M = 1e-6
"""Each leg is flown this far past its end, so that search.py's own test (made good >= the
leg's length) turns it whatever the rounding of the leg's end."""


@dataclass(frozen=True)
class MaximumWay:
    """How the mission reaches one maximum, in the order it does."""

    maximum: int
    """Index into the world's maxima."""
    path_m: float
    """Flown there: the straight line for the first (3-D); for a later one the forced leg, the
    square until it passes the patch, and the way in to the circle (horizontal)."""


def turn_overshoot_m(L1_m: float) -> float:
    """How far past a leg's end, along the old leg, the leader's next track lies after a 90 deg
    turn: Eq. (12) turns it at chi_dot = (2 V / L1) sin e towards the new heading (e the
    heading error, from pi / 2), so it runs on V sin e dt = (L1 / 2) de along the old leg, pi
    L1 / 4 in all (62.8 m for the paper's L1 = 80 m; flown by guidance.fly_heading with
    Eq. (16)'s lag: 62.5 m)."""
    return math.pi * L1_m / 4.0


def square_reach_m(origin_w: np.ndarray, heading_rad: float, start_w: np.ndarray, leg_m: float,
                   turn_m: float, target_w: np.ndarray, reach_m: float) -> tuple[float, np.ndarray]:
    """(path m, where): the expanding square about `origin_w`, first leg on `heading_rad`,
    flown from `start_w` (search.py) with each turn `turn_m` past its leg's end
    (`turn_overshoot_m`), until it first passes within `reach_m` of `target_w` (horizontally;
    wind frame); where no track comes that close (module doc: the holes), where the square
    passes it nearest, once its rings lie beyond it."""
    state = start_search(np.asarray(origin_w, dtype=float), heading_rad, leg_m, 0.0)
    pos = np.array(start_w, dtype=float).reshape(3)
    out = np.hypot(*(np.asarray(target_w, dtype=float)[:2] - state.origin_w_m[:2]))
    out += np.hypot(*(pos[:2] - state.origin_w_m[:2]))
    last_leg = 4 * (math.ceil(out / leg_m) + 2)  # by then two rings lie beyond the target
    flown, nearest, turn = 0.0, (math.inf, 0.0, pos), ()
    while state.leg_index <= last_leg:
        u = np.array([math.cos(state.heading_rad), math.sin(state.heading_rad), 0.0])
        remaining = max(0.0, state.current_leg_m - leg_progress_m(state, pos))
        for length_m, v in (*turn, (remaining, u)):  # the last turn's overshoot, then the leg
            s, dist = _pass(pos, v, length_m, target_w, reach_m)
            if dist <= reach_m:
                return flown + s, pos + s * v
            if dist < nearest[0]:
                nearest = (dist, flown + s, pos + s * v)
            flown += length_m
            pos = pos + length_m * v
        state, _ = search_heading(state, pos + TURN_NUDGE_M * u)
        turn = ((turn_m, u),)  # along the old leg, square to the new: its progress stays 0
    return nearest[1], nearest[2]


def _pass(p: np.ndarray, u: np.ndarray, length_m: float, target: np.ndarray,
          reach_m: float) -> tuple[float, float]:
    """(s, distance) for the leg p + s u, s in [0, length_m], past `target` (horizontal): the
    first s within `reach_m` of it, else the nearest."""
    d = np.asarray(p, dtype=float)[:2] - np.asarray(target, dtype=float)[:2]
    b = float(d @ u[:2])
    c = float(d @ d) - reach_m**2
    if c <= 0.0:
        return 0.0, math.sqrt(max(0.0, float(d @ d)))
    if b * b - c >= 0.0 and 0.0 <= -b - math.sqrt(b * b - c) <= length_m:
        return -b - math.sqrt(b * b - c), reach_m
    s = min(max(-b, 0.0), length_m)
    return s, float(np.hypot(*(d + s * u[:2])))


def visibility_radius_m(amplitude: float, sigma_m: float, sensor: SensorNoise) -> float:
    """How far from its centre a patch's density P = A / 2 exp(-d^2 / sigma^2) (Eq. 23) stands
    PATCH_MIN_DENSITY_SNR standard deviations of one reading clear of the noise: sigma
    sqrt(ln(A / 2 / P*)), P* = k sqrt(Var(P*)) (k = 5; `SensorNoise.variance`: P* = k
    noise_std for "gaussian", about k^2 / sample_volume for "counts"). Infinite without noise;
    0 for a patch that nowhere stands so clear."""
    peak = amplitude / 2.0

    def clear(p: float) -> bool:
        return p > PATCH_MIN_DENSITY_SNR * math.sqrt(float(sensor.variance(np.asarray(p))))

    if not clear(peak):
        return 0.0
    if clear(peak * VISIBILITY_FLOOR):
        return math.inf
    lo, hi = math.log(peak * VISIBILITY_FLOOR), math.log(peak)  # bisection on ln P
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if clear(math.exp(mid)) else (mid, hi)
    return sigma_m * math.sqrt(math.log(peak) - hi)


VISIBILITY_FLOOR = 1e-12
"""A patch whose density stands clear even at this fraction of its peak (beyond 5.3 sigma) is
seen from anywhere: the sensor is all but noise free."""


def mission_path(start_w: np.ndarray, maxima_w: np.ndarray, sigmas_m: np.ndarray,
                 reaches_m: np.ndarray, mission: MissionParams, n_uav: int,
                 turn_m: float) -> list[MaximumWay]:
    """Each maximum's way (module doc), in the order the mission reaches them, for `n_uav`
    UAVs starting about `start_w` (wind frame) among maxima at `maxima_w` (M, 3) of widths
    `sigmas_m`, seen from `reaches_m` (`visibility_radius_m`; at the starts' altitude, level
    as the square is flown, sqrt(reach^2 - dz^2) across), with the mission's own parameters
    and the leader's overshoot `turn_m` at each of the square's turns."""
    maxima_w = np.asarray(maxima_w, dtype=float)
    dz = maxima_w[:, 2] - start_w[2]
    across_m = np.sqrt(np.maximum(np.asarray(reaches_m, dtype=float) ** 2 - dz**2, 0.0))
    first = int(np.argmin(np.linalg.norm(maxima_w - start_w, axis=1)))
    ways = [MaximumWay(first, float(np.linalg.norm(maxima_w[first] - start_w)))]
    approach = _bearing(start_w, maxima_w[first])
    members = tuple(range(1, n_uav + 1))
    left = [j for j in range(len(maxima_w)) if j != first]
    while left and len(members) > 1:
        found = ways[-1].maximum
        members = tuple(m for m in members if m != mission.policy_holder(members))
        k = len(ways) - 1  # releases so far
        heading = (math.radians(mission.search_heading_deg[k]) if k < len(mission.search_heading_deg)
                   else approach)
        forced_m = mission.leave_margin_for(float(sigmas_m[found]))
        centre = maxima_w[found]
        release = centre + mission.holding_radius_m * _unit(heading - math.pi / 2.0)
        leg_end = release + forced_m * _unit(heading)
        leg_m = mission.search_leg_for(members)
        passes = {j: square_reach_m(centre, heading, leg_end, leg_m, turn_m, maxima_w[j],
                                    float(across_m[j])) for j in left}
        nxt = min(left, key=lambda j: passes[j][0])
        square_m, seen = passes[nxt]
        way_in = max(0.0, float(np.hypot(*(maxima_w[nxt][:2] - seen[:2]))) - mission.holding_radius_m)
        ways.append(MaximumWay(nxt, forced_m + square_m + way_in))
        approach = _bearing(seen, maxima_w[nxt])
        left.remove(nxt)
    return ways


def _unit(angle_rad: float) -> np.ndarray:
    return np.array([math.cos(angle_rad), math.sin(angle_rad), 0.0])


def _bearing(frm: np.ndarray, to: np.ndarray) -> float:
    return math.atan2(to[1] - frm[1], to[0] - frm[0])
