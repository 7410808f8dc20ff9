#!/usr/bin/env python3
"""Benchmark of one control step over N UAVs: the vectorised chain against a per-UAV loop.

One step is what the offline simulation (ground/offline/simulation.py) does per tick for one
group: this tick's density samples into the window, the measured gradient at the virtual leader
(quadratic fit over the group's recent samples), the mission step and the leader's guidance
step (companion.control.tick.group_tick), the desired states of every follower (Eq. 8-10),
collision avoidance against all other UAVs (Eq. 35-42 with the Hessian of A.1), allocation
(Eq. 34) and the speed loop (companion.control.tick.follower_tick).

The N UAVs fly a filled V (row k holds k + 1 UAVs, rows and slots 30 m apart) around one
leader turning near the first patch of scripts/scenarios/paper-measured.toml (paper.toml's
parameters with the gradient measured), each displaced from its slot by a few metres so that
some pairs are inside r_o and the repulsive terms are exercised. The sample window holds
1 s of samples of all N UAVs at the scenario's rate, at most 600.

The baseline, in this file only, computes the same step in plain Python floats with loops over
UAVs and over every pair (formation per UAV, Eq. 35-40 per pair, Eq. 34 and the speed loop per
UAV). The group part (window, gradient fit, mission, guidance) is one call per group, not per
UAV: both variants make the same call, and its time is shown on its own. Both must give the same
targets, accelerations, rates, throttles and speed-loop states to within 1e-6, else the run
stops with BaselineMismatch. Times are the minimum over several runs of time.perf_counter.

The safety filter (companion.control.safety) is left out of that comparison (the baseline
does not have it) and timed on its own beside it: one daemon's follower tick without and with
the filter, and the filter's call alone, for N - 1 neighbours (target: under 100 µs with 9),
against three encounters (`encounters`: the V as it flies, the V crossing ahead with some pairs
predicted, the V head-on with the filter acting), with how many pairs are predicted (the rest
the cheap bound clears).

Then the offline simulation's real-time factor (sim seconds per wall second) on paper.toml and
paper-measured.toml over a shortened run.

Target: N = 100 under 1 ms per vectorised step on one core. Numbers depend on the machine and
its load (printed): compare the ratios, not the times. OPENBLAS_CORETYPE and the thread
variables are reported as found, never changed here.

    .venv/bin/python scripts/bench_control.py [--quick] [--sizes N ...] [--sim-seconds S] [--scenario F]
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import platform
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from ground.offline.simulation import simulate  # noqa: E402
from cloudtrack.scenario import FormationConfig, Scenario, load_scenario  # noqa: E402
from companion.control import mission  # noqa: E402
from companion.control.allocation import body_rate_command_one  # noqa: E402
from companion.control.wider_turn import aligned_cosine, widen_turn_one  # noqa: E402
from companion.control.avoidance import MIN_DISTANCE_M, neighbours_all_pairs  # noqa: E402
from companion.control.field import GaussianField  # noqa: E402
from companion.control.sample_window import SampleWindow, add_samples, empty_window  # noqa: E402
from companion.control.formation import desired_states  # noqa: E402
from cloudtrack.geometry import GRAVITY_MPS2  # noqa: E402
from companion.control.frames import rot_y, rot_z  # noqa: E402
from companion.control.leader import LeaderState  # noqa: E402
from companion.control.speed_loop import SpeedLoopState  # noqa: E402
from companion.control.safety import filter_acceleration, one  # noqa: E402
from companion.control.params import ControlParams  # noqa: E402
from companion.control.tick import (  # noqa: E402
    FollowerCommand, GroupTick, Obstacles, OwnState, follower_tick, formation_targets, group_tick,
)

SCENARIOS = ROOT / "scripts" / "scenarios"
STEP_SCENARIO = SCENARIOS / "paper-measured.toml"
SIM_SCENARIOS = (SCENARIOS / "paper.toml", SCENARIOS / "paper-measured.toml")
SPACING_M = 30.0
"""Distance between rows of the V and between slots in a row."""
SLOT_JITTER_M = 6.0
"""Standard deviation of each UAV's horizontal displacement from its slot (forming up)."""
CLOSE_PAIR_M = 12.0
"""The last UAV is put this far abeam of the one before, so that every N > 1 has a pair inside
r_o (the repulsive terms and the Hessian of A.1 are then timed and checked)."""
WINDOW_S = 1.0
"""Sample history in the window: the measured-gradient fit's own look-back."""
WINDOW_CAP_SAMPLES = 600
"""At most this many samples: the offline simulation's window for the paper's three UAVs
(8 s x 25 Hz x 3 + 3 = 603); for large N only the newest ticks fit."""
T_NOW_S = 100.0
TOLERANCE = 1e-6
"""Largest absolute difference allowed between the two variants' outputs (SI units)."""
TARGET_RUN_S = {"full": 0.3, "quick": 0.02}
RUNS = {"full": 7, "quick": 3}


