"""The density gradient at the leader from measurements: the sample window, the local quadratic
fit, what it cannot see, and the lone UAV's observer (Section 3.1, Remark 5)."""

import math

import numpy as np
import pytest

from companion.control.estimation import (
    estimate_gradient,
    estimate_gradient_adaptive,
    estimate_gradient_patch,
    oracle_gradient,
)
from companion.control.fit_settings import DEFAULT_FORMATION_WINDOW_S, PAPER_FIT, FitLevel, FitSettings
from cloudtrack.scenario import GuidanceConfig
from companion.control.field import GaussianField
from companion.control.formation import desired_states
from companion.control.frames import WindFrame
from companion.control.guidance import patch_estimate, track_gradient
from companion.control.leader import LeaderState
from companion.control.sample_window import add_samples, empty_window

CENTRE = np.array([0.0, -200.0, -100.0])
FIELD = GaussianField(CENTRE[None], np.array([100.0]), np.array([120.0]))  # paper.toml's first patch
NOISE = 0.5  # paper.toml: 1 % of the peak density
V, R_D = 16.0, 80.0
PAPER = GuidanceConfig(holding_radius_m=R_D, L1_m=80, L2_m=80, T_chi_s=0.5, T_gamma_s=0.5, speed_mps=V)
TRIANGLE = np.array([[0.0, 0.0, 0.0], [-20.0, -20.0, 0.0], [-20.0, 20.0, 0.0]])
PLUS = np.vstack([TRIANGLE, [[-20.0, 0.0, -12.0], [-20.0, 0.0, 12.0]]])
TILTED = TRIANGLE + [[0.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, -2.0]]  # slots at +-2 m
FOUR_TWO_LEVELS = np.vstack([TRIANGLE, [[-20.0, 0.0, -15.0]]])  # one UAV above: two altitudes
SETTINGS = PAPER_FIT  # paper.toml's world: FitSettings.derive(120, 80, 16, TRIANGLE, 4)
LONE = SETTINGS.lone
WIND = WindFrame(np.eye(3), np.array([1.0, 0.5, 0.0]))
DT = 0.02
STRAIGHT_END_S = 6.0


def _on_circle(t_s: float, radius_m: float = R_D, centre=CENTRE, theta0: float = 0.3) -> LeaderState:
    """A leader circling `centre` anticlockwise (chi_dot > 0), as Eq. (13) flies it."""
    omega = V / radius_m
    th = theta0 + omega * t_s
    pos = np.asarray(centre) + [radius_m * math.cos(th), radius_m * math.sin(th), 0.0]
    return LeaderState(t_s, pos, th + math.pi / 2, 0.0, omega, 0.0, speed_mps=V)


def _straight(t_s: float, start_w=CENTRE + [-230.0, -60.0, 30.0], chi: float = 0.2) -> LeaderState:
    """A leader flying past the maximum 30 m below it; 150 m from it at STRAIGHT_END_S."""
    pos = np.asarray(start_w) + V * t_s * np.array([math.cos(chi), math.sin(chi), 0.0])
    return LeaderState(t_s, pos, chi, 0.0, 0.0, 0.0, speed_mps=V)


def _sampled(leader_at, offsets, t_end_s, window_s=DEFAULT_FORMATION_WINDOW_S, noise=0.0, rng=None):
    """The window the formation fills up to t_end_s, each UAV exactly at its Eq. (8) position
    (NED, drifting with the wind) and its sample taken back into the wind frame."""
    window = empty_window(window_s, 5000)
    for t in np.arange(t_end_s - window_s, t_end_s + DT / 2, DT):
        pos_w = WIND.pos_from_ned(desired_states(leader_at(t), offsets, WIND).pos_ned_m, t)
        values = FIELD.density(pos_w)
        if noise:
            values = values + noise * rng.standard_normal(values.shape)
        window = add_samples(window, t, pos_w, values)
    return window, leader_at(t_end_s)


