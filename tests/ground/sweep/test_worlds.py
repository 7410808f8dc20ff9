"""Drawing worlds from a sweep spec: deterministic for a seed, every world a scenario file the
reader loads, inside the spec's ranges; refused draws redrawn and counted."""

import math
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import load_scenario
from cloudtrack.sensor import SensorNoise
from ground.sweep.formations import FORMATIONS
from ground.sweep.spec import SweepSpecError, load_spec, parse_spec
from ground.sweep.worlds import WorldDrawer

SWEEPS = Path(__file__).resolve().parents[3] / "scripts" / "sweeps"
ROBUSTNESS = SWEEPS / "robustness.toml"
N_WORLDS = 40


@pytest.fixture(scope="module")
def drawer():
    return WorldDrawer(load_spec(ROBUSTNESS))


@pytest.fixture(scope="module")
def worlds(drawer, tmp_path_factory):
    out = tmp_path_factory.mktemp("worlds")
    drawn = []
    for i in range(N_WORLDS):
        w = drawer.draw(i)
        path = out / f"world-{i}.toml"
        path.write_text(w.toml_text)
        drawn.append((w, load_scenario(path)))
    return drawn


def test_the_same_seed_draws_the_same_worlds_and_another_seed_others(drawer):
    again = WorldDrawer(load_spec(ROBUSTNESS))
    assert [drawer.draw(i).toml_text for i in range(5)] == [again.draw(i).toml_text for i in range(5)]
    assert drawer.draw(3).toml_text != drawer.draw(3, seed=2).toml_text


def test_a_world_does_not_depend_on_the_others(drawer):
    assert drawer.draw(17).toml_text == WorldDrawer(load_spec(ROBUSTNESS)).draw(17).toml_text


def test_every_world_loads_and_keeps_to_the_robustness_ranges(worlds):
    for w, sc in worlds:
        p = w.params
        assert 3 <= sc.n_uav <= 10 and sc.n_uav == p.n_uav
        assert 1 <= len(sc.field.maxima) <= min(5, sc.n_uav)
        assert all(80.0 <= m.sigma_m <= 250.0 for m in sc.field.maxima)
        assert 60.0 <= sc.guidance.holding_radius_m <= 200.0
        V = sc.guidance.speed_mps
        assert 14.0 <= V <= 25.0
        assert sc.vehicle.v_min_mps < V < sc.vehicle.v_max_mps
        assert np.linalg.norm(sc.wind.velocity_ned_mps) <= 0.25 * V + 1e-3
        peak = max(m.amplitude for m in sc.field.maxima) / 2.0
        assert SensorNoise.from_config(sc.sensor).peak_std(peak) <= 0.05 * peak + 1e-3
        start_alt = -sc.uavs[0].start_position_ned_m[2]
        assert all(-u.start_position_ned_m[2] == start_alt for u in sc.uavs)
        assert all(abs(-m.position_ned_m[2] - start_alt) <= 60.0 + 1e-3 for m in sc.field.maxima)
        starts = [u.start_position_ned_m for u in sc.uavs]
        assert all(np.linalg.norm(a - b) <= 300.0 for a, b in combinations(starts, 2))
        # derived: the leader out-turns nobody (2 V / L1 <= omega_max), phi defined (L1 <= 2 r_d)
        assert 2.0 * V / sc.guidance.L1_m <= sc.vehicle.omega_max_rps + 1e-9
        assert sc.guidance.L1_m <= 2.0 * sc.guidance.holding_radius_m
        # full throttle balances drag at v_max
        assert sc.vehicle.thrust_accel_mps2 / sc.vehicle.drag_coeff_per_m == pytest.approx(
            sc.vehicle.v_max_mps ** 2, rel=1e-5)
        assert sc.guidance.gradient == "measured"  # the base, paper-measured.toml


def test_the_draws_cover_both_formations_and_the_extremes_of_n(worlds):
    assert {w.params.formation for w, _ in worlds} == {"flat", "stacked"}
    ns = {w.params.n_uav for w, _ in worlds}
    assert 3 in ns and 10 in ns


def test_both_sensor_models_read_the_highest_peak_with_the_drawn_relative_noise(worlds):
    """A counting world's sample volume makes its Poisson noise at the highest peak the drawn
    fraction of it (worlds.py: v = 1 / (f^2 P)), as a Gaussian world's noise_std does; 2000
    readings of the peak measure it."""
    assert {w.params.sensor_model for w, _ in worlds} == {"gaussian", "counts"}
    rng = np.random.default_rng(0)
    for w, sc in worlds:
        peak = max(m.amplitude for m in sc.field.maxima) / 2.0
        f = w.params.noise_fraction_of_peak
        noise = SensorNoise.from_config(sc.sensor)
        assert noise.model == w.params.sensor_model
        assert 0.0 <= f <= 0.05
        assert noise.peak_std(peak) == pytest.approx(f * peak, rel=1e-4, abs=1e-3)
        if noise.model == "counts":
            assert sc.sensor.noise_std == 0.0
            readings = noise.read(np.full(2000, peak), rng)
            # the sample standard deviation of 2000 draws is within 4 / sqrt(2 * 2000) of sigma
            assert np.std(readings) == pytest.approx(f * peak, rel=4.0 / math.sqrt(4000.0))
            assert np.mean(readings) == pytest.approx(peak, abs=4.0 * f * peak / math.sqrt(2000.0))


