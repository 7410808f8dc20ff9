"""The flat formation's vertical gradient (companion.control.weave): the lock-in of the density
against an altitude weave, its standard error, and the weave the leader flies."""

import math
from dataclasses import replace

import numpy as np
import pytest

from cloudtrack.scenario import GuidanceConfig
from companion.control import guidance
from companion.control.estimation import GradientEstimate
from companion.control.field import GaussianField
from companion.control.sample_window import SampleWindow
from companion.control.weave import VerticalWeave, lockin, shrunk, weaves, with_vertical

V, R_D, SIGMA, NOISE = 16.0, 80.0, 120.0, 0.5
TRIANGLE = np.array([[0.0, 0.0, 0.0], [-20.0, -20.0, 0.0], [-20.0, 20.0, 0.0]])
WEAVE = VerticalWeave.derive(V, R_D, 80.0, 0.5, SIGMA, 25.0, 5.0, 4.0, 28.3)
G_TRUE = np.array([0.03, -0.02, 0.015])
H_TRUE = np.array([[-0.004, 0.001, 0.0], [0.001, -0.003, 0.0], [0.0, 0.0, -0.002]])


def circling_triangle(amplitude_m: float, omega_rps: float, window_s: float, rate_hz: float = 25.0):
    """Times, sample positions (wind frame, the triangle's slots rotating with a leader on the
    r_d circle about the origin, all weaving amplitude_m at omega_rps) and uav ids."""
    t = np.arange(0.0, window_s, 1.0 / rate_hz)
    th = V / R_D * t
    heading = th + math.pi / 2
    c, s = np.cos(heading), np.sin(heading)
    pos = []
    for x, y, _ in TRIANGLE:
        px = R_D * np.cos(th) + c * x - s * y
        py = R_D * np.sin(th) + s * x + c * y
        pz = -100.0 - amplitude_m * np.sin(omega_rps * t)
        pos.append(np.stack([px, py, pz], axis=1))
    pos = np.stack(pos, axis=1).reshape(-1, 3)
    return np.repeat(t, 3), pos, np.tile([1, 2, 3], t.size)


def quadratic(pos: np.ndarray, centre: np.ndarray) -> np.ndarray:
    d = pos - centre
    return 30.0 + d @ G_TRUE + 0.5 * np.einsum("ij,jk,ik->i", d, H_TRUE, d)


def window_of(t, pos, value) -> SampleWindow:
    return SampleWindow(t, pos, value, np.zeros(t.size, dtype=np.int64), 1e9, t.size)


def test_lockin_stderr_matches_the_spread_over_noise_seeds():
    """Given a known quadratic field (its vertical curvature too) sampled by the circling,
    weaving triangle with Gaussian noise, when the lock-in runs on 300 noise seeds, then its
    estimates of dP/dz scatter by its own standard error (within the 3-sigma sampling error of
    a standard deviation over 300 seeds, 12 %) about the true slope."""
    amp = 2.0
    t, pos, _ = circling_triangle(amp, WEAVE.omega_rps, WEAVE.window_s)
    centre = np.array([R_D, 0.0, -100.0])
    clean = quadratic(pos, centre)
    var = np.full(t.size, NOISE**2)
    rng = np.random.default_rng(7)
    est, se = [], []
    for _ in range(300):
        s = lockin(window_of(t, pos, clean + rng.normal(0.0, NOISE, t.size)), centre, t[-1],
                   WEAVE, var)
        est.append(s.g_z)
        se.append(s.stderr)
    est, se = np.array(est), np.array(se)
    spread = est.std(ddof=1)
    assert abs(spread / se.mean() - 1.0) < 3.0 / math.sqrt(2 * 299), (spread, se.mean())
    # the slope at the samples' mean altitude, which the weave centres on the query's
    assert abs(est.mean() - G_TRUE[2]) < 3.0 * se.mean() / math.sqrt(300)


def test_a_weave_off_the_circle_harmonics_keeps_the_ideal_stderr():
    """Given the weave at 3/2 of the circle's rate over two laps, when the lock-in fits the
    horizontal quadratic beside it, then its standard error is the lock-in's ideal sigma_n
    sqrt(2 / N) / A to 10 % (the far side of the circle's lower locality weight and the slow
    trend's columns cost 6 %): the horizontal columns take none of the weave's signal. A weave at
    the circle's own rate is nearly one of those columns (dz is linear in x, y on a circle; the
    slots' circles differ only by their offsets): its standard error is four times as wide."""
    amp = 2.0
    t, pos, _ = circling_triangle(amp, WEAVE.omega_rps, WEAVE.window_s)
    centre = np.array([R_D, 0.0, -100.0])
    var = np.full(t.size, NOISE**2)
    s = lockin(window_of(t, pos, quadratic(pos, centre)), centre, t[-1], WEAVE, var)
    ideal = NOISE * math.sqrt(2.0 / t.size) / amp
    assert s.stderr == pytest.approx(ideal, rel=0.1)
    t, pos, _ = circling_triangle(amp, V / R_D, WEAVE.window_s)
    at_circle_rate = replace(WEAVE, omega_rps=V / R_D)
    s_bad = lockin(window_of(t, pos, quadratic(pos, centre)), centre, t[-1], at_circle_rate, var)
    assert s_bad.stderr > 4.0 * ideal