def _bearing_err_deg(g, g_true) -> float:
    d = math.atan2(g[1], g[0]) - math.atan2(g_true[1], g_true[0])
    return abs(math.degrees((d + math.pi) % (2 * math.pi) - math.pi))


# --------------------------------------------------------------------------- the window


def test_window_keeps_the_newest_samples_within_age_and_capacity():
    w = empty_window(max_age_s=1.0, capacity=5)
    for k in range(4):
        w = add_samples(w, 0.5 * k, np.full((2, 3), float(k)), [k, k], uav_ids=[7, 8])
    # t = 1.5: the samples of t = 0 are older than 1 s; capacity 5 drops one of t = 0.5 too
    assert w.n_samples == 5
    np.testing.assert_array_equal(w.t_s, [0.5, 1.0, 1.0, 1.5, 1.5])
    np.testing.assert_array_equal(w.uav_id, [8, 7, 8, 7, 8])
    np.testing.assert_array_equal(w.value, [1, 2, 2, 3, 3])


def test_window_refuses_samples_older_than_its_newest():
    w = add_samples(empty_window(1.0, 10), 2.0, np.zeros((1, 3)), [1.0])
    with pytest.raises(ValueError, match="older than the newest"):
        add_samples(w, 1.9, np.zeros((1, 3)), [1.0])


def test_estimate_fits_only_samples_young_enough_at_the_query_time():
    window, leader = _sampled(_on_circle, TRIANGLE, 40.0, window_s=8.0)  # kept for other uses
    per_second = round(1.0 / DT) * len(TRIANGLE)
    est = estimate_gradient(window, leader.pos_w_m, 40.0)  # fits DEFAULT_FORMATION_WINDOW_S
    assert est.n_samples == pytest.approx(DEFAULT_FORMATION_WINDOW_S * per_second, abs=len(TRIANGLE))
    assert estimate_gradient(window, leader.pos_w_m, 40.0, max_age_s=4.0).n_samples == pytest.approx(
        4.0 * per_second, abs=len(TRIANGLE))
    stale = estimate_gradient(window, leader.pos_w_m, 40.0 + 9.0)
    assert stale.n_samples == 0 and not stale.significant(1.0)


# --------------------------------------------------------------------------- accuracy


@pytest.mark.parametrize("path", [_on_circle, _straight], ids=["holding-circle", "straight-150m"])
@pytest.mark.parametrize("offsets", [TRIANGLE, PLUS], ids=["triangle", "plus"])
def test_quadratic_fit_gives_the_gradient_at_the_leader(path, offsets):
    on_circle = path is _on_circle
    window, leader = _sampled(path, offsets, 40.0 if on_circle else STRAIGHT_END_S)
    est = estimate_gradient(window, leader.pos_w_m, leader.t_s)
    g = FIELD.gradient(leader.pos_w_m)
    assert _bearing_err_deg(est.grad_w, g) < (0.5 if on_circle else 1.0)
    assert np.linalg.norm(est.grad_w[:2]) == pytest.approx(np.linalg.norm(g[:2]), rel=0.05)
    assert est.density == pytest.approx(FIELD.density(leader.pos_w_m), rel=0.01)
    assert est.vertical_observable == (offsets is PLUS)
    assert est.significant(10.0)
    if offsets is PLUS and on_circle:  # at the maximum's altitude g_z = 0, and so is the estimate
        assert abs(est.grad_w[2]) < 0.01 * np.linalg.norm(g)
    if offsets is PLUS and not on_circle:  # 30 m below it the dropped H_xz costs accuracy, not sign
        assert est.grad_w[2] == pytest.approx(g[2], rel=0.5)


