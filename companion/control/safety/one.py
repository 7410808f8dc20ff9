"""The safety filter's accept check of each follower, compiled (companion.control.safety,
steps 1-2 up to the nominal command held): Eq. (34)'s limits on the nominal command and a
bound on what they leave of it (`limits`), the gate, the cheap bound that clears a pair without
predicting it (`screen`), and the prediction of that command
held against the pairs the bound does not clear.

Why compiled scalar loops. This runs at every tick of every daemon, for one follower and at
most a few neighbours, and in the offline simulation for every follower, where each numpy call
costs more than its arithmetic: the loops over followers, neighbours and samples are compiled
with numba (`cloudtrack.jit`), one call per step for all the followers. The candidates
(step 3: 54 commands x every neighbour x the samples) stay vectorised (prediction.motion);
`held` predicts the same paths as prediction.motion and chord_min_distance, equal to 1e-12
(tests/control/test_safety_parts.py).

The compiled code does the arithmetic of the plain-float Python it replaced, operation for
operation (the offline reference runs stay bit-identical): Python's min / max of two floats
(jit.py_min, py_max: the first unless the second compares smaller / larger, so NaN stays where
Python left it), `x ** 2` as libm's pow (jit.pow: Python's float power; LLVM would make
x * x of it, which differs in the last bit about once in a thousand), math.hypot as CPython's
own (jit.hypot, not libm's), no fused multiply-add (numba's default).

No I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cloudtrack.jit import f64, hypot, njit, pow, py_max, py_min
from companion.control.allocation import speed_floor_mps2, without_refused_brake
from companion.control.safety.params import SafetyParams


@dataclass(frozen=True)
class Screen:
    """The followers' neighbours after the gate and the cheap bound, (N, M) arrays."""

    any_near: np.ndarray
    """(N,) bool: some neighbour is within the gate (else the other rows are all False / NaN)."""
    any_check: list[bool]
    """(N,) some pair is to be predicted (`check`)."""
    near: np.ndarray
    """Valid and within the gate: the pairs any prediction looks at."""
    check: np.ndarray
    """Near and not cleared by the bound: the pairs the nominal command is predicted against."""
    dist_m: np.ndarray
    """Distance now (NaN where not valid, and in rows with no neighbour near), m."""
    threshold_m: np.ndarray
    """The pair's threshold (filter._threshold) from its distance less its reach, m."""


def screen(p: np.ndarray, v: np.ndarray, speed: np.ndarray, a_own: np.ndarray, nb_p: np.ndarray,
           nb_v: np.ndarray, nb_a: np.ndarray, valid: np.ndarray, reach: np.ndarray,
           prm: SafetyParams, dt_s: float) -> Screen:
    """The gate and the cheap bound for N followers: p, v (N, 3), speed (N,) m/s, a_own (N,) the
    bound on each one's acceleration (`own_accel_bound`), the neighbours' (N, M, 3) and (N, M).

    The bound clears a pair that cannot come within its threshold over the check of the
    nominal command (own acceleration of magnitude at most a_own for dt_s, then held; the
    neighbour on its reported acceleration; over dt_s + T), so that predicting it is not
    needed. A path under a constant velocity-frame acceleration a (speed held within
    [v_min, v_max], turn rate |a_perp| / V, the speed floor's dV/dt >= (v_min - V) / tau) has
    |dv/dt| <= (|a| + max((v_min - V) / tau, 0)) max(1, v_max / V) (the own a is limited: its
    dV/dt is already at or above the floor), so its
    sampled (trapezoid) positions and the chords between them stay within A t^2 / 2 of the
    straight line p + v t; the pair's chords then stay within (A_i + A_j) t_end^2 / 2 of the
    straight relative line r0 + u t, whose smallest |.| over [0, t_end] is closed-form. A pair
    whose line minus that minus its reach clears the threshold (by more than a micron) is
    cleared: exactly, not only in the limit (the own path's first period at constant a0 is
    within |a0| dt^2 / 2 of the line, which the same bound covers)."""
    valid = f64(valid, np.bool_)
    n, m = valid.shape
    flags = np.zeros((2, n), dtype=np.bool_)  # any_near, any_check
    near, check = np.zeros((n, m), dtype=np.bool_), np.zeros((n, m), dtype=np.bool_)
    dist, thr = np.empty((n, m)), np.empty((n, m))
    _screen(f64(p), f64(v), f64(speed), f64(a_own), f64(nb_p), f64(nb_v), f64(nb_a), valid,
            f64(reach), prm.reach_gate_m, prm.min_separation_m + prm.margin_m, prm.v_min_mps,
            prm.v_max_mps, prm.floor_tau_s, dt_s, dt_s + prm.horizon_s, flags, near, check, dist,
            thr)
    return Screen(flags[0], flags[1].tolist(), near, check, dist, thr)


