"""Control allocation, Eq. (32)-(34): a NED acceleration to [Vdot, q, r] of the velocity frame.

The follower's acceleration is a^n = R_v^n B u^v with u^v = [Vdot, q, r] (Eq. 32-33), so
u^v = B^-1 R_n^v a^n (Eq. 34). The roll rate p does not enter Eq. (31) and is commanded 0.
The limits of Section 4 are then applied: |[p, q, r]| <= omega_max by scaling (q, r) together
(the turn keeps its axis), and Vdot clipped so that V + Vdot dt stays below v_max and V comes
to v_min no faster than the airframe's speed answers: Vdot >= (v_min - V) / tau
(`speed_floor_mps2`), tau = e L for the delay L from a throttle command to the airspeed's answer
(`[vehicle] speed_lag`; `speed_floor_tau_s`), at least the control period dt. The floor is a
feedback on V of gain 1 / tau, and a first-order loop delayed by L follows it without overshoot
for L / tau <= 1 / e. With a gain of 1 / dt (25 /s) PX4's SIH plane, whose airspeed answers a
throttle step about 0.5 s later (the daemons' command records: dV/dt + k_D V^2 + g sin(gamma)
best matches the throttle 0.36-0.60 s before), asked Vdot = -24 m/s^2 by Eq. (40) after a
hand-off, cut its throttle, fell through v_min 10 to 6.3 m/s, got Vdot >= +90 and full
throttle, and swung between 6.3 and 14.4 m/s. The built-in SITL's vehicle model answers in the
same step (L = 0), where the floor is one period as before. The safety filter predicts the same
law (safety.one.limited, prediction.motion), or it would predict a brake the plane does not
fly.

The flight path stays within +-gamma_max = flight_path_max (the autopilot's pitch limit,
FW_P_LIM_MAX): after the scaling, q is limited to gamma_dot <= k (gamma_max - gamma) and
gamma_dot >= k (-gamma_max - gamma) with k = omega_max / gamma_max, so that the pitch rate
allowed falls from omega_max in level flight (where the bound cannot act) to 0 at the limit,
which the path approaches without overshoot. Eq. (34) itself bounds
only |[p, q, r]|, so a vertical acceleration held for a few seconds (the safety filter's escape
over or under a holder's circle, kept tick after tick) is a loop: PX4's SIH plane, a searcher
meeting a holder's circle, pitched to +84 deg in one flight and -84 deg (a 90 m dive) in the
next, at 9-10 m/s.

What the speed limits refuse is not flown by pitching the path (its intent on a turn is flown
before the filter as a wider turn: companion.control.wider_turn). Eq. (40) asks for the vector
difference of velocities, so a UAV whose formation slot runs the other way (a searcher sent off
on a new heading at a hand-off) is asked mostly to brake, far beyond what V >= v_min allows; Vdot
is clipped, but in a velocity frame pitched by gamma that horizontal demand also has a z part
sin(gamma) a_h, and Eq. (34) flies it as q: the path turns away from the horizontal to shed
horizontal speed, which steepens it further, gamma_dot = |a_h| sin(gamma) / V, unstable with a
time constant V / |a_h| (0.6 s). Flown on PX4's SIH plane (the daemon's command record): at
V = v_min, a_nom 21 m/s^2 mostly backwards, filter idle, q grew from -0.17 to -0.48 rad/s in 2 s
and the plane dived at -84 deg through 90 m; the sign of gamma picks a zoom or a dive (+84 deg
in another flight). That z part is right only while the brake along the path is flown (it keeps
the acceleration horizontal); so the brake a_x beyond the slowest dV/dt flown, the speed floor's
(v_min - V) / tau or the airframe's own with the throttle closed, -k_D V^2 (drag_coeff), whichever
is the less, is taken out of a along the heading h (x_v's horizontal part): a - e h with
e cos(gamma) = a_x - that, whose z part no longer holds the horizontal brake. Vdot itself (the
speed loop's command) is as before; in level flight (h = x_v) nothing changes. An excess the
other way (more thrust than there is) turns the path back to level, gamma_dot = -a_h sin(gamma)
/ V, and is left as it is.

Below v_min the climb yields to speed (the underspeed priority of a total-energy controller, as
PX4's and ArduPilot's TECS have it): Eq. (34) asks q = -a_z / V, which grows as V falls, while
the throttle that should restore V is already saturated (a real plane in a turn at full throttle
bleeds speed: PX4's SIH plane, flown at 11.5 m/s with v_min 10, fell to 8 m/s in a hard turn
where a searcher met a holder's circle). There gravity must supply the speed loop's own
correction: the floor asks Vdot = (v_min - V) / tau with tau = 1 / k_p (speed_loop.py), and
-g sin(gamma_u) = (v_min - V) / tau gives the flight path gamma_u it takes, the upper limit in
place of gamma_max (gamma_dot <= k (gamma_u - gamma), gamma_u >= -gamma_max).

V and R_v^n are the airspeed's (companion.control.tick.OwnState): the model of Eq. (27)-(33)
is the motion through the air mass (Section 2.2), whose constant wind leaves the acceleration
a^n unchanged, and [v_min, v_max] are airspeed limits (FW_AIRSPD_MIN / FW_AIRSPD_MAX).

Eq. (34) takes N followers follower by follower, compiled (cloudtrack.jit, with the arithmetic
of the plain floats it was written in; numpy's per-call cost on (N, 3) arrays was most of the
vectorised functions' time): `body_rate_commands` and, for one follower (a daemon's tick),
`body_rate_command_one` share `_body_rate`. The commanded
acceleration is here twice, `commanded_acceleration` (N followers, in the order of the
contraction the offline simulation's recorded runs were flown with) and
`commanded_acceleration_one` (the daemon's); they differ by rounding only, and
tests/control/test_allocation.py checks they agree to 1e-12 over random inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cloudtrack.geometry import GRAVITY_MPS2
from cloudtrack.jit import f64, njit, py_max, py_min
from cloudtrack.scenario import VehicleConfig


def B(V: np.ndarray) -> np.ndarray:
    """B of Eq. (33), (N,) -> (N, 3, 3)."""
    V = np.asarray(V, dtype=float)
    M = np.zeros(V.shape + (3, 3))
    M[..., 0, 0], M[..., 1, 2], M[..., 2, 1] = 1.0, V, -V
    return M


def B_inv(V: np.ndarray) -> np.ndarray:
    """B^-1 of Eq. (33) (full rank for V > 0), (N,) -> (N, 3, 3)."""
    V = np.asarray(V, dtype=float)
    if np.any(V <= 0):
        raise ValueError(f"B is singular unless V > 0 (Eq. 33), got V = {V}")
    M = np.zeros(V.shape + (3, 3))
    M[..., 0, 0], M[..., 1, 2], M[..., 2, 1] = 1.0, -1.0 / V, 1.0 / V
    return M


@dataclass(frozen=True)
class BodyRateCommand:
    vdot_mps2: np.ndarray
    """Commanded dV/dt, (N,), m/s^2 (for the speed loop, not a throttle)."""
    rates_rps: np.ndarray
    """[p, q, r] of the velocity frame, (N, 3), rad/s; p = 0."""


def body_rate_commands(R_vn: np.ndarray, speed: np.ndarray, a_ned: np.ndarray,
                       limits: VehicleConfig, dt_s: float, speed_tau_s: float) -> BodyRateCommand:
    """u^v = B^-1 R_n^v a (Eq. 34) for all followers, with the limits of Section 4 applied.

    R_vn (N, 3, 3) velocity frame -> NED, speed (N,) m/s, a_ned (N, 3) m/s^2; dt_s is the step
    over which the command is held (for the speed clip); `limits`: the vehicle's v_min, v_max and
    omega_max (and the speed floor's lag, `speed_floor_tau_s`); speed_tau_s the speed loop's
    time constant 1 / k_p (the underspeed priority, module docstring). Follower by follower,
    compiled (`_body_rate`).
    """
    V = f64(speed).reshape(-1)
    n = V.shape[0]
    _positive(V)
    vdot, rates = np.empty(n), np.zeros((n, 3))
    c = _constants(limits, dt_s, speed_tau_s)
    _body_rates(f64(R_vn).reshape(n, 3, 3), V, f64(a_ned).reshape(n, 3), c, vdot, rates)
    return BodyRateCommand(vdot_mps2=vdot, rates_rps=rates)


def _positive(speed: np.ndarray) -> None:
    if np.any(speed <= 0.0):
        raise ValueError(f"B is singular unless V > 0 (Eq. 33), got V = {speed[speed <= 0.0][0]}")


def _constants(limits: VehicleConfig, dt_s: float, speed_tau_s: float) -> tuple:
    """What `_body_rate` reads, in its order: v_min, v_max, omega_max, k_D, the speed floor's
    tau, dt, gamma_max (rad), the speed loop's tau."""
    return (float(limits.v_min_mps), float(limits.v_max_mps), float(limits.omega_max_rps),
            float(limits.drag_coeff_per_m), float(speed_floor_tau_s(limits, dt_s)), float(dt_s),
            math.radians(limits.flight_path_max_deg), float(speed_tau_s))


def commanded_acceleration(R_vn: np.ndarray, speed: np.ndarray, command: BodyRateCommand) -> np.ndarray:
    """The NED acceleration the limited command asks of the vehicle, R_v^n B u^v (Eq. 32),
    (N, 3) m/s^2: what a follower should tell its neighbours it is doing (the raw Eq. (40)
    output can be far beyond what the airframe delivers). Compiled (`_commanded`), in the
    order of numpy's three-operand contraction sum_jk (R_ij B_jk) u_k that this was first
    written as."""
    V = f64(speed).reshape(-1)
    n = V.shape[0]
    out = np.empty((n, 3))
    _commanded(f64(R_vn).reshape(n, 3, 3), V, f64(command.vdot_mps2).reshape(n),
               f64(command.rates_rps).reshape(n, 3), out)
    return out


@njit("void(f8[:, :, ::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1])")
def _commanded(R, V, VDOT, RATES, out):  # pragma: no cover (compiled)
    for i in range(V.shape[0]):
        v, vd, q, r = V[i], VDOT[i], RATES[i, 1], RATES[i, 2]
        for row in range(3):  # B u^v = [Vdot, V r, -V q] (Eq. 33)
            out[i, row] = (0.0 + R[i, row, 0] * vd + (R[i, row, 1] * v) * r) + (R[i, row, 2] * -v) * q


def speed_floor_tau_s(limits: VehicleConfig, dt_s: float) -> float:
    """The speed floor's time constant tau (module docstring): e times the airframe's speed lag
    L (`[vehicle] speed_lag`), the fastest first-order approach a loop delayed by L follows
    without overshoot (L / tau <= 1 / e); never less than the control period dt_s (a lag of 0:
    V may reach v_min in one period)."""
    return max(math.e * float(limits.speed_lag_s), dt_s)


@njit("f8(f8, f8, f8)")
def speed_floor_mps2(v_min_mps: float, speed_mps: float, tau_s: float) -> float:
    """The slowest dV/dt asked of a plane at V: (v_min - V) / tau (`speed_floor_tau_s`),
    V coming down to v_min, or up to it from below, as exp(-t / tau). The one rule of the
    allocation and of the safety filter's model of it (safety.one.limited; the paths it
    predicts, prediction.motion and one.path, are this law's solution)."""
    return (v_min_mps - speed_mps) / tau_s


@njit("f8(f8, f8, f8, f8)")
def slowest_vdot(v_min_mps: float, speed_mps: float, floor_tau_s: float, drag_coeff_per_m: float) -> float:
    """The slowest dV/dt flown at V (module docstring): the speed floor (`speed_floor_mps2`)
    or the airframe's own deceleration with the throttle closed, -k_D V^2, whichever is the
    less. What Eq. (40) asks below it is refused (its part along the path is taken out by
    `without_refused_brake`, its intent flown as a wider turn by companion.control.wider_turn)."""
    return py_max(speed_floor_mps2(v_min_mps, speed_mps, floor_tau_s),
                  -drag_coeff_per_m * speed_mps * speed_mps)


def slowest_vdot_mps2(limits: VehicleConfig, speed_mps: float, dt_s: float) -> float:
    """`slowest_vdot` of the vehicle's limits at V, for the control period dt_s."""
    return slowest_vdot(limits.v_min_mps, speed_mps, speed_floor_tau_s(limits, dt_s),
                        limits.drag_coeff_per_m)


@njit("Tuple((f8, f8, b1))(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8)")
def without_refused_brake(r00: float, r01: float, r02: float, r10: float, r11: float, r12: float,
                          ax: float, ay: float, az: float,
                          slowest: float) -> tuple[float, float, bool]:
    """a^v's y and z parts with the brake a_x beyond `slowest` (the slowest dV/dt flown) taken
    out of a along the heading h = x_v's horizontal part / cos(gamma) (module docstring), and
    whether there was one; R_v^n's top two rows given. Shared by the safety filter's model."""
    cos_g = math.sqrt(r00 * r00 + r10 * r10)  # |x_v's horizontal part|
    if ax < slowest and cos_g > 1e-9:  # a brake the path cannot fly
        e = (ax - slowest) / (cos_g * cos_g)
        return ay - e * (r00 * r01 + r10 * r11), az - e * (r00 * r02 + r10 * r12), True
    return ay, az, False


@njit("f8(f8, f8, f8, f8, f8, f8)")
def _q_to_path(r20: float, r21: float, r22: float, r: float, gamma_target: float,
               rate_per_s: float) -> float:
    """The q with gamma_dot = k (gamma_target - gamma), k = rate_per_s (module docstring).
    x_v turns as [0, r, -q] in its frame, so d(sin gamma)/dt = q R_22 - r R_21 (R_v^n's bottom
    row; a velocity frame rolled about x, as the kinematic model's, has R_21 != 0), for
    R_22 > 0."""
    sin_g = py_min(1.0, py_max(-1.0, -r20))  # x_v's down component is -sin(gamma)
    gamma, cos_g = math.asin(sin_g), math.sqrt(1.0 - sin_g * sin_g)
    return (cos_g * rate_per_s * (gamma_target - gamma) + r * r21) / r22


@njit("Tuple((f8, f8, f8))(f8[:, ::1], f8, f8, f8, f8, UniTuple(f8, 8))")
def _body_rate(R, speed, an, ae, ad, c):  # pragma: no cover (compiled)
    """Eq. (34) with Section 4's limits for one follower: R_v^n (3, 3), V m/s > 0, a^n m/s^2,
    c `_constants` -> (Vdot m/s^2, q, r rad/s), p = 0."""
    v_min, v_max, omega_max, drag, floor_tau, dt_s, g_max, speed_tau_s = c
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    ax = r00 * an + r10 * ae + r20 * ad  # a^v = R_n^v a (Eq. 34)
    ay = r01 * an + r11 * ae + r21 * ad
    az = r02 * an + r12 * ae + r22 * ad
    lo = speed_floor_mps2(v_min, speed, floor_tau)
    hi = (v_max - speed) / dt_s
    vdot = py_min(py_max(ax, lo), hi)
    slowest = slowest_vdot(v_min, speed, floor_tau, drag)
    ay, az, _ = without_refused_brake(r00, r01, r02, r10, r11, r12, ax, ay, az, slowest)
    q, r = -az / speed, ay / speed  # u^v = B^-1 a^v (Eq. 33-34)
    scale = py_min(1.0, omega_max / py_max(math.sqrt(q * q + r * r), 1e-300))
    q, r = q * scale, r * scale
    if r22 > 0.0:  # the flight path's limits (module docstring; an inverted frame is Eq. 34's)
        rate = omega_max / g_max  # omega_max at level, 0 at the limit
        top = g_max
        if speed < v_min:  # underspeed: the climb yields to speed
            sin_u = py_min(1.0, (v_min - speed) / (GRAVITY_MPS2 * speed_tau_s))
            top = py_max(-g_max, -math.asin(sin_u))
        q = py_min(py_max(q, _q_to_path(r20, r21, r22, r, -g_max, rate)),
                   _q_to_path(r20, r21, r22, r, top, rate))
    return vdot, q, r


@njit("void(f8[:, :, ::1], f8[::1], f8[:, ::1], UniTuple(f8, 8), f8[::1], f8[:, ::1])")
def _body_rates(R, V, A, c, vdot, rates):  # pragma: no cover (compiled)
    for i in range(V.shape[0]):
        vdot[i], rates[i, 1], rates[i, 2] = _body_rate(R[i], V[i], A[i, 0], A[i, 1], A[i, 2], c)


def body_rate_command_one(R_vn: np.ndarray, speed_mps: float, a_ned: np.ndarray,
                          limits: VehicleConfig, dt_s: float,
                          speed_tau_s: float) -> tuple[float, float, float]:
    """`body_rate_commands` for one follower (a daemon's tick): R_vn (3, 3), speed m/s,
    a_ned (3,) m/s^2 -> (Vdot m/s^2, q, r rad/s), p = 0."""
    speed = float(speed_mps)
    _positive(np.array([speed]))
    an, ae, ad = np.asarray(a_ned, dtype=float).tolist()
    return _body_rate(f64(R_vn).reshape(3, 3), speed, an, ae, ad,
                      _constants(limits, dt_s, speed_tau_s))


def commanded_acceleration_one(R_vn: np.ndarray, speed_mps: float, vdot_mps2: float, q_rps: float,
                               r_rps: float) -> np.ndarray:
    """`commanded_acceleration` for one follower in plain floats (the module docstring says
    why both exist): R_v^n B u^v (Eq. 32), (3,) m/s^2."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R_vn.tolist()
    V = float(speed_mps)
    bx, by, bz = vdot_mps2, V * r_rps, -V * q_rps  # B u^v (Eq. 33)
    return np.array([r00 * bx + r01 * by + r02 * bz, r10 * bx + r11 * by + r12 * bz,
                     r20 * bx + r21 * by + r22 * bz])