def test_weave_derived_from_the_circle_and_the_mission_tolerance():
    """The paper's world: period 2/3 of a lap (20.9 s), window two laps (62.8 s); the
    triangle's amplitude on its 80 m circle (P = 32, sigma_n = 0.5) about 1.9 m, a lone
    holder's sqrt 3 wider, never more than converge_tol."""
    assert 2 * math.pi / WEAVE.omega_rps == pytest.approx(2 / 3 * 2 * math.pi * R_D / V)
    assert WEAVE.window_s == pytest.approx(4 * math.pi * R_D / V)
    p = 50.0 * math.exp(-(R_D / SIGMA) ** 2)
    a3, a1 = WEAVE.amplitude_m(p, NOISE**2, 3), WEAVE.amplitude_m(p, NOISE**2, 1)
    assert 1.5 < a3 < 2.3 and a1 == pytest.approx(a3 * math.sqrt(3))
    assert WEAVE.amplitude_m(0.5, NOISE**2, 3) == 5.0 and WEAVE.amplitude_m(math.nan, 0.25, 3) == 5.0


def test_leader_flies_the_weave_amplitude_on_its_circle():
    """Given a leader circling a patch at its own altitude on the analytic gradient (Eq. 26
    pulls it back to the maximum's altitude at V / r_d), when it adds gamma_w(t) for a 2 m
    weave, then its altitude swings 2 m to either side (within 10 %: Eq. 14's sin and the
    circle's own small error)."""
    cfg = GuidanceConfig(holding_radius_m=R_D, L1_m=80.0, L2_m=80.0, T_chi_s=0.5,
                         T_gamma_s=0.5, speed_mps=V)
    field = GaussianField.empty().with_patches(np.array([[0.0, 0.0, -100.0]]),
                                               np.array([100.0]), np.array([SIGMA]))
    leader = guidance.initial_leader(np.array([0.0, -R_D, -100.0]), 0.0, 0.0, V, 0.0)
    dt, z = 0.04, []
    for k in range(int(200.0 / dt)):
        _, g = field.density_and_gradient(leader.pos_w_m)
        leader = guidance.track_gradient(leader, np.asarray(g).reshape(3), cfg, dt,
                                         WEAVE.gamma_rad(leader.t_s, 2.0))
        if leader.t_s > 100.0:
            z.append(leader.pos_w_m[2])
    z = np.array(z)
    assert 0.5 * (z.max() - z.min()) == pytest.approx(2.0, rel=0.1)
    assert abs(z.mean() + 100.0) < 0.2


def test_formations_that_weave():
    """Slots whose cross-track offsets (y, z) lie on a line sweep a plane with the track and
    weave: the paper's triangle, level or with slots 10 m above and below, and a group of one or
    two; four slots off that line do not."""
    stacked = TRIANGLE + np.array([[0, 0, 0], [0, 0, 10.0], [0, 0, -10.0]])
    four = np.vstack([stacked, [[-40.0, 0.0, 20.0]]])
    assert weaves(TRIANGLE, 4.0) and weaves(stacked, 4.0)
    assert weaves(TRIANGLE[:1], 4.0) and weaves(stacked[:2], 4.0)
    assert not weaves(four, 4.0)


def test_noise_below_one_standard_error_climbs_nothing():
    assert shrunk(0.9, 1.0) == 0.0 and shrunk(-0.5, 1.0) == 0.0
    assert shrunk(10.0, 1.0) == pytest.approx(9.9) and shrunk(1.0, math.inf) == 0.0