def test_plane_fit_at_the_centroid_is_biased_the_quadratic_at_the_leader_is_not():
    leader = _on_circle(40.0)
    pos_w = WIND.pos_from_ned(desired_states(leader, TRIANGLE, WIND).pos_ned_m, leader.t_s)
    # A plane through the triangle's three simultaneous samples: P = c + g . (x - x0).
    A = np.hstack([np.ones((3, 1)), pos_w[:, :2] - pos_w[0, :2]])
    plane_g = np.linalg.solve(A, FIELD.density(pos_w))[1:]
    centroid = pos_w.mean(axis=0)
    assert np.linalg.norm(centroid - leader.pos_w_m) == pytest.approx(40 / 3, rel=1e-6)
    assert _bearing_err_deg(plane_g, FIELD.gradient(centroid)) < 2.0  # it is the centroid's
    assert _bearing_err_deg(plane_g, FIELD.gradient(leader.pos_w_m)) > 5.0  # not the leader's

    window, _ = _sampled(_on_circle, TRIANGLE, 40.0)
    est = estimate_gradient(window, leader.pos_w_m, leader.t_s)
    assert _bearing_err_deg(est.grad_w, FIELD.gradient(leader.pos_w_m)) < 0.5


def test_plane_fit_at_the_centroid_circles_far_outside_r_d():
    """DESIGN.md: the centroid's gradient flew the paper's leader at 108 m instead of 80 m
    (94 m here, with the followers exactly at their formation positions)."""
    leader = _on_circle(0.0, radius_m=150.0)
    radii = []
    for _ in range(int(150 / 0.05)):
        pos_w = WIND.pos_from_ned(desired_states(leader, TRIANGLE, WIND).pos_ned_m, leader.t_s)
        A = np.hstack([np.ones((3, 1)), pos_w[:, :2] - pos_w[0, :2]])
        g = np.append(np.linalg.solve(A, FIELD.density(pos_w))[1:], 0.0)
        leader = track_gradient(leader, g, PAPER, 0.05)
        radii.append(np.linalg.norm(leader.pos_w_m[:2] - CENTRE[:2]))
    assert np.mean(radii[-int(40 / 0.05):]) > 1.15 * R_D


def test_stderr_is_calibrated_over_noise_seeds():
    rng = np.random.default_rng(7)
    zscores, bearing = [], []
    for _ in range(60):
        window, leader = _sampled(_on_circle, TRIANGLE, 40.0, noise=NOISE, rng=rng)
        est = estimate_gradient(window, leader.pos_w_m, leader.t_s)
        g = FIELD.gradient(leader.pos_w_m)
        zscores.append((est.grad_w[:2] - g[:2]) / est.stderr_w[:2])
        bearing.append(_bearing_err_deg(est.grad_w, g))
    z = np.concatenate(zscores)
    assert 0.7 < np.std(z) < 1.4
    assert np.mean(np.abs(z) < 3.0) > 0.95
    assert np.median(bearing) < 3.0


def test_estimated_patch_at_the_hand_off_matches_the_true_one():
    rng = np.random.default_rng(3)
    window, leader = _sampled(_on_circle, TRIANGLE, 40.0, noise=NOISE, rng=rng)
    est = estimate_gradient(window, leader.pos_w_m, leader.t_s)
    amplitude, sigma = patch_estimate(est.density, est.grad_w, R_D)
    assert amplitude == pytest.approx(100.0, rel=0.1)
    assert sigma == pytest.approx(120.0, rel=0.05)


def test_paper_fit_is_derived_from_the_paper_world():
    assert PAPER_FIT == FitSettings.derive(120.0, R_D, V, TRIANGLE, 4.0)
    assert PAPER_FIT.levels[0] == FitLevel(40.0 / (2 * V), 40.0)  # h0 = sigma / 3, T0 = h0 / 2V
    assert PAPER_FIT.target_snr == 4.0  # paper.toml's significance