@njit("void(f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], f8[:, :, ::1], f8[:, :, ::1], f8[:, :, ::1], "
      "b1[:, ::1], f8[:, ::1], f8, f8, f8, f8, f8, f8, f8, b1[:, ::1], b1[:, ::1], b1[:, ::1], "
      "f8[:, ::1], f8[:, ::1])")
def _screen(P, V, S, A_OWN, NBP, NBV, NBA, VALID, REACH, gate, d_s_margin, v_min, v_max, tau,
            dt_s, t_end, flags, near, check, dist, thr):  # pragma: no cover (compiled)
    n, m = VALID.shape
    bend = 0.5 * t_end * t_end
    for i in range(n):
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        found = False
        for j in range(m):
            dist[i, j] = math.nan
            if VALID[i, j]:
                d = math.sqrt(pow(NBP[i, j, 0] - px, 2.0) + pow(NBP[i, j, 1] - py, 2.0)
                              + pow(NBP[i, j, 2] - pz, 2.0))
                dist[i, j] = d
                near[i, j] = d - REACH[i, j] < gate
                found = found or near[i, j]
        if not found:
            for j in range(m):
                dist[i, j] = math.nan
                thr[i, j] = d_s_margin
            continue
        flags[0, i] = True
        for j in range(m):
            thr[i, j] = py_min(d_s_margin, dist[i, j] - REACH[i, j])
        a_own = A_OWN[i]
        vx, vy, vz = V[i, 0], V[i, 1], V[i, 2]
        Vn = math.sqrt(vx * vx + vy * vy + vz * vz)
        slowest = py_max(py_min(S[i], Vn) - a_own * dt_s, 1e-9)  # |v| over the period
        own = a_own * py_max(1.0, v_max / slowest)
        for j in range(m):
            if not near[i, j]:
                continue
            rx, ry, rz = NBP[i, j, 0] - px, NBP[i, j, 1] - py, NBP[i, j, 2] - pz
            wx, wy, wz = NBV[i, j, 0], NBV[i, j, 1], NBV[i, j, 2]
            ux, uy, uz = wx - vx, wy - vy, wz - vz
            uu = ux * ux + uy * uy + uz * uz
            t = py_min(py_max((rx * ux + ry * uy + rz * uz) / -py_max(uu, 1e-300), 0.0), t_end)
            dx, dy, dz = rx + t * ux, ry + t * uy, rz + t * uz
            Vj = math.sqrt(wx * wx + wy * wy + wz * wz)
            bx, by, bz = NBA[i, j, 0], NBA[i, j, 1], NBA[i, j, 2]
            floor = py_max((v_min - Vj) / tau, 0.0) if tau > 0.0 else 0.0  # below v_min
            nb = ((math.sqrt(bx * bx + by * by + bz * bz) + floor) * py_max(1.0, v_max / Vj)
                  if Vj > 1e-9 else 0.0)  # at rest: stays put
            slack = math.sqrt(dx * dx + dy * dy + dz * dz) - (own + nb) * bend - REACH[i, j] - thr[i, j]
            check[i, j] = not slack > 1e-6  # NaN: not cleared
            flags[1, i] = flags[1, i] or check[i, j]