def test_maxima_are_distinct_patches_spaced_by_their_width(worlds):
    for _, sc in worlds:
        for a, b in combinations(sc.field.maxima, 2):
            d = np.linalg.norm(a.position_ned_m[:2] - b.position_ned_m[:2])
            assert d >= 2.5 * max(a.sigma_m, b.sigma_m) - 1e-2


def test_the_duration_is_the_missions_way_at_V_plus_forming_convergence_and_orbits_per_maximum(worlds):
    for w, sc in worlds:
        p = w.params
        orbit_s = 2.0 * math.pi * p.holding_radius_m / p.speed_mps
        # forming up: the starts' diameter plus the slots, closed at k_a r_a / xi (Eq. 40)
        extent = max(np.linalg.norm(o) for o in sc.formation.offsets_l_m)
        av = sc.avoidance
        forming = max(1.0 * orbit_s, (p.start_spread_m + extent) * av.xi / (av.k_a * av.r_a))
        expected = (p.path_m / p.speed_mps + forming
                    + p.n_maxima * (sc.mission.converge_time_s + 3.0 * orbit_s))
        assert sc.run.duration_s == pytest.approx(math.ceil(expected), abs=1.0)
        # never less than the straight tour x 1.5; just that with one maximum (no search)
        assert p.path_m >= 1.5 * p.tour_m - 2e-3  # each rounded to the mm
        if p.n_maxima == 1:
            assert p.path_m == pytest.approx(1.5 * p.tour_m, abs=2e-3)
        # the tour is at least the way to the nearest maximum from the starts' centre
        centre = np.mean([u.start_position_ned_m for u in sc.uavs], axis=0)
        nearest = min(np.linalg.norm(m.position_ned_m - centre) for m in sc.field.maxima)
        assert p.tour_m >= nearest - 150.0
    # the search after a hand-off is what sets most worlds of several maxima
    several = [w.params for w, _ in worlds if w.params.n_maxima > 1]
    assert sum(p.path_m > 1.5 * p.tour_m + 1.0 for p in several) > len(several) / 2


def test_a_world_the_scenario_check_refuses_is_drawn_again_and_counted(tmp_path):
    # L1 up to 3 r_d: the scenario check refuses L1 > 2 r_d, about half of the draws
    text = ROBUSTNESS.read_text().replace("L1_over_r_d = 1.0", "L1_over_r_d = { uniform = [1.0, 3.0] }")
    spec_path = tmp_path / "wide-l1.toml"
    spec_path.write_text(text.replace('"../scenarios/', f'"{ROBUSTNESS.parent.parent}/scenarios/'))
    drawer = WorldDrawer(load_spec(spec_path))
    drawn = [drawer.draw(i) for i in range(12)]
    assert sum(w.params.redraws for w in drawn) > 0
    for w in drawn:
        path = tmp_path / f"w{w.params.world}.toml"
        path.write_text(w.toml_text)
        sc = load_scenario(path)
        assert sc.guidance.L1_m <= 2.0 * sc.guidance.holding_radius_m


@pytest.mark.parametrize("n", [3, 4, 7, 10])
@pytest.mark.parametrize("name", sorted(FORMATIONS))
def test_formations_keep_slots_apart(name, n):
    s = 28.284
    offsets = FORMATIONS[name](n, s, 15.0)
    assert offsets.shape == (n, 3) and np.all(offsets[0] == 0.0)
    for a, b in combinations(offsets, 2):
        assert np.linalg.norm(a - b) >= s - 1e-9


@pytest.mark.parametrize("n", range(1, 11))
@pytest.mark.parametrize("name", sorted(FORMATIONS))
def test_every_slot_keeps_its_airspeed_on_the_sweeps_tightest_circle(name, n):
    """r_d = 60 m, [0.625, 1.5625] V (robustness.toml's corner): the scenario check passes."""
    for x, y, _ in FORMATIONS[name](n, 28.284, 15.0):
        assert 0.625 <= math.hypot(x, 60.0 - y) / 60.0 <= 1.5625


def test_flat_three_is_the_papers_triangle():
    np.testing.assert_allclose(FORMATIONS["flat"](3, 20.0 * math.sqrt(2.0), 0.0),
                               [[0, 0, 0], [-20, -20, 0], [-20, 20, 0]], atol=1e-9)


@pytest.mark.parametrize("n", [4, 6, 9])
def test_stacked_spans_altitude_and_is_not_coplanar(n):
    offsets = FORMATIONS["stacked"](n, 28.284, 15.0)
    assert offsets[:, 2].max() - offsets[:, 2].min() == pytest.approx(30.0)
    assert np.linalg.matrix_rank(offsets - offsets.mean(axis=0), tol=1e-6) == 3


@pytest.mark.parametrize("edit, key", [
    ({"uavs": {"n": {"normal": [3, 1]}}}, "uavs.n"),
    ({"uavs": {"n": {"int": [5, 3]}}}, "uavs.n.int"),
    ({"uavs": {"formation": "ring"}}, "uavs.formation"),
    ({"sensor": {"model": {"choice": ["gaussian", "lidar"]}}}, "sensor.model"),
    ({"wind": {"gust": 1.0}}, "wind.gust"),
    ({"sweep": {"base": "nowhere.toml"}}, "sweep.base"),
])
def test_a_spec_that_cannot_be_drawn_from_is_refused_with_the_key(edit, key):
    import tomllib

    data = tomllib.loads(ROBUSTNESS.read_text())
    for section, values in edit.items():
        data[section].update(values)
    with pytest.raises(SweepSpecError) as err:
        parse_spec(data, ROBUSTNESS)
    assert err.value.key == key