def test_lone_window_bends_the_path_by_twice_the_spread_floor():
    """Remark 5's window, derived (issue 10, defect 3): the arc of the lone window spreads its
    samples across its chord by twice the fit's floor, whatever the circle."""
    for r_d in (80.0, 120.0, 200.0, 300.0):
        fit = FitSettings.derive(120.0, r_d, V, TRIANGLE[:1], 4.0)
        arc = fit.lone.window_s * V
        # points evenly along the arc: their spread normal to its chord
        th = np.linspace(-arc / (2 * r_d), arc / (2 * r_d), 2001)
        assert np.std(r_d * np.cos(th)) == pytest.approx(2 * fit.min_extent_m, rel=1e-3)


def test_oracle_is_the_analytic_gradient_with_zero_stderr():
    q = CENTRE + [30.0, -70.0, 10.0]
    est = oracle_gradient(FIELD, q)
    np.testing.assert_array_equal(est.grad_w, FIELD.gradient(q))
    assert est.n_samples == 0 and np.all(est.stderr_w == 0.0) and est.significant(1e6)


# --------------------------------------------------------------------------- what it cannot see


def test_flat_formation_drops_the_vertical_instead_of_inventing_it():
    window, leader = _sampled(_straight, TRIANGLE, STRAIGHT_END_S, noise=NOISE, rng=np.random.default_rng(0))
    est = estimate_gradient(window, leader.pos_w_m, leader.t_s)
    assert FIELD.gradient(leader.pos_w_m)[2] < -0.01  # the maximum is above: a real g_z ...
    assert not est.vertical_observable and est.grad_w[2] == 0.0  # ... that a flat set cannot see
    assert np.isinf(est.stderr_w[2]) and np.all(np.isfinite(est.stderr_w[:2]))
    assert np.all(np.isfinite(est.grad_w))
    assert est.significant(4.0)  # on the horizontal components it observes


def test_tilted_formation_gives_the_horizontal_gradient_not_the_one_inside_its_plane():
    """Defect 1 of issue 10: three UAVs are always coplanar; slots at +-2 m tilt their plane by
    5.7 deg, and the gradient inside that plane has a vertical component the cloud does not
    (the leader on its circle at the maximum's altitude: true g_z = 0)."""
    window, leader = _sampled(_on_circle, TILTED, 40.0)
    est = estimate_gradient(window, leader.pos_w_m, leader.t_s)
    g = FIELD.gradient(leader.pos_w_m)
    assert not est.vertical_observable and est.grad_w[2] == 0.0
    assert _bearing_err_deg(est.grad_w, g) < 0.5
    assert np.linalg.norm(est.grad_w[:2]) == pytest.approx(np.linalg.norm(g[:2]), rel=0.05)
    assert est.significant(10.0)


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0, 40.0, 50.0, 60.0])
def test_a_triangle_tilted_about_its_track_circles_a_maximum_above_it_as_a_flat_one(tilt_deg):
    """Issue 10 (robustness seed 3, world 10): the sweep's stacked triangle, slots (-20, -20, h)
    and (-20, 20, -h), sweeps a plane that contains its track, tilted by atan(h / 20 m). It
    observes what the flat triangle observes, the slopes along the track and across it in
    its plane, so circling 21 m below the maximum (g_z unobserved, the leader level) it must
    circle r_d and point at the maximum as well as the flat one. On a circle its slots fly
    circles of radii r_d - y, and their samples leave the plane by a bend of their own, which
    the in-plane quadratic does not absorb: fitted across the plane, the 30 deg triangle's
    gradient turned by -2.4 deg (flat: -0.4), Eq. (13) flew the circle at
    L1 / 2 sin(phi + delta) = 86 m for 80, and its maximum estimates circled 7 m round the
    maximum with the lap, wider than the mission's converge_tol: that world's group never
    converged. Steeper than 45 deg (robustness seed 1's world 8: 49.8 deg) the g_z = 0 solve
    counted the direction across the track unknown, and the group was blind; its bias there,
    tan(tilt) 21 m / r_d, is 0.45 of the inward gradient at 60 deg, which leaves its direction
    (estimation.HORIZONTAL_MIN_GAIN). Noise-free samples (their variance the paper's 1 % noise),
    fitted as the group fits them (FitSettings.derive, estimate_gradient_adaptive), guidance
    closed (Eq. 13)."""
    from companion.control.fit_settings import tilted
    from companion.control.guidance import maximum_estimate

    h = 20.0 * math.tan(math.radians(tilt_deg))
    slots = TRIANGLE + [[0.0, 0.0, 0.0], [0.0, 0.0, h], [0.0, 0.0, -h]]
    settings = FitSettings.derive(120.0, R_D, V, slots, 4.0)
    centre = CENTRE + [0.0, 0.0, 21.0]  # the circle 21 m below the maximum (NED: down)
    window, leader = _sampled(lambda t: _on_circle(t, centre=centre), slots, settings.max_window_s,
                              window_s=settings.max_window_s)
    converge_tol_m, lap_ticks = 5.0, int(2 * math.pi * R_D / V / DT)  # paper.toml's tolerance
    radii, p_m = [], []
    for _ in range(2 * lap_ticks):
        leader = track_gradient(leader, est.grad_w, PAPER, DT) if radii else leader
        pos_w = WIND.pos_from_ned(desired_states(leader, slots, WIND).pos_ned_m, leader.t_s)
        window = add_samples(window, leader.t_s, pos_w, FIELD.density(pos_w))
        est = estimate_gradient_adaptive(window, leader.pos_w_m, leader.t_s, settings,
                                         np.full(window.n_samples, NOISE**2),
                                         tilted=tilted(slots, settings.min_extent_m))
        assert est.significant(4.0) and not est.vertical_observable
        radii.append(np.linalg.norm(leader.pos_w_m[:2] - CENTRE[:2]))
        p_m.append(maximum_estimate(leader.pos_w_m, est.grad_w, R_D))
    last_lap = np.array(p_m[-lap_ticks:])[:, :2]
    assert np.all(np.abs(np.array(radii[-lap_ticks:]) - R_D) < 0.05 * R_D), max(radii[-lap_ticks:])
    spread = np.linalg.norm(last_lap - last_lap.mean(axis=0), axis=1)
    assert np.all(spread < converge_tol_m), spread.max()