def limits(R_vn: np.ndarray, speed: np.ndarray, a: np.ndarray,
           prm: SafetyParams) -> tuple[np.ndarray, np.ndarray]:
    """For N followers, R_vn (N, 3, 3), speed (N,), a (N, 3): (`own_accel_bound` (N,),
    `limited` (N, 3)) of each, compiled (`_limits`)."""
    n = len(speed)
    bound, lim = np.empty(n), np.empty((n, 3))
    _limits(f64(R_vn), f64(speed), f64(a), _constants(prm), bound, lim)
    return bound, lim


def own_accel_bound(a_nom: list, speed: float, prm: SafetyParams, R_vn: list) -> float:
    """A bound on |a| of what Eq. (34)'s limits make of a_nom at the speed (`limited`): at
    most the rate limit's V omega_max across the path and the airframe's dV/dt along it; at
    most |a_nom| plus how far the dV/dt interval lies from 0 (above its top speed full
    throttle still decelerates, below v_min the floor accelerates); where the brake's correction or the flight path's room changes
    the perpendicular part (`path_room`: it may move it away from 0, the path at or beyond its
    limit), |limited| itself (the velocity frame is orthonormal). One follower of `limits`."""
    return float(limits(np.array([R_vn]), np.array([speed]), np.array([a_nom]), prm)[0][0])


def limited(R_vn: list, speed: float, a: list, prm: SafetyParams) -> list[float]:
    """The acceleration Eq. (34) with the Section 4 limits makes of `a` (a brake beyond the
    slowest dV/dt flown taken out along the heading, as the allocation does; rates scaled to
    omega_max, dV/dt to what the airframe can do at its speed, the vertical part within the
    flight path's room over the horizon, `path_room`, and the rate limit); R_vn the velocity
    frame's 3 x 3 (rows: NED), a and the result NED 3-lists. One follower of `limits`."""
    return limits(np.array([R_vn]), np.array([speed]), np.array([a]), prm)[1][0].tolist()


def path_room(R_vn: list, speed: float, a_y: float, prm: SafetyParams) -> tuple[float, float]:
    """(lo, hi): the velocity-frame z accelerations (with the lateral a_y) whose path, held over
    the horizon T, keeps its flight path within +-gamma_max (the allocation's limit), for
    R_22 > 0 (else Eq. 34's own: unbounded).

    The direction e(t) of a constant turn at rate w in the plane of v and a_perp is
    cos(w t) e_0 + sin(w t) e_perp, whose up component is sin(gamma_0) cos(w t)
    + (a_up / |a_perp|) sin(w t) <= max(sin gamma_0, 0) + a_up t / V for a_up >= 0 (sin x <= x),
    and likewise down: a_up <= V (sin gamma_max - max(sin gamma_0, 0)) / T and
    -a_up <= V (sin gamma_max - max(-sin gamma_0, 0)) / T keep it inside. a_perp's down
    component is R_21 a_y + R_22 a_z (the x axis is along v)."""
    r20, r21, r22 = R_vn[2]
    return _path_room(float(r20), float(r21), float(r22), float(speed), float(a_y),
                      _constants(prm))


def _constants(prm: SafetyParams) -> tuple:
    """The limits' constants as the kernels take them (`_LIMITS`)."""
    return tuple(float(getattr(prm, name)) for name in _LIMITS)


_LIMITS = ("drag_coeff_per_m", "thrust_accel_mps2", "omega_max_rps", "v_min_mps", "speed_tau_s",
           "floor_tau_s", "horizon_s", "sin_path_max")
"""The SafetyParams the limits read, in the order the kernels unpack them."""