class BaselineMismatch(RuntimeError):
    """The loop baseline and the vectorised chain disagree: one of them is wrong."""


@dataclass(frozen=True)
class Case:
    """The inputs of one control step for N UAVs (everything the step reads)."""

    params: ControlParams
    group: mission.GroupState
    leader: LeaderState
    window: SampleWindow
    """Samples up to the previous tick."""
    sample_pos_w_m: np.ndarray
    sample_values: np.ndarray
    own: OwnState
    speed_state: SpeedLoopState
    acc_prev_ned_mps2: np.ndarray
    """What each UAV told its neighbours last tick (a_o,j of Eq. 40)."""

    @property
    def n(self) -> int:
        return self.own.pos_ned_m.shape[0]


PerUav = np.ndarray | list
"""(N,) or (N, 3): an array (vectorised) or nested lists of floats (loop)."""


@dataclass(frozen=True)
class StepResult:
    """What one step produces: Eq. (8)-(10) targets, Eq. (40) a_i, Eq. (34) rates and Vdot,
    throttle, the achieved acceleration and the next speed-loop state."""

    pos_d: PerUav
    vel_d: PerUav
    acc_d: PerUav
    acc: PerUav
    rates: PerUav
    vdot: PerUav
    throttle: PerUav
    achieved: PerUav
    v_ref: PerUav
    bias: PerUav


def v_offsets(n: int) -> np.ndarray:
    """p_{l,f}^l of a filled V: UAV 1 at the apex, row k (k + 1 slots) SPACING_M behind row k-1."""
    rows, k = [], 0
    while len(rows) < n:
        rows.extend((-k * SPACING_M, (j - k / 2) * SPACING_M, 0.0) for j in range(k + 1))
        k += 1
    return np.array(rows[:n])


def with_n_uavs(base: Scenario, n: int) -> Scenario:
    """The base scenario flown by n UAVs in a filled V (its [[uav]] tables repeated), on a
    holding circle wide enough for every slot to keep its airspeed on it (the scenario check):
    a slot e from the leader flies V (1 +- e / r_d), within [v_min, v_max] once
    r_d >= e / min(v_max / V - 1, 1 - v_min / V)."""
    offsets = v_offsets(n)
    g, veh = base.guidance, base.vehicle
    margin = min(veh.v_max_mps / g.speed_mps - 1.0, 1.0 - veh.v_min_mps / g.speed_mps)
    extent = float(np.linalg.norm(offsets[:, :2], axis=1).max())
    r_d = max(g.holding_radius_m, 1.01 * extent / margin)
    return replace(base, formation=FormationConfig(offsets),
                   guidance=replace(g, holding_radius_m=r_d),
                   uavs=tuple(base.uavs[i % len(base.uavs)] for i in range(n)))


