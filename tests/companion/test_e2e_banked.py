"""One companion daemon with the coordinated encoder flies the SITL's banked airframe (it turns
by bank, as a real plane) over UDP in lockstep onto the holding circle; the paper's kinematic
encoder cannot. Beside them, how the daemon picks the encoder and its velocity frame."""

import numpy as np
import pytest

from cloudtrack.mavio import px4
from cloudtrack.scenario import VehicleConfig, load_scenario
from companion.config import ConfigError, build_config
from companion.vehicle.flavour import encoder_for
from companion.vehicle.telemetry import VehicleSample
from tests.companion.processes import LISTENING, GroundStation, Ports, companion, sitl

SCENARIO = "tests/companion/scenarios/single-banked.toml"


def fly(tmp_path, encoder: str) -> np.ndarray:
    """Radius (m) about the drifting maximum flown from 45 s to 65 s of sim time."""
    sc = load_scenario(SCENARIO)
    ports = Ports(1)
    gcs = GroundStation(ports.gcs)
    daemon = companion(SCENARIO, ports, 1, tmp_path / "companion.log", "--encoder", encoder)
    daemon.wait_for_log(LISTENING)
    vehicle = sitl(SCENARIO, ports, tmp_path / "sitl.log", 70.0)
    try:
        gcs.wait_for(lambda: gcs.mode(1) == px4.MainMode.OFFBOARD, 15, "offboard")
        gcs.wait_for(lambda: gcs.t_s >= 65.0, 40, "65 s of sim time")
    finally:
        daemon.stop()
        vehicle.stop()
        gcs.close()
    t, n, e = np.array(gcs.positions[1]).T
    late = (t >= 45.0) & (t <= 65.0)
    centre = sc.field.maxima[0].position_ned_m[:2]
    drift = np.outer(t[late], sc.wind.velocity_ned_mps[:2])
    return np.linalg.norm(np.stack([n[late], e[late]], 1) - drift - centre, axis=1)


@pytest.mark.e2e
def test_the_coordinated_encoder_flies_the_banked_airframe_onto_the_holding_circle(tmp_path):
    r = fly(tmp_path, "coordinated")
    r_d = load_scenario(SCENARIO).guidance.holding_radius_m
    assert r.size > 100
    assert np.abs(r - r_d).max() < 0.05 * r_d, f"radius {r.min():.1f}..{r.max():.1f} m"


@pytest.mark.e2e
def test_the_paper_encoder_does_not_hold_the_circle_on_the_banked_airframe(tmp_path):
    r = fly(tmp_path, "paper")
    r_d = load_scenario(SCENARIO).guidance.holding_radius_m
    assert np.abs(r - r_d).max() > 0.25 * r_d, f"radius {r.min():.1f}..{r.max():.1f} m"


def test_the_encoder_defaults_to_coordinated_for_a_banked_airframe_and_paper_otherwise():
    assert build_config({"scenario": SCENARIO, "uav": 1}).encoder == "coordinated"
    assert build_config({"scenario": SCENARIO, "uav": 1, "encoder": "paper"}).encoder == "paper"
    assert build_config({"scenario": "tests/companion/scenarios/single.toml", "uav": 1}).encoder == "paper"
    with pytest.raises(ConfigError, match="--encoder"):
        build_config({"scenario": SCENARIO, "uav": 1, "encoder": "rudder"})


def test_the_coordinated_encoder_uses_the_velocity_not_the_attitude_as_the_velocity_frame():
    bank = np.radians(30.0)
    c, s = np.cos(bank), np.sin(bank)
    R_bn = np.array([[0.0, -c, s], [1.0, 0.0, 0.0], [0.0, s, c]])  # heading east, banked right
    sample = VehicleSample(1000, np.zeros(3), np.array([0.0, 16.0, 0.0]), np.zeros(4), R_bn, 0.0)
    limits = VehicleConfig()
    calm = np.zeros(3)
    coordinated, paper = encoder_for("coordinated", limits), encoder_for("paper", limits)
    level = coordinated.own_state(sample, calm)
    np.testing.assert_allclose(level.R_vn[0], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_array_equal(paper.own_state(sample, calm).R_vn[0], R_bn)
    # flying straight on, the coordinated encoder rolls the wings level; the paper one does not
    rates = coordinated.body_rates(sample, level, np.zeros(3))
    assert rates[0] < -0.5
    np.testing.assert_array_equal(paper.body_rates(sample, paper.own_state(sample, calm), np.zeros(3)), 0.0)


def test_at_rest_the_coordinated_encoder_levels_about_the_nose_and_sends_finite_rates():
    R_bn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # nose east
    sample = VehicleSample(1000, np.zeros(3), np.zeros(3), np.zeros(4), R_bn, 0.0)
    encoder = encoder_for("coordinated", VehicleConfig())
    own = encoder.own_state(sample, np.zeros(3))
    np.testing.assert_allclose(own.R_vn[0], R_bn, atol=1e-12)
    assert np.all(np.isfinite(encoder.body_rates(sample, own, np.zeros(3))))