@njit("UniTuple(f8, 2)(f8, f8, f8, f8, f8, UniTuple(f8, 8))")
def _path_room(r20, r21, r22, speed, a_y, c):  # pragma: no cover (compiled)
    """`path_room` from R_vn's bottom row."""
    horizon, sin_path_max = c[6], c[7]
    if r22 <= 0.0:
        return -math.inf, math.inf
    k = speed / horizon
    up = k * (sin_path_max - py_max(-r20, 0.0))  # sin gamma_0 = -R_20
    down = k * (sin_path_max - py_max(r20, 0.0))
    return (-up - r21 * a_y) / r22, (down - r21 * a_y) / r22


@njit("f8(f8, UniTuple(f8, 8))")
def _slowest(speed, c):  # pragma: no cover (compiled)
    """The slowest dV/dt the allocation flies at this speed: its floor (allocation.
    speed_floor_mps2) or the drag's with the throttle closed, whichever is the faster."""
    drag_c, _, _, v_min, speed_tau, _, _, _ = c
    brake = -drag_c * speed * speed
    if speed_tau <= 0.0:
        return brake
    return py_max(speed_floor_mps2(v_min, speed, speed_tau), brake)


@njit("Tuple((f8, f8, f8, b1))(f8[:, ::1], f8, f8, f8, f8, UniTuple(f8, 8))")
def _limited_frame(R, speed, ax, ay, az, c):  # pragma: no cover (compiled)
    """`limited` in the velocity frame: (dV/dt, a_y, a_z, whether the brake's correction or the
    path's room changed a_y or a_z)."""
    drag_c, thrust, omega, _, _, floor_tau, _, _ = c
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    a_v0 = r00 * ax + r10 * ay + r20 * az  # R^T a
    a_v1 = r01 * ax + r11 * ay + r21 * az
    a_v2 = r02 * ax + r12 * ay + r22 * az
    brake = drag_c * speed * speed
    slowest = _slowest(speed, c)
    # the brake the path cannot fly is not flown as a turn (allocation.py)
    a_v1, a_v2, braked = without_refused_brake(r00, r01, r02, r10, r11, r12, a_v0, a_v1, a_v2, slowest)
    scale = py_min(1.0, omega * speed / py_max(hypot(a_v1, a_v2), 1e-300))
    vdot = py_min(py_max(a_v0, slowest if floor_tau > 0.0 else -brake), thrust - brake)
    y, z = a_v1 * scale, a_v2 * scale
    lo, hi = _path_room(r20, r21, r22, speed, y, c)
    if lo <= z <= hi:  # unchanged, bit for bit, where the path has room
        return vdot, y, z, braked
    room = math.sqrt(py_max(pow(omega * speed, 2.0) - y * y, 0.0))
    return vdot, y, py_min(py_max(py_min(py_max(z, lo), hi), -room), room), True


@njit("void(f8[:, :, ::1], f8[::1], f8[:, ::1], UniTuple(f8, 8), f8[::1], f8[:, ::1])")
def _limits(R, S, A, c, bound, lim):  # pragma: no cover (compiled)
    drag_c, thrust, omega, _, _, floor_tau, _, _ = c
    for i in range(S.shape[0]):
        speed, ax, ay, az = S[i], A[i, 0], A[i, 1], A[i, 2]
        vdot, y, z, moved = _limited_frame(R[i], speed, ax, ay, az, c)
        for row in range(3):  # `limited`: R_vn [vdot, y, z]
            lim[i, row] = R[i, row, 0] * vdot + R[i, row, 1] * y + R[i, row, 2] * z
        if moved:  # `own_accel_bound`
            bound[i] = math.sqrt(vdot * vdot + y * y + z * z) * (1.0 + 1e-12)  # its rounding in NED
            continue
        drag = drag_c * speed * speed
        push = thrust - drag
        cap = hypot(py_max(drag, abs(push)), omega * speed)
        off = py_max(py_max(-push, _slowest(speed, c) if floor_tau > 0.0 else 0.0), 0.0)
        bound[i] = py_min(math.sqrt(pow(ax, 2.0) + pow(ay, 2.0) + pow(az, 2.0)) + off, cap)