def test_two_altitudes_leave_g_z_unobserved_and_the_horizontal_gradient_usable():
    """Defect 1 of issue 10: with one UAV above a flat triangle (two altitudes) g_z cannot be
    told from H_zz; the horizontal gradient still can, and it is what the leader follows."""
    window, leader = _sampled(_straight, FOUR_TWO_LEVELS, STRAIGHT_END_S, noise=NOISE,
                              rng=np.random.default_rng(2))
    est = estimate_gradient(window, leader.pos_w_m, leader.t_s)
    g = FIELD.gradient(leader.pos_w_m)
    assert not est.vertical_observable and est.grad_w[2] == 0.0 and np.isinf(est.stderr_w[2])
    assert _bearing_err_deg(est.grad_w, g) < 5.0
    assert est.significant(4.0)


def test_one_uav_flying_straight_cannot_see_across_its_track():
    window, leader = _sampled(_straight, TRIANGLE[:1], STRAIGHT_END_S, window_s=LONE.window_s)
    est = estimate_gradient(window, leader.pos_w_m, leader.t_s, **_lone_kw())
    patch = estimate_gradient_patch(window, leader.pos_w_m, leader.t_s, 120.0, **_lone_kw())
    for e in (est, patch):
        assert np.all(np.isinf(e.stderr_w[:2])) and e.snr == 0.0 and not e.significant(0.1)
        assert np.all(np.isfinite(e.grad_w))


def test_empty_window_gives_no_direction_and_no_nan():
    est = estimate_gradient(empty_window(1.0, 10), np.zeros(3), 0.0)
    assert est.n_samples == 0 and not est.significant(0.0) and np.all(np.isfinite(est.grad_w))


