"""The safety filter's accept check of one follower, in plain floats (companion.control.safety,
steps 1-2 up to the nominal command held): the gate, the cheap bound that clears a pair without
predicting it, Eq. (34)'s limits on the nominal command, and the prediction of that command
held against the pairs the bound does not clear.

Why plain floats. This runs at every tick of every daemon, for one follower and at most a few
neighbours, where each numpy call costs more than its arithmetic (measured with 9 neighbours,
one of them predicted: the vectorised check 1.6 x the follower tick, this one under half of it;
scripts/bench_control.py). The candidates (step 3: 54 commands x every neighbour x the samples)
stay vectorised (prediction.motion); `held` predicts the same paths as prediction.motion and
chord_min_distance, equal to 1e-12 (tests/control/test_safety_parts.py).

No I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.control.safety.params import SafetyParams
from companion.control.safety.prediction import Grid


@dataclass(frozen=True)
class Screen:
    """One follower's neighbours after the gate and the cheap bound, (M,) lists."""

    near: list[bool]
    """Valid and within the gate: the pairs any prediction looks at."""
    check: list[bool]
    """Near and not cleared by the bound: the pairs the nominal command is predicted against."""
    dist_m: list[float]
    """Distance now (NaN where not valid), m."""
    threshold_m: list[float]
    """The pair's threshold (filter._threshold) from its distance less its reach, m."""


def screen(p: list, v: list, speed: float, a_nom: list, nb_p: list, nb_v: list, nb_a: list,
           valid: list, reach: list, prm: SafetyParams, dt_s: float) -> Screen | None:
    """The gate and the cheap bound for one follower: p, v, a_nom 3-lists, speed m/s, the
    neighbours' (M, 3) and (M,) lists. None when no neighbour is within the gate.

    The bound clears a pair that cannot come within its threshold over the check of the
    nominal command (own acceleration of magnitude at most own_accel_bound for dt_s, then
    held; the neighbour on its reported acceleration; over dt_s + T), so that predicting it is
    not needed. A path under a constant velocity-frame acceleration a (speed held within
    [v_min, v_max], turn rate |a_perp| / V) has |dv/dt| <= |a| max(1, v_max / V), so its
    sampled (trapezoid) positions and the chords between them stay within A t^2 / 2 of the
    straight line p + v t; the pair's chords then stay within (A_i + A_j) t_end^2 / 2 of the
    straight relative line r0 + u t, whose smallest |.| over [0, t_end] is closed-form. A pair
    whose line minus that minus its reach clears the threshold (by more than a micron) is
    cleared: exactly, not only in the limit (the own path's first period at constant a0 is
    within |a0| dt^2 / 2 of the line, which the same bound covers)."""
    gate = prm.reach_gate_m
    px, py, pz = p
    dist, near = [math.nan] * len(valid), [False] * len(valid)
    for j, ok in enumerate(valid):
        if ok:
            q = nb_p[j]
            d = math.sqrt((q[0] - px) ** 2 + (q[1] - py) ** 2 + (q[2] - pz) ** 2)
            dist[j] = d
            near[j] = d - reach[j] < gate
    if not any(near):
        return None
    d_s_margin = prm.min_separation_m + prm.margin_m
    thr = [min(d_s_margin, d - r) for d, r in zip(dist, reach)]
    a_own = own_accel_bound(a_nom, speed, prm)
    t_end = dt_s + prm.horizon_s
    vx, vy, vz = v
    V = math.sqrt(vx * vx + vy * vy + vz * vz)
    slowest = max(min(speed, V) - a_own * dt_s, 1e-9)  # |v| over the period
    own = a_own * max(1.0, prm.v_max_mps / slowest)
    bend = 0.5 * t_end * t_end
    check = [False] * len(valid)
    for j, is_near in enumerate(near):
        if not is_near:
            continue
        q, w, b = nb_p[j], nb_v[j], nb_a[j]
        rx, ry, rz = q[0] - px, q[1] - py, q[2] - pz
        ux, uy, uz = w[0] - vx, w[1] - vy, w[2] - vz
        uu = ux * ux + uy * uy + uz * uz
        t = min(max((rx * ux + ry * uy + rz * uz) / -max(uu, 1e-300), 0.0), t_end)
        dx, dy, dz = rx + t * ux, ry + t * uy, rz + t * uz
        Vj = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        nb = (math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
              * max(1.0, prm.v_max_mps / Vj) if Vj > 1e-9 else 0.0)  # at rest: stays put
        slack = math.sqrt(dx * dx + dy * dy + dz * dz) - (own + nb) * bend - reach[j] - thr[j]
        check[j] = not slack > 1e-6  # NaN: not cleared
    return Screen(near, check, dist, thr)