def path(p: np.ndarray, v: np.ndarray, a: np.ndarray, times_s: np.ndarray,
         prm: SafetyParams) -> np.ndarray:
    """prediction.motion for one path, compiled: the positions (T, 3) at the times (T,)."""
    out = np.empty((len(times_s), 3))
    _path(f64(p), f64(v), f64(a), f64(times_s), prm.v_min_mps, prm.v_max_mps,
          prm.floor_tau_s, out)
    return out


@njit("f8(f8, f8, f8, f8, f8)")
def _speed(V, a, t, v_min, tau):  # pragma: no cover (compiled)
    """prediction._floored_speed at one time: the speed floor's law in closed form."""
    linear = V + a * t
    if tau <= 0.0 or V <= 1e-9:
        return linear
    c = a * tau  # v_min - u
    if V >= v_min - c:
        t1 = (V - v_min + c) / -a if a < 0.0 else math.inf
        return linear if t <= t1 else v_min - c * math.exp(-(t - t1) / tau)
    t1 = tau * math.log((v_min - V) / c) if a > 0.0 else math.inf
    return v_min + (V - v_min) * math.exp(-t / tau) if t <= t1 else v_min - c + a * (t - t1)


@njit("void(f8[:], f8[:], f8[:], f8[::1], f8, f8, f8, f8[:, :])")
def _path(p, v, a, times, v_min, v_max, tau, out):  # pragma: no cover (compiled)
    vx, vy, vz = v[0], v[1], v[2]
    Vn = math.sqrt(vx * vx + vy * vy + vz * vz)
    Vs = py_max(Vn, 1e-9)
    ex, ey, ez = vx / Vs, vy / Vs, vz / Vs
    a_t = a[0] * ex + a[1] * ey + a[2] * ez
    qx, qy, qz = a[0] - a_t * ex, a[1] - a_t * ey, a[2] - a_t * ez
    lat = math.sqrt(qx * qx + qy * qy + qz * qz)
    ls = py_max(lat, 1e-12)
    qx, qy, qz = qx / ls, qy / ls, qz / ls
    rate = lat / Vs
    lo, hi = py_min(Vn, v_min), py_max(Vn, v_max)
    x, y, z = p[0], p[1], p[2]
    out[0, 0], out[0, 1], out[0, 2] = x, y, z
    t_prev = ux = uy = uz = 0.0
    for k in range(len(times)):
        t = times[k]
        s = py_min(py_max(_speed(Vn, a_t, t, v_min, tau), lo), hi)
        c, sn = s * math.cos(rate * t), s * math.sin(rate * t)
        wx, wy, wz = c * ex + sn * qx, c * ey + sn * qy, c * ez + sn * qz
        if k > 0:
            h = 0.5 * (t - t_prev)
            x, y, z = x + h * (ux + wx), y + h * (uy + wy), z + h * (uz + wz)
            out[k, 0], out[k, 1], out[k, 2] = x, y, z
        t_prev, ux, uy, uz = t, wx, wy, wz


def chord_min(a: np.ndarray, b: np.ndarray) -> float:
    """prediction.chord_min_distance of the relative path b - a (same samples, (K + 1, 3))."""
    return _chord_min(f64(a), f64(b))