def build_case(base: Scenario, n: int, seed: int = 7) -> Case:
    """N UAVs displaced from their V slots around a leader turning 150 m before the first patch."""
    rng = np.random.default_rng(seed)
    scenario = with_n_uavs(base, n)
    params = replace(ControlParams.from_scenario(scenario), safety=None)  # timed on its own
    wind = params.wind
    cloud = GaussianField.from_maxima(scenario.field.maxima, wind)
    centre_w = cloud.centers_w_m[0]
    leader = LeaderState(T_NOW_S, centre_w + np.array([-150.0, 20.0, 0.0]), chi=0.1, gamma=0.02,
                         chi_dot=0.05, gamma_dot=0.01, chi_ddot=0.02, gamma_ddot=-0.01,
                         speed_mps=params.guidance.speed_mps)
    target = desired_states(leader, params.offsets_l_m, wind)
    pos = target.pos_ned_m + np.column_stack([rng.normal(0.0, SLOT_JITTER_M, (n, 2)), rng.normal(0.0, 1.0, n)])
    if n > 1:
        pos[-1] = pos[-2] + np.array([0.0, CLOSE_PAIR_M, 0.0])
    chi = np.arctan2(target.vel_ned_mps[:, 1], target.vel_ned_mps[:, 0]) + rng.normal(0.0, 0.1, n)
    R_vn = rot_z(chi) @ rot_y(rng.normal(0.0, 0.03, n))
    lim = params.limits
    speed = np.clip(np.linalg.norm(target.vel_ned_mps, axis=1) + rng.normal(0.0, 0.5, n),
                    lim.v_min_mps + 0.5, lim.v_max_mps - 0.5)
    wind_ned = np.broadcast_to(params.wind.vel_ned_mps, (n, 3))
    vel = R_vn[:, :, 0] * speed[:, None] + wind_ned  # airspeed vector plus wind (tick.OwnState)
    own = OwnState(pos, vel, R_vn, speed, wind_ned)

    dt, ids = params.dt_s, np.arange(1, n + 1)
    window = empty_window(params.fit.max_window_s, min(WINDOW_CAP_SAMPLES, int(round(WINDOW_S / dt)) * n + n))
    for k in range(int(round(WINDOW_S / dt)), 0, -1):  # the last second, straight-line back
        t = T_NOW_S - k * dt
        pos_w = wind.pos_from_ned(pos - k * dt * vel, t)
        window = add_samples(window, t, pos_w, _measure(cloud, pos_w, params.sensor, rng), ids)
    pos_w = wind.pos_from_ned(pos, T_NOW_S)
    return Case(params, mission.initial_groups(n)[0], leader, window, pos_w,
                _measure(cloud, pos_w, params.sensor, rng), own,
                SpeedLoopState(speed + rng.normal(0.0, 0.5, n), rng.normal(0.0, 0.1, n)),
                rng.normal(0.0, 1.0, (n, 3)))


def _measure(cloud: GaussianField, pos_w: np.ndarray, sensor, rng) -> np.ndarray:
    return sensor.read(cloud.density(pos_w), rng)  # the sensor (cloudtrack.sensor)


def group_step(case: Case, formation_error_m: float) -> GroupTick:
    """Shared by both variants: this tick's samples in, gradient fit (or the oracle, which
    needs no window, as in the offline simulation), mission, guidance."""
    window = None if case.params.truth is not None else add_samples(
        case.window, T_NOW_S, case.sample_pos_w_m, case.sample_values, np.arange(1, case.n + 1))
    return group_tick(case.group, case.leader, formation_error_m, case.params, window)


# --------------------------------------------------------------------------- vectorised


def vectorised_step(case: Case) -> StepResult:
    """The project's chain, as ground/offline/simulation.py puts one step together."""
    own, p = case.own, case.params
    target = formation_targets([case.leader] * case.n, p.offsets_l_m, p.wind)
    err = np.linalg.norm(own.pos_ned_m - target.pos_ned_m, axis=1)
    group_step(case, float(err.max()))
    obs = Obstacles(*neighbours_all_pairs(own.pos_ned_m, own.vel_ned_mps, case.acc_prev_ned_mps2))
    cmd, speed = follower_tick(own, target, obs, case.speed_state, p)
    return StepResult(target.pos_ned_m, target.vel_ned_mps, target.acc_ned_mps2, cmd.acc_ned_mps2,
                      cmd.body.rates_rps, cmd.body.vdot_mps2, cmd.throttle,
                      cmd.acc_achieved_ned_mps2, speed.v_ref_mps, speed.bias_mps2)


@dataclass(frozen=True)
class DaemonInputs:
    """What one daemon's follower tick starts from (companion.node): UAV 1 alone, arrays (1, ...),
    with the N - 1 others as its obstacles (1, N - 1, ...)."""

    own: OwnState
    offsets_l_m: np.ndarray
    obstacles: Obstacles
    speed_state: SpeedLoopState


