"""The sensor noise model (cloudtrack.sensor), one for the SITL and the offline simulation: the
Gaussian instrument and the optical particle counter's Poisson counts, and the scenario keys
that choose them."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import ScenarioError, parse_scenario
from cloudtrack.sensor import DEFAULT_SAMPLE_VOLUME, SensorNoise
from sitl.sensor import DensitySensor

PAPER = Path(__file__).resolve().parent.parent / "scripts" / "scenarios" / "paper.toml"


def test_gaussian_readings_scatter_by_noise_std_whatever_the_density():
    noise, rng = SensorNoise("gaussian", 0.5), np.random.default_rng(1)
    for density in (0.0, 50.0):
        r = noise.read(np.full(20_000, density), rng)
        assert r.mean() == pytest.approx(density, abs=0.02) and r.std() == pytest.approx(0.5, rel=0.03)
    assert noise.variance(np.array([0.0, 50.0])) == pytest.approx([0.25, 0.25])


def test_counts_are_whole_particles_in_the_sample_volume_with_poisson_variance():
    # Given a counter of 20 volume units per reading, reading a density of 2.5 per unit
    noise, rng = SensorNoise("counts", 0.0, sample_volume=20.0), np.random.default_rng(2)
    r = noise.read(np.full(20_000, 2.5), rng)
    # Then each reading is a whole number of particles over the volume: mean 50 counts
    counts = r * 20.0
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert r.mean() == pytest.approx(2.5, rel=0.01)
    # and the variance is density / volume (Poisson), which the model reports
    assert r.var() == pytest.approx(2.5 / 20.0, rel=0.05)
    assert noise.variance(np.array(2.5)) == pytest.approx(2.5 / 20.0)
    # an empty reading still weighs as one count's variance (no infinite weight)
    assert noise.variance(np.array(0.0)) == pytest.approx(1.0 / 20.0**2)
    assert np.all(noise.read(np.zeros(100), rng) == 0.0)


def test_counts_add_the_instruments_gaussian_noise():
    noise = SensorNoise("counts", 0.3, sample_volume=10.0)
    r = noise.read(np.full(40_000, 5.0), np.random.default_rng(3))
    assert r.var() == pytest.approx(5.0 / 10.0 + 0.09, rel=0.05)
    assert noise.variance(np.array(5.0)) == pytest.approx(0.59)


def test_the_sitl_sensor_reads_through_the_scenarios_model():
    s = DensitySensor(1, 2, SensorNoise("counts", 0.0, sample_volume=4.0))
    readings = np.array([s.read(10.0, 0.0) for _ in range(5000)])
    np.testing.assert_allclose(readings * 4.0, np.round(readings * 4.0), atol=1e-9)
    assert readings.var() == pytest.approx(10.0 / 4.0, rel=0.08)


def test_scenario_chooses_the_model_and_its_sample_volume():
    d = tomllib.loads(PAPER.read_text())
    plain = parse_scenario(d, PAPER)
    assert (plain.sensor.model, plain.sensor.sample_volume) == ("gaussian", DEFAULT_SAMPLE_VOLUME)
    d["sensor"].update(model="counts", sample_volume=8.0)
    counted = parse_scenario(d, PAPER)
    assert SensorNoise.from_config(counted.sensor) == SensorNoise("counts", 0.5, 8.0)
    d["sensor"]["model"] = "photons"
    with pytest.raises(ScenarioError, match="sensor.model"):
        parse_scenario(d, PAPER)
    d["sensor"].update(model="counts", sample_volume=0.0)
    with pytest.raises(ScenarioError, match="sensor.sample_volume"):
        parse_scenario(d, PAPER)