def chord_min_pairs(own: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """prediction.chord_min_distance(own[:, :, None] - nb[:, None]) of own paths (n, C, K + 1, 3)
    against the neighbours' (n, M, K + 1, 3), (n, C, M), the same doubles (`_chord_min` takes
    the same differences in the same order), without the (n, C, M, K + 1, 3) array between."""
    own, nb = f64(own), f64(nb)
    out = np.empty(own.shape[:2] + nb.shape[1:2])
    _chord_min_pairs(own, nb, out)
    return out


@njit("f8(f8[:, :], f8[:, :])")
def _chord_min(a, b):  # pragma: no cover (compiled)
    """The smallest |b - a| over the chords, as chord_min_distance computes it (its dot
    products' order, numpy's maximum / minimum, NaN anywhere: NaN)."""
    best = math.inf
    for k in range(1, len(a)):
        r0, r1, r2 = b[k - 1, 0] - a[k - 1, 0], b[k - 1, 1] - a[k - 1, 1], b[k - 1, 2] - a[k - 1, 2]
        q0, q1, q2 = b[k, 0] - a[k, 0], b[k, 1] - a[k, 1], b[k, 2] - a[k, 2]
        ux, uy, uz = q0 - r0, q1 - r1, q2 - r2
        uu = ux * ux + uy * uy + uz * uz
        s = py_min(py_max((r0 * ux + r1 * uy + r2 * uz) / -py_max(uu, 1e-300), 0.0), 1.0)
        dx, dy, dz = r0 + s * ux, r1 + s * uy, r2 + s * uz
        dd = dx * dx + dy * dy + dz * dz
        if dd < best or dd != dd:  # NaN stays
            best = dd
    return math.sqrt(best)


@njit("void(f8[:, :, :, ::1], f8[:, :, :, ::1], f8[:, :, ::1])")
def _chord_min_pairs(own, nb, out):  # pragma: no cover (compiled)
    for i in range(own.shape[0]):
        for c in range(own.shape[1]):
            for m in range(nb.shape[1]):
                out[i, c, m] = _chord_min(nb[i, m], own[i, c])


def held(rows: list[int], p: np.ndarray, v: np.ndarray, a0: np.ndarray, nb_p: np.ndarray,
         nb_v: np.ndarray, nb_a: np.ndarray, reach: np.ndarray, sc: Screen, times_s: np.ndarray,
         prm: SafetyParams, closest_m: np.ndarray, closest_nb: np.ndarray) -> list[bool]:
    """The nominal command (limited: a0, (k, 3)) of the followers `rows` for one period, then
    held, against their pairs sc.check, over the times (from now: filter._held_pairs): every
    threshold kept, per row; p, v and the neighbours' arrays are all N followers'. Into
    closest_m and closest_nb (N,) at the rows: the smallest predicted separation less reach
    and its neighbour's index."""
    ok = np.empty(len(rows), dtype=np.bool_)
    _held(np.array(rows, dtype=np.int64), f64(p), f64(v), f64(a0), f64(nb_p), f64(nb_v),
          f64(nb_a), f64(reach), sc.check, sc.threshold_m, f64(times_s), prm.v_min_mps,
          prm.v_max_mps, prm.floor_tau_s, ok, closest_m, closest_nb)
    return ok.tolist()


@njit("void(i8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1], f8[:, :, ::1], f8[:, :, ::1], "
      "f8[:, ::1], b1[:, ::1], f8[:, ::1], f8[::1], f8, f8, f8, b1[::1], f8[::1], i8[::1])")
def _held(rows, P, V, A0, NBP, NBV, NBA, REACH, CHECK, THR, times, v_min, v_max, tau,
          ok, closest, closest_nb):  # pragma: no cover (compiled)
    T = len(times)
    mine, theirs = np.empty((T, 3)), np.empty((T, 3))
    for r in range(len(rows)):
        i = rows[r]
        _path(P[i], V[i], A0[r], times, v_min, v_max, tau, mine)
        good = True
        best, best_j = math.inf, 0
        for j in range(CHECK.shape[1]):
            sep = math.inf
            if CHECK[i, j]:
                _path(NBP[i, j], NBV[i, j], NBA[i, j], times, v_min, v_max, tau, theirs)
                sep = _chord_min(mine[1:], theirs[1:]) - REACH[i, j]
                good = good and sep >= THR[i, j]
            if j == 0 or sep < best:  # min(range(M), key=sep.__getitem__)
                best, best_j = sep, j
        ok[r], closest[i], closest_nb[i] = good, best, best_j