def daemon_inputs(case: Case) -> DaemonInputs:
    own, first = case.own, slice(0, 1)
    others = neighbours_all_pairs(own.pos_ned_m, own.vel_ned_mps, case.acc_prev_ned_mps2)
    return DaemonInputs(
        OwnState(own.pos_ned_m[first], own.vel_ned_mps[first], own.R_vn[first], own.speed_mps[first],
                 own.wind_ned_mps[first]),
        case.params.offsets_l_m[first], Obstacles(*(x[first] for x in others)),
        SpeedLoopState(case.speed_state.v_ref_mps[first], case.speed_state.bias_mps2[first]))


def daemon_step(case: Case, d: DaemonInputs) -> tuple[FollowerCommand, SpeedLoopState]:
    """UAV 1's share of the step as its daemon computes it: its targets and follower_tick."""
    target = formation_targets([case.leader], d.offsets_l_m, case.params.wind)
    return follower_tick(d.own, target, d.obstacles, d.speed_state, case.params)


def daemon_result(cmd: FollowerCommand, speed: SpeedLoopState) -> StepResult:
    t = cmd.target
    return StepResult(t.pos_ned_m, t.vel_ned_mps, t.acc_ned_mps2, cmd.acc_ned_mps2, cmd.body.rates_rps,
                      cmd.body.vdot_mps2, cmd.throttle, cmd.acc_achieved_ned_mps2, speed.v_ref_mps,
                      speed.bias_mps2)


def first_uav(r: StepResult) -> StepResult:
    return StepResult(*(np.asarray(x, dtype=float)[:1] for x in r.__dict__.values()))


# --------------------------------------------------------------------------- per-UAV loop


def _cross(a: list, b: list) -> list:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _rotate(R: list, x: list) -> list:
    return [R[0][0] * x[0] + R[0][1] * x[1] + R[0][2] * x[2],
            R[1][0] * x[0] + R[1][1] * x[1] + R[1][2] * x[2],
            R[2][0] * x[0] + R[2][1] * x[1] + R[2][2] * x[2]]