# --------------------------------------------------------------------------- the lone UAV


def test_one_uav_on_a_level_circle_needs_the_patch_width_to_see_the_gradient():
    window, leader = _sampled(_on_circle, TRIANGLE[:1], 40.0, window_s=LONE.window_s)
    g = FIELD.gradient(leader.pos_w_m)
    free = estimate_gradient(window, leader.pos_w_m, leader.t_s, **_lone_kw())
    assert not free.significant(1.0)  # constant density along a level set: no slope to see
    patch = estimate_gradient_patch(window, leader.pos_w_m, leader.t_s, 120.0, **_lone_kw())
    assert _bearing_err_deg(patch.grad_w, g) < 0.1
    assert np.linalg.norm(patch.grad_w) == pytest.approx(np.linalg.norm(g), rel=0.01)
    wrong_width = estimate_gradient_patch(window, leader.pos_w_m, leader.t_s, 150.0, **_lone_kw())
    assert _bearing_err_deg(wrong_width.grad_w, g) < 0.1  # a wrong width scales, never turns it


@pytest.mark.parametrize("r_d", [80.0, 120.0, 200.0, 300.0])
def test_one_uav_holds_its_circle_with_its_own_samples(r_d):
    """Started on a circle 10 m off the maximum, it moves onto the right one and keeps it. The
    observer's window and spread floor come from r_d and V (FitSettings); issue 10's defect 3:
    a window reasoned from an 80 m circle left the observer blind from r_d = 120 m on."""
    rng = np.random.default_rng(5)
    dt = 0.04
    sigma = max(120.0, 1.5 * r_d)  # a patch that still stands out of the noise at r_d
    field = GaussianField(CENTRE[None], np.array([100.0]), np.array([sigma]))
    params = GuidanceConfig(holding_radius_m=r_d, L1_m=80, L2_m=80, T_chi_s=0.5, T_gamma_s=0.5,
                            speed_mps=V)
    lone = FitSettings.derive(sigma, r_d, V, TRIANGLE[:1], 4.0)
    kw = _lone_kw(lone)

    def circle_at(t):
        return _on_circle(t, radius_m=r_d, centre=CENTRE + [10.0, 0.0, 0.0])

    window = empty_window(lone.lone.window_s, 5000)
    for t in np.arange(0.0, lone.lone.window_s, dt):
        p = circle_at(t).pos_w_m[None]
        window = add_samples(window, t, p, field.density(p) + NOISE * rng.standard_normal(1))
    leader, radii = circle_at(lone.lone.window_s), []
    for _ in range(int((3 * 2 * math.pi * r_d / V) / dt)):
        p = leader.pos_w_m[None]
        window = add_samples(window, leader.t_s, p, field.density(p) + NOISE * rng.standard_normal(1))
        est = estimate_gradient_patch(window, leader.pos_w_m, leader.t_s, sigma, **kw)
        assert est.significant(4.0)
        leader = track_gradient(leader, est.grad_w, params, dt)
        radii.append(np.linalg.norm(leader.pos_w_m[:2] - CENTRE[:2]))
    last = np.array(radii[-int(2 * math.pi * r_d / V / dt):])  # the last orbit
    assert np.all(np.abs(last - r_d) < 0.05 * r_d)


def _lone_kw(settings: FitSettings = SETTINGS) -> dict:
    return dict(max_age_s=settings.lone.window_s, bandwidth_m=settings.lone.bandwidth_m,
                min_extent_m=settings.min_extent_m)



