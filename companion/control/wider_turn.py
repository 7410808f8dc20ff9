"""A brake the speed floor refuses, flown as a wider turn.

Eq. (40) steers a follower onto its slot as a double integrator that may decelerate at will; a
plane flies no slower than v_min, and the allocation clips dV/dt at the slowest it flies
(`allocation.slowest_vdot_mps2`: the floor (v_min - V) / tau, or the airframe's own drag with
the throttle closed). On a straight track that loses nothing: a follower ahead of its slot at
v_min falls back at |v_d| - v_min >= 0, the slot's airspeed being V there. On a turn it can lose
everything. The rigid formation turns at omega about its centre, and a follower at radius rho
flying V turns at V / rho about it, so at v_min it falls back on its slot only where
rho > v_min / omega. A follower inside that radius gains on its slot at its slowest, is refused
Eq. (40)'s brake tick after tick, and nothing else in the laws lengthens its path. Seed 1's world
11 of the robustness sweep (ten UAVs, r_d 80.5 m, V 15 m/s, v_min 9.4 m/s): the follower of the
inner slot (-40, 40), 10.6 m/s on its 57 m circle, overshot it while forming up and came to rest
beside its neighbour of slot (-20, 20), 18 m inside that one's track and at the edge of its
obstacle radius: 9.4 m/s on a 46 m radius turns at 0.204 rad/s against the formation's 0.187, the
way back (a wider path) runs into the neighbour's repulsion, and the group never converged.

So the part of the brake that is refused, delta = slowest - a_x > 0 (a_x the command along the
velocity x_v), is taken off the horizontal acceleration across the track a_n (n the horizontal
normal to the heading), never beyond it: a <- a - sign(a_n) min(delta, |a_n|) n. At the same V
the turn's rate |a_n| / V falls by delta / V and its radius V^2 / |a_n| grows: the brake's intent,
to lose ground on the slot, flown by the only means left, and never a turn the other way. It
applies only where the follower already flies its slot's way: a slot running the other way (a
searcher sent off at a hand-off) is reached by turning round, which a wider turn would only
delay, and so is one running across. Eq. (40)'s velocity loop closes at the rate xi (1/s): a
heading error theta between the follower's airspeed vector and its slot's asks for a turn of
about xi theta rad/s, and where that passes omega_max the plane is turning round at its fastest.
Its command along x_v is then the projection of that turn, not a brake: at v_min behind a slot of
|v_d| > v_min it reads -xi (V - |v_d| cos theta) < 0 at theta past acos(V / |v_d|), and cutting
the turn by it left the turn too weak to ever align (the sweep's seed 3 world 2: nine UAVs
circling r_d 61 m at 0.37 rad/s, the follower of slot (-20, 20) thrown out while forming up
circled 80-200 m from its slot for 700 s, the cut switching on and off, its turn averaging half
of omega_max). So the turn is widened only within theta < min(omega_max / xi, 90 deg) (without
the velocity loop, xi = 0, wherever the slot runs the same way: v . v_d > 0); the refused
brake's vertical part is the allocation's business, its docstring. And it takes the formation's own law only: Eq. (40) without its repulsive terms
(avoidance.control_parts), whose brake is the one measured against the slowest and whose turn
is the one cut; the repulsion's brake and turn are left whole (two UAVs nose to nose are asked
to brake hard and turn apart: the brake is refused, the turn away stays). The safety filter
sees the result as its command to keep d_s with.
"""

from __future__ import annotations

import math

import numpy as np

from cloudtrack.scenario import VehicleConfig
from companion.control.allocation import slowest_vdot_mps2


def aligned_cosine(limits: VehicleConfig, xi: float) -> float:
    """cos of the largest heading error at which a turn is widened: min(omega_max / xi, 90 deg)
    (module docstring); xi the velocity gain of Eq. (40) (1/s)."""
    return 0.0 if xi <= 0.0 else math.cos(min(0.5 * math.pi, limits.omega_max_rps / xi))


def widen_turns(R_vn: np.ndarray, speed_mps: np.ndarray, air_vel_ned_mps: np.ndarray,
                slot_air_vel_ned_mps: np.ndarray, a_ned: np.ndarray, repulsion_ned_mps2: np.ndarray,
                limits: VehicleConfig, dt_s: float, xi: float) -> np.ndarray:
    """Eq. (40)'s command a_ned (N, 3) with each refused brake of the formation's law flown as a
    wider turn (module docstring); the very array where there is none. R_vn (N, 3, 3) velocity
    frame -> NED, speed (N,) m/s; the follower's and its slot's velocities in the air mass
    (N, 3); the sum of Eq. (40)'s repulsive terms in a_ned (N, 3; avoidance.control_parts);
    `limits` and the control period dt_s as the allocation takes them; xi Eq. (40)'s velocity
    gain. Follower by follower in plain floats (`widen_turn_one`)."""
    n = len(speed_mps)
    R = np.asarray(R_vn, dtype=float).reshape(n, 9).tolist()
    a = np.asarray(a_ned, dtype=float).reshape(n, 3).tolist()
    rep = np.asarray(repulsion_ned_mps2, dtype=float).reshape(n, 3).tolist()
    v = np.asarray(air_vel_ned_mps, dtype=float).reshape(n, 3).tolist()
    vd = np.asarray(slot_air_vel_ned_mps, dtype=float).reshape(n, 3).tolist()
    speeds = np.asarray(speed_mps, dtype=float).reshape(n).tolist()
    out = None
    aligned = aligned_cosine(limits, xi)
    for i in range(n):
        wider = widen_turn_one(R[i], speeds[i], v[i], vd[i], a[i], rep[i], limits, dt_s, aligned)
        if wider is not None:
            if out is None:
                out = np.array(a_ned, dtype=float)
            out[i] = wider
    return a_ned if out is None else out


def widen_turn_one(R: list[float], speed_mps: float, v: list[float], vd: list[float],
                   a: list[float], repulsion: list[float], limits: VehicleConfig,
                   dt_s: float, aligned: float) -> list[float] | None:
    """The wider turn for one follower in plain floats: R_v^n's 9 entries row by row, V, the
    air-mass velocities of the follower and of its slot, Eq. (40)'s a and its repulsive sum
    (3 each), `aligned_cosine` -> the new a, or None where the formation's brake is flown or
    the follower does not fly its slot's way (module docstring)."""
    xn, xe, xd = R[0], R[3], R[6]  # x_v in NED
    fn, fe, fd = (x + y for x, y in zip(a, repulsion))  # the formation's own law
    refused = slowest_vdot_mps2(limits, speed_mps, dt_s) - (xn * fn + xe * fe + xd * fd)
    h = math.hypot(xn, xe)
    if refused <= 0.0 or h < 1e-9:
        return None
    along = v[0] * vd[0] + v[1] * vd[1] + v[2] * vd[2]
    if along <= 0.0 or along * along <= aligned * aligned * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) \
            * (vd[0] * vd[0] + vd[1] * vd[1] + vd[2] * vd[2]):
        return None
    nn, ne = -xe / h, xn / h  # the heading's horizontal normal, to the right
    across = nn * fn + ne * fe
    cut = math.copysign(min(refused, abs(across)), across)
    return [a[0] - cut * nn, a[1] - cut * ne, a[2]]