def loop_step(case: Case) -> StepResult:
    """The same step in plain Python floats, one UAV and one pair at a time."""
    prm, own, ld = case.params, case.own, case.leader
    wind, g, lim, sl, dt = prm.wind, prm.gains, prm.limits, prm.speed_loop, prm.dt_s
    P, Vel, Rv = own.pos_ned_m.tolist(), own.vel_ned_mps.tolist(), own.R_vn.tolist()
    Spd, Aprev, W = own.speed_mps.tolist(), case.acc_prev_ned_mps2.tolist(), own.wind_ned_mps.tolist()
    Vref, Bias = case.speed_state.v_ref_mps.tolist(), case.speed_state.bias_mps2.tolist()
    n = len(P)
    # the leader's frame, rates and motion: once per leader (Eq. 18-22)
    R_ln = (wind.R_wn @ ld.R_lw()).tolist()
    p_l = wind.pos_to_ned(ld.pos_w_m, ld.t_s).tolist()
    v_l, a_l = wind.vel_to_ned(ld.vel_w()).tolist(), wind.vec_to_ned(ld.acc_w()).tolist()
    w, wd = ld.omega_l().tolist(), ld.omega_dot_l().tolist()

    Pd, Vd, Ad, err_max = [], [], [], 0.0
    for i, o in enumerate(prm.offsets_l_m.tolist()):  # Eq. (8)-(10) per UAV
        wxo = _cross(w, o)
        rel_a = [x + y for x, y in zip(_cross(w, wxo), _cross(wd, o))]
        pd = [x + y for x, y in zip(p_l, _rotate(R_ln, o))]
        Pd.append(pd)
        Vd.append([x + y for x, y in zip(v_l, _rotate(R_ln, wxo))])
        Ad.append([x + y for x, y in zip(a_l, _rotate(R_ln, rel_a))])
        err_max = max(err_max, math.dist(P[i], pd))
    group_step(case, err_max)

    r_o2, inv_ro = g.r_o * g.r_o, 1.0 / g.r_o
    acc, rates, vdots, throttles, achieved, v_refs, biases = [], [], [], [], [], [], []
    for i in range(n):
        (px, py, pz), (vx, vy, vz), pd, vd, ad = P[i], Vel[i], Pd[i], Vd[i], Ad[i]
        rep, in_omega = [0.0, 0.0, 0.0], False
        for j in range(n):  # Eq. (37)-(40) per pair
            if j == i:
                continue
            qx, qy, qz = P[j]
            dx, dy, dz = px - qx, py - qy, pz - qz
            dist2 = dx * dx + dy * dy + dz * dz
            if dist2 > r_o2:
                continue
            in_omega = True  # Eq. (42): inside Omega_o
            if dist2 == r_o2:
                continue
            r = max(math.sqrt(dist2), MIN_DISTANCE_M)
            f = 1.0 / r - inv_ro
            beta = g.k_r * f / r**3  # A.1: Hessian = alpha d d^T - beta I
            alpha = g.k_r * (1.0 / r**6 + 3.0 * f / r**5)
            ov, oa = Vel[j], Aprev[j]
            wx, wy, wz = vx - ov[0], vy - ov[1], vz - ov[2]  # v_i - v_o,j
            ex, ey, ez = vd[0] - ov[0], vd[1] - ov[1], vd[2] - ov[2]  # v_d,i - v_o,j
            dw = alpha * (dx * wx + dy * wy + dz * wz)
            dv2 = ex * ex + ey * ey + ez * ez
            couple = ex * (ad[0] - oa[0]) + ey * (ad[1] - oa[1]) + ez * (ad[2] - oa[2])
            for c, (dc, wc) in enumerate(((dx, wx), (dy, wy), (dz, wz))):
                grad_r = -beta * dc  # gradient of Eq. (37)
                rep[c] += g.k * (dw * dc - beta * wc) * dv2 + 2.0 * g.k * grad_r * couple + grad_r
        e = [px - pd[0], py - pd[1], pz - pd[2]]
        en = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
        pull = g.k_a * (1.0 if en <= g.r_a else g.r_a / en)  # Eq. (36), bounded cone
        xi = 0.0 if in_omega else g.xi
        a = [ad[c] - rep[c] - xi * (Vel[i][c] - vd[c]) - pull * e[c] for c in range(3)]  # Eq. (40)
        R, V = Rv[i], Spd[i]
        a = widen_turn_one(R[0] + R[1] + R[2], V, [x - y for x, y in zip(Vel[i], W[i])],
                           [x - y for x, y in zip(vd, W[i])], a, rep, lim, dt,
                           aligned_cosine(lim, g.xi)) or a
        acc.append(a)

        # Eq. (34) within the envelope: the daemon's own per-UAV path
        vdot, q, rr = body_rate_command_one(own.R_vn[i], V, np.array(a), lim, dt, sl.tau_s)
        rates.append([0.0, q, rr])
        vdots.append(vdot)
        achieved.append(_rotate(R, [vdot, V * rr, -V * q]))  # R_v^n B u (Eq. 32)

        v_ref, bias = Vref[i], Bias[i]  # the speed loop
        if abs(v_ref - V) > sl.reset_mps:
            v_ref = V
        err = v_ref - V
        sin_gamma = min(1.0, max(-1.0, -R[2][0]))  # flight-path angle of the velocity frame
        drag = sl.drag_coeff_per_m * V * V + GRAVITY_MPS2 * sin_gamma
        raw = (vdot + sl.kp_per_s * err + bias + drag) / sl.thrust_accel_mps2
        throttles.append(min(1.0, max(0.0, raw)))
        saturated = (raw > 1.0 and err > 0) or (raw < 0.0 and err < 0)
        biases.append(bias + (0.0 if saturated else sl.ki_per_s2 * err * dt))
        v_refs.append(v_ref + min(max(vdot, -drag), sl.thrust_accel_mps2 - drag) * dt)
    return StepResult(Pd, Vd, Ad, acc, rates, vdots, throttles, achieved, v_refs, biases)


# --------------------------------------------------------------------------- measuring


def max_difference(a: StepResult, b: StepResult) -> float:
    return max(float(np.max(np.abs(np.asarray(x, dtype=float) - np.asarray(y, dtype=float)), initial=0.0))
               for x, y in zip(a.__dict__.values(), b.__dict__.values()))


def close_pairs(case: Case) -> int:
    p = case.own.pos_ned_m
    d2 = np.einsum("ijk,ijk->ij", p[:, None] - p[None], p[:, None] - p[None])
    return int(np.count_nonzero(d2[np.triu_indices(case.n, 1)] < case.params.gains.r_o**2))