COLUMN = np.array([[0.0, 0.0, 0.0]] + [[-20.0 - ((k + 1) // 2 - 1) * 28.284, (-1.0 if k % 2 else 1.0) * 20.0, 0.0]
                                       for k in range(1, 8)])
"""The sweep's eight-UAV flat formation: the triangle, then rows 28.3 m apart, 105 m long."""


@pytest.mark.parametrize("sigma, r_d", [(90.0, 180.0), (120.0, 80.0), (150.0, 150.0)])
def test_far_slots_of_a_long_column_stay_out_of_the_fit(sigma, r_d):
    """A long formation's far rows sample where the local quadratic no longer holds: fitted
    with them the gradient on the circle bends by 3-8 deg (a formation circled 17 % wide of
    r_d). The fit takes the slots within h0 (and the three nearest): as good as the triangle."""
    field = GaussianField(CENTRE[None], np.array([100.0]), np.array([sigma]))
    fit = FitSettings.derive(sigma, r_d, V, COLUMN, 4.0)
    assert fit.levels == FitSettings.derive(sigma, r_d, V, TRIANGLE, 4.0).levels
    fitted = fit.fitted_slots(COLUMN)
    assert fitted[:3].all() and fitted.sum() == 3
    window = empty_window(fit.max_window_s, 20000)
    for t in np.arange(60.0 - fit.max_window_s, 60.0 + DT / 2, DT):
        pos_w = WIND.pos_from_ned(desired_states(_on_circle(t, r_d), COLUMN[fitted], WIND).pos_ned_m, t)
        window = add_samples(window, t, pos_w, field.density(pos_w))
    leader = _on_circle(60.0, r_d)
    est = estimate_gradient_adaptive(window, leader.pos_w_m, leader.t_s, fit)
    assert _bearing_err_deg(est.grad_w, field.gradient(leader.pos_w_m)) < 0.5


# --------------------------------------------------------------------------- a pair


def _pair_on_wide_circle(noise, rng):
    """wide-fast.toml's last pair: slots (0, 0) and (-20, -20) circling a patch of sigma 250 m
    on r_d = 190 m at 24.5 m/s; the window of the observer it flies (FitSettings of the
    scenario's narrowest patch, 220 m), its samples read by `noise` (cloudtrack.sensor)."""
    return _pair_circling(190.0, 250.0, noise, rng, r_d=190.0, speed=24.5, narrowest_m=220.0)


def test_a_pair_sees_a_patch_wider_than_its_prior_without_turning_the_gradient():
    """The patch observer's width is a prior (the patches found so far): a pair circling a
    wider one with the prior's width fits a gradient turned by ~2.5 deg, and its maximum
    estimates p_m circle the truth by r_d x that (wide-fast.toml: never converged). Its two
    tracks tell the width: fitted, the gradient is the truth's (no noise) and within the
    counting noise's scatter with 4.5 % of the peak."""
    from cloudtrack.sensor import SensorNoise
    from companion.control.estimation import estimate_gradient_patch_adaptive

    exact = SensorNoise("gaussian", 0.0)
    window, q, t, settings, levels, g = _pair_on_wide_circle(exact, np.random.default_rng(0))
    lv = levels[0]
    prior_only = estimate_gradient_patch(window, q, t, 218.0, max_age_s=lv.window_s,
                                         bandwidth_m=lv.bandwidth_m, min_extent_m=settings.min_extent_m)
    assert _bearing_err_deg(prior_only.grad_w, g) > 2.0
    fitted = estimate_gradient_patch_adaptive(window, q, t, 218.0, settings, levels)
    assert _bearing_err_deg(fitted.grad_w, g) < 0.1
    assert np.linalg.norm(fitted.grad_w) == pytest.approx(np.linalg.norm(g), rel=0.01)

    counter = SensorNoise("counts", 0.0, 1.0 / (0.045**2 * 50.0))  # 4.5 % of the peak 50
    rng = np.random.default_rng(3)
    for _ in range(5):
        window, q, t, settings, levels, g = _pair_on_wide_circle(counter, rng)
        est = estimate_gradient_patch_adaptive(window, q, t, 218.0, settings, levels,
                                               counter.variance(window.value))
        assert est.significant(4.0)
        # the bearing scatters by ~1 / snr rad; 3 of those, and well inside the 2.5 deg above
        assert _bearing_err_deg(est.grad_w, g) < min(2.0, math.degrees(3.0 / est.snr))


def test_one_uav_on_its_circle_keeps_the_prior_width_it_cannot_fit():
    """One track along a level set: |d|^2 is linear in d there, the width has no information
    and the observer keeps the prior's (the lone holder of paper-measured.toml)."""
    from companion.control.estimation import estimate_gradient_patch_adaptive

    window, leader = _sampled(_on_circle, TRIANGLE[:1], 40.0, window_s=LONE.window_s)
    prior = estimate_gradient_patch(window, leader.pos_w_m, leader.t_s, 150.0, **_lone_kw())
    either = estimate_gradient_patch_adaptive(window, leader.pos_w_m, leader.t_s, 150.0,
                                              SETTINGS, (LONE,))
    np.testing.assert_allclose(either.grad_w, prior.grad_w, rtol=1e-9)


def _pair_circling(radius_m, sigma_m, noise, rng, r_d=119.8, speed=20.05, narrowest_m=91.44):
    """A pair, slots (0, 0) and (-20, -20), circling a patch of width sigma_m at radius_m, its
    observer's windows those of FitSettings for the narrowest patch and r_d; by default
    robustness seed 3's world 6 after its fourth hand-off (r_d 119.8 m, V 20 m/s, the
    narrowest patch 91 m, 1 % noise), whose fifth patch is 236 m wide; its observer's windows."""
    field = GaussianField(np.zeros((1, 3)), np.array([100.0]), np.array([sigma_m]))
    slots = np.array([[0.0, 0.0, 0.0], [-20.0, -20.0, 0.0]])
    settings = FitSettings.derive(narrowest_m, r_d, speed, np.vstack([slots, [[-20, 20, 0], [-40, 0, 0]]]), 4.0)
    levels = settings.patch_levels(slots)
    t_end = settings.max_window_s
    window = empty_window(t_end, 10_000)
    for t in np.arange(0.0, t_end + 1e-9, 0.04):
        th = speed * (t - t_end) / radius_m  # anticlockwise, the centre on the left: slot y is outwards
        out = np.array([math.cos(th), math.sin(th), 0.0])
        along = np.array([-math.sin(th), math.cos(th), 0.0])
        pos = radius_m * out + slots[:, :1] * along + slots[:, 1:2] * out
        window = add_samples(window, t, pos, noise.read(field.density(pos), rng))
    query = radius_m * np.array([1.0, 0.0, 0.0])
    return window, query, t_end, settings, levels, field.gradient(query)


@pytest.mark.parametrize("radius_m", [60.0, 119.8])
def test_a_pair_takes_the_width_its_longest_window_fits_where_a_short_one_cannot(radius_m):
    """A pair's short windows cannot fit the patch's width (too little arc), its longest can.
    The width is the patch's, the same in every window: with the prior's (the mean of the
    patches found so far, 116 m, for a 236 m patch) the wrong curvature times the slot's
    |d|^2 = 800 m^2 offsets its log-density by ~0.05, the radial slope's whole size at r_d / 2,
    and the short window that stood clear first turned the gradient by ~20 deg (seed 3's
    worlds 4 and 6: the pair circled the wide patch at half r_d for 500 s without converging).
    Taking the width the longest window fits, the bearing scatters by ~1 / snr rad."""
    from cloudtrack.sensor import SensorNoise
    from companion.control.estimation import estimate_gradient_patch_adaptive

    noise = SensorNoise("gaussian", 0.54)
    rng = np.random.default_rng(1)
    for _ in range(5):
        window, q, t, settings, levels, g = _pair_circling(radius_m, 235.7, noise, rng)
        var = noise.variance(window.value)
        est = estimate_gradient_patch_adaptive(window, q, t, 116.0, settings, levels, var)
        assert est.significant(4.0)
        assert _bearing_err_deg(est.grad_w, g) < math.degrees(3.0 / est.snr)