def own_accel_bound(a_nom: list, speed: float, prm: SafetyParams) -> float:
    """A bound on |a| of what Eq. (34)'s limits make of a_nom at the speed (`limited`): at
    most the rate limit's V omega_max across the path and the airframe's dV/dt along it; at
    most |a_nom| plus how far the dV/dt interval lies from 0 (above its top speed full
    throttle still decelerates)."""
    drag = prm.drag_coeff_per_m * speed * speed
    push = prm.thrust_accel_mps2 - drag
    cap = math.hypot(max(drag, abs(push)), prm.omega_max_rps * speed)
    return min(math.sqrt(a_nom[0] ** 2 + a_nom[1] ** 2 + a_nom[2] ** 2) + max(-push, 0.0), cap)


def limited(R_vn: list, speed: float, a: list, prm: SafetyParams) -> list[float]:
    """The acceleration Eq. (34) with the Section 4 limits makes of `a` (rates scaled to
    omega_max, dV/dt to what the airframe can do at its speed); R_vn the velocity frame's
    3 x 3 (rows: NED), a and the result NED 3-lists."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R_vn
    ax, ay, az = a
    a_v0 = r00 * ax + r10 * ay + r20 * az  # R^T a
    a_v1 = r01 * ax + r11 * ay + r21 * az
    a_v2 = r02 * ax + r12 * ay + r22 * az
    scale = min(1.0, prm.omega_max_rps * speed / max(math.hypot(a_v1, a_v2), 1e-300))
    brake = prm.drag_coeff_per_m * speed * speed
    vdot = min(max(a_v0, -brake), prm.thrust_accel_mps2 - brake)
    y, z = a_v1 * scale, a_v2 * scale
    return [r00 * vdot + r01 * y + r02 * z, r10 * vdot + r11 * y + r12 * z,
            r20 * vdot + r21 * y + r22 * z]


def path(p: list, v: list, a: list, grid: Grid, prm: SafetyParams) -> list[tuple]:
    """prediction.motion for one path, in plain floats: the positions at the grid's times."""
    vx, vy, vz = v
    V = math.sqrt(vx * vx + vy * vy + vz * vz)
    Vs = max(V, 1e-9)
    ex, ey, ez = vx / Vs, vy / Vs, vz / Vs
    a_t = a[0] * ex + a[1] * ey + a[2] * ez
    qx, qy, qz = a[0] - a_t * ex, a[1] - a_t * ey, a[2] - a_t * ez
    lat = math.sqrt(qx * qx + qy * qy + qz * qz)
    ls = max(lat, 1e-12)
    qx, qy, qz = qx / ls, qy / ls, qz / ls
    rate = lat / Vs
    lo, hi = min(V, prm.v_min_mps), max(V, prm.v_max_mps)
    x, y, z = p
    out = [(x, y, z)]
    t_prev = None
    for t in grid.times_s.tolist():
        s = min(max(V + a_t * t, lo), hi)
        c, sn = s * math.cos(rate * t), s * math.sin(rate * t)
        wx, wy, wz = c * ex + sn * qx, c * ey + sn * qy, c * ez + sn * qz
        if t_prev is not None:
            h = 0.5 * (t - t_prev)
            x, y, z = x + h * (ux + wx), y + h * (uy + wy), z + h * (uz + wz)
            out.append((x, y, z))
        t_prev, ux, uy, uz = t, wx, wy, wz
    return out


def chord_min(a: list[tuple], b: list[tuple]) -> float:
    """prediction.chord_min_distance of the relative path b - a (same samples)."""
    best = math.inf
    r = None
    for (ax, ay, az), (bx, by, bz) in zip(a, b):
        q = (bx - ax, by - ay, bz - az)
        if r is not None:
            ux, uy, uz = q[0] - r[0], q[1] - r[1], q[2] - r[2]
            uu = ux * ux + uy * uy + uz * uz
            s = min(max((r[0] * ux + r[1] * uy + r[2] * uz) / -max(uu, 1e-300), 0.0), 1.0)
            dx, dy, dz = r[0] + s * ux, r[1] + s * uy, r[2] + s * uz
            best = min(best, dx * dx + dy * dy + dz * dz)
        r = q
    return math.sqrt(best)


def held(p: list, v: list, a0: list, nb_p: list, nb_v: list, nb_a: list, reach: list,
         sc: Screen, grid: Grid, prm: SafetyParams) -> tuple[bool, list[float]]:
    """The nominal command (limited: a0) for one period, then held, against the pairs sc.check,
    over the grid from now (filter._held_pairs): (every threshold kept, the predicted
    separation less reach per neighbour, inf where not checked)."""
    mine = path(p, v, a0, grid, prm)[1:]
    sep = [math.inf] * len(sc.check)
    ok = True
    for j, c in enumerate(sc.check):
        if c:
            sep[j] = chord_min(mine, path(nb_p[j], nb_v[j], nb_a[j], grid, prm)[1:]) - reach[j]
            ok = ok and sep[j] >= sc.threshold_m[j]
    return ok, sep