def encounters(d: DaemonInputs) -> dict[str, Obstacles]:
    """UAV 1's neighbours as the filter is timed against them: the V as it flies ("V"); the
    V mirrored ahead of UAV 1 and flying across its track ("crossing": some pairs predicted,
    the nominal command kept); mirrored ahead and flying at it ("head-on": the filter acts)."""
    obs, p0 = d.obstacles, d.own.pos_ned_m[:, None]

    def turned(deg: float) -> Obstacles:
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return Obstacles(2.0 * p0 - obs.pos_ned_m, obs.vel_ned_mps @ Rz.T, obs.acc_ned_mps2 @ Rz.T,
                         obs.valid)

    return {"V": obs, "crossing": turned(90.0), "head-on": turned(180.0)}


def predicted(own: OwnState, obs: Obstacles, a_nom: np.ndarray, prm, dt_s: float) -> int:
    """How many of UAV 1's pairs the filter predicts (not cleared by the cheap bound)."""
    a_own = [one.own_accel_bound(a_nom[0].tolist(), float(own.speed_mps[0]), prm, own.R_vn[0].tolist())]
    sc = one.screen(own.pos_ned_m, own.vel_ned_mps, own.speed_mps, a_own, obs.pos_ned_m,
                    obs.vel_ned_mps, obs.acc_ned_mps2, obs.valid, np.zeros(obs.valid.shape), prm, dt_s)
    return int(sc.check.sum())