def test_a_holders_lockin_takes_only_its_samples_since_the_hand_off():
    """Given a window whose older half was flown before a hand-off in another field (the
    formation's slot, 30 density units off), when the lock-in is told the hand-off time, then
    it reports g_z unobserved until a whole window has been flown since, and then the true
    slope, untouched by what came before (within three of its standard errors)."""
    t, pos, _ = circling_triangle(2.0, WEAVE.omega_rps, 2.0 * WEAVE.window_s)
    centre = np.array([R_D, 0.0, -100.0])
    handoff = WEAVE.window_s
    value = quadratic(pos, centre) + np.where(t < handoff, 30.0 * np.sin(0.7 * t), 0.0)
    win, var = window_of(t, pos, value), np.full(t.size, NOISE**2)
    half = t <= handoff + 0.5 * WEAVE.window_s
    early = lockin(window_of(t[half], pos[half], value[half]), centre, float(t[half][-1]),
                   WEAVE, var[half], handoff)
    assert math.isinf(early.stderr) and early.g_z == 0.0
    s = lockin(win, centre, float(t[-1]), WEAVE, var, handoff)
    assert abs(s.g_z - G_TRUE[2]) < 3.0 * s.stderr


def test_a_lone_holder_flying_its_circle_wide_within_the_mission_tolerance_sees_g_z():
    """Given a lone holder (no slots: R = 0) whose plane flies its r_d circle 3 m wide, inside
    converge_tol (5 m; ArduPlane SITL flew r_d = 100 m at 102.7 m), weaving, when the lock-in
    runs at its leader on the r_d circle, then g_z is observed and within three of its
    standard errors of the true slope: its samples across the circle lie 2 r_d + 3 m from the
    leader, past 2 r_d. Flown wider than the tolerance (its group not formed), it waits."""
    lone = VerticalWeave.derive(V, R_D, 80.0, 0.5, SIGMA, 25.0, 5.0, 4.0, 0.0)
    t = np.arange(0.0, lone.window_s, 1.0 / 25.0)
    th = V / R_D * t
    leader = np.array([R_D * math.cos(th[-1]), R_D * math.sin(th[-1]), -100.0])
    var = np.full(t.size, NOISE**2)
    rng = np.random.default_rng(3)
    for wide_m, seen in ((3.0, True), (8.0, False)):
        r = R_D + wide_m
        pos = np.stack([r * np.cos(th), r * np.sin(th), -100.0 - 2.0 * np.sin(lone.omega_rps * t)], axis=1)
        value = quadratic(pos, np.array([0.0, 0.0, -100.0])) + rng.normal(0.0, NOISE, t.size)
        s = lockin(window_of(t, pos, value), leader, float(t[-1]), lone, var)
        assert math.isfinite(s.stderr) == seen, (wide_m, s)
        if seen:
            assert abs(s.g_z - G_TRUE[2]) < 3.0 * s.stderr, s


def test_a_holder_below_its_measured_maximum_climbs_to_it_before_its_lockin_has_a_window():
    """Given a holder that leaves a stacked formation from its slot 28 m below the maximum, the
    found centre's altitude measured to 3 m by its group (mission.FoundPatch.altitude_se_m),
    and its own gradient horizontal only (g_z unobserved, the lock-in's window not yet
    filled), when it circles on that gradient, then it climbs to the maximum's altitude within
    one lap (to one standard error of the found altitude); without the found altitude, as
    before, it keeps its slot's altitude (the cause: 15.7 m below on average on the sweep's
    world 0 of seed 1)."""
    cfg = GuidanceConfig(holding_radius_m=R_D, L1_m=80.0, L2_m=80.0, T_chi_s=0.5,
                         T_gamma_s=0.5, speed_mps=V)
    field = GaussianField.empty().with_patches(np.array([[0.0, 0.0, -100.0]]),
                                               np.array([100.0]), np.array([SIGMA]))
    unobserved = lockin(window_of(np.zeros(0), np.zeros((0, 3)), np.zeros(0)), np.zeros(3),
                        0.0, WEAVE, np.zeros(0))
    se_found = 3.0

    def fly(found_se_m: float) -> float:
        leader = guidance.initial_leader(np.array([0.0, -R_D, -72.0]), 0.0, 0.0, V, 0.0)
        dt = 0.04
        for _ in range(int(2.0 * math.pi * R_D / V / dt)):
            p, g = field.density_and_gradient(leader.pos_w_m)
            g = np.asarray(g).reshape(3)
            est = GradientEstimate(np.array([g[0], g[1], 0.0]), np.array([1e-3, 1e-3, math.inf]),
                                   100, False, float(p))
            est = with_vertical(est, unobserved, float(leader.pos_w_m[2]), SIGMA, -100.0, found_se_m)
            leader = guidance.track_gradient(leader, est.grad_w, cfg, dt)
        return float(leader.pos_w_m[2])

    assert abs(fly(se_found) + 100.0) < se_found
    assert fly(math.inf) == pytest.approx(-72.0, abs=0.5)