def us_per_call(fns: dict[str, Callable[[], object]], target_s: float, runs: int) -> dict[str, float]:
    """Per function the minimum over `runs` runs of the mean time per call, µs; each run lasts
    about target_s. The functions take turns run by run, so that a change in the machine's load
    falls on all of them alike; the collector is off while timing (as timeit does)."""
    reps = {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        fn()
        reps[name] = max(1, int(target_s / max(time.perf_counter() - t0, 1e-9)))
    best = dict.fromkeys(fns, math.inf)
    gc.disable()
    try:
        for _ in range(runs):
            for name, fn in fns.items():
                t0 = time.perf_counter()
                for _ in range(reps[name]):
                    fn()
                best[name] = min(best[name], (time.perf_counter() - t0) / reps[name])
    finally:
        gc.enable()
    return {name: t * 1e6 for name, t in best.items()}


def real_time_factor(path: Path, sim_s: float) -> tuple[float, float]:
    """(sim seconds per wall second, wall seconds) of the offline simulation over sim_s."""
    t0 = time.perf_counter()
    simulate(load_scenario(path).with_duration(sim_s))
    wall = time.perf_counter() - t0
    return sim_s / wall, wall


def _load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="a few seconds in all: N = 3, 10, 100, short timing runs, a 10 s simulation")
    ap.add_argument("--sizes", type=int, nargs="+", metavar="N",
                    help="numbers of UAVs (default 3 10 100 1000; with --quick 3 10 100)")
    ap.add_argument("--sim-seconds", type=float, metavar="S",
                    help="sim time of the real-time-factor runs (default 60; with --quick 10)")
    ap.add_argument("--scenario", type=Path, default=STEP_SCENARIO,
                    help="parameters of the benchmarked step (default %(default)s; paper.toml "
                    "for the oracle gradient)")
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    sizes = args.sizes or ([3, 10, 100] if args.quick else [3, 10, 100, 1000])
    sim_s = args.sim_seconds or (10.0 if args.quick else 60.0)
    if min(sizes) < 1 or not sim_s > 0:
        ap.error("sizes must be >= 1 and --sim-seconds > 0")

    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs "
          f"({len(os.sched_getaffinity(0))} usable), load average {_load()} (1/5/15 min)")
    print("env: " + ", ".join(f"{k}={os.environ.get(k, '(unset)')}" for k in
                              ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")))
    base = load_scenario(args.scenario)
    print(f"step: {args.scenario.name} (gradient {base.guidance.gradient}), "
          f"{base.run.rate_hz:g} Hz, r_o {base.avoidance.r_o:g} m, V formation {SPACING_M:g} m, "
          f"window {WINDOW_S:g} s capped at {WINDOW_CAP_SAMPLES} samples; min of {RUNS[mode]} runs")
    print(f"{'N':>6} {'pairs<r_o':>9} {'samples':>7} {'group µs':>9} {'vector µs':>10} "
          f"{'loop µs':>11} {'loop/vec':>8} {'max|diff|':>9}")
    vec_us, filter_us, daemon_us, daemon_lines = {}, {}, {}, []
    for n in sizes:
        case = build_case(base, n)
        loop = loop_step(case)
        diff = max_difference(vectorised_step(case), loop)
        daemon = daemon_inputs(case)
        diff_daemon = max_difference(daemon_result(*daemon_step(case, daemon)), first_uav(loop))
        if not max(diff, diff_daemon) < TOLERANCE:
            raise BaselineMismatch(f"N = {n}: vectorised (all, or UAV 1 alone) and loop differ by "
                                   f"{max(diff, diff_daemon):.3g} (> {TOLERANCE:g})")
        safe_case = replace(case, params=ControlParams.from_scenario(
            with_n_uavs(base, n)))
        a_nom = daemon_step(case, daemon)[0].acc_ned_mps2
        own = daemon.own
        prm = safe_case.params.safety
        filter_calls = {name: (lambda o=o: filter_acceleration(  # noqa: E731
            own.pos_ned_m, own.vel_ned_mps, own.R_vn, own.speed_mps, a_nom, o, prm, None,
            safe_case.params.dt_s)) for name, o in encounters(daemon).items()}
        us = us_per_call({"group": lambda: group_step(case, 0.0), "vec": lambda: vectorised_step(case),
                          "loop": lambda: loop_step(case), "daemon": lambda: daemon_step(case, daemon),
                          "safe": lambda: daemon_step(safe_case, daemon), **filter_calls},
                         TARGET_RUN_S[mode], RUNS[mode])
        vec_us[n] = us["vec"]
        filter_us[n] = {name: us[name] for name in filter_calls}
        daemon_us[n] = us["daemon"]
        filter_text = "; ".join(
            f"{name} {us[name]:.0f} µs (x{us[name] / us['daemon']:.2f} of the tick; "
            f"{predicted(own, o, a_nom, prm, safe_case.params.dt_s)} of {n - 1} pairs predicted, "
            f"{'changes' if filter_calls[name]().active[0] else 'keeps'} the command)"
            for name, o in encounters(daemon).items())
        # the loop's time includes the group step; its per-UAV share is measured without it
        loop_share = (us["loop"] - us["group"]) / n
        daemon_lines.append(f"one daemon, N = {n}: 1 follower with {n - 1} neighbours {us['daemon']:.0f} µs "
                            f"(the loop's per-UAV share {loop_share:.0f} µs, x{us['daemon'] / loop_share:.1f}); "
                            f"with the safety filter {us['safe']:.0f} µs; the filter alone: {filter_text}")
        samples = 0 if case.params.truth is not None else min(case.window.n_samples + n, case.window.capacity)
        print(f"{n:>6} {close_pairs(case):>9} {samples:>7} "
              f"{us['group']:>9.0f} {us['vec']:>10.0f} {us['loop']:>11.0f} {us['loop'] / us['vec']:>8.2f} "
              f"{diff:>9.1e}", flush=True)
    print("\n".join(daemon_lines))
    if 10 in filter_us:
        worst = max(filter_us[10]["V"], filter_us[10]["crossing"])
        verdict = "under" if worst < 100.0 else "NOT under"
        print(f"safety filter, 9 neighbours, pairs predicted and the command kept: {worst:.0f} µs per "
              f"follower tick (x{worst / daemon_us[10]:.2f} of the same run's tick), {verdict} the 100 µs "
              f"target at this load")
    if 100 in vec_us:
        verdict = "under" if vec_us[100] < 1000.0 else "NOT under"
        print(f"N = 100: {vec_us[100]:.0f} µs per vectorised step, {verdict} the 1 ms target")
    print(f"load average after the steps {_load()}")
    for path in SIM_SCENARIOS:
        rtf, wall = real_time_factor(path, sim_s)
        print(f"offline simulation {path.name}: {sim_s:g} sim s in {wall:.2f} wall s, "
              f"real-time factor {rtf:.1f}", flush=True)
    print(f"load average at the end {_load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
