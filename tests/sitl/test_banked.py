"""The banked airframe (sitl.banked): its path turns by bank, not by a pure yaw rate; the paper's
kinematic encoder cannot hold a circle on it, the coordinated encoder can."""

import tomllib

import numpy as np
import pytest

from cloudtrack.geometry import GRAVITY_MPS2, euler_rpy_from_R
from cloudtrack.scenario import ScenarioError, VehicleConfig, load_scenario, parse_scenario
from companion.control.allocation import body_rate_commands
from companion.control.coordinated import (CoordinatedParams, coordinated_rates,
                                           level_velocity_frame, path_rates)
from companion.control.speed_loop import SpeedLoopParams
from sitl.banked import SIDE_ACCEL_MAX_MPS2, BankedVehicle, loiter_command
from sitl.config import SitlOptions, plan_ports
from sitl.fleet import Fleet
from sitl.hold import HoldTarget
from sitl.vehicle_model import PaperVehicle, VehicleCommand, VehicleState, initial_state

PARAMS = VehicleConfig(v_min_mps=10.0, v_max_mps=25.0, omega_max_rps=0.7,
                       thrust_accel_mps2=8.0, drag_coeff_per_m=0.0128)
TAU = 1.0 / SpeedLoopParams.from_config(PARAMS).kp_per_s  # the speed loop's time constant
TRIM = PARAMS.drag_coeff_per_m * 16.0**2 / PARAMS.thrust_accel_mps2
"""Throttle that holds 16 m/s level."""
DT = 0.01


def banked_state(phi: float, V: float = 16.0) -> VehicleState:
    s = initial_state(np.zeros((1, 3)), 0.0, V)
    c, sn = np.cos(phi), np.sin(phi)
    roll = np.array([[1, 0, 0], [0, c, -sn], [0, sn, c]])
    return VehicleState(s.pos_ned_m, s.R_vn @ roll, s.speed_mps, s.wind_ned_mps)


def path_heading(state: VehicleState) -> float:
    v = state.vel_ned_mps[0]
    return float(np.arctan2(v[1], v[0]))


def test_a_coordinated_turn_turns_the_path_at_g_tan_phi_over_V():
    phi, V = np.radians(20.0), 16.0
    psi_dot = GRAVITY_MPS2 * np.tan(phi) / V
    state = banked_state(phi, V)
    rates = np.array([[0.0, psi_dot * np.sin(phi), psi_dot * np.cos(phi)]])  # W [0, 0, psi_dot]
    model = BankedVehicle(PARAMS)
    for _ in range(100):
        state = model.step(state, VehicleCommand(rates, np.array([TRIM])), DT)
    np.testing.assert_allclose(path_heading(state), psi_dot * 100 * DT, rtol=1e-3)
    np.testing.assert_allclose(euler_rpy_from_R(state.R_vn)[0, 0], phi, atol=1e-9)  # bank held
    assert abs(state.pos_ned_m[0, 2]) < 1e-6  # level


def test_a_pure_yaw_rate_at_wings_level_skids_the_path_barely_turns():
    state = banked_state(0.0)
    model = BankedVehicle(PARAMS)
    r = 0.2  # the rate a 80 m circle at 16 m/s needs
    for _ in range(100):
        state = model.step(state, VehicleCommand(np.array([[0.0, 0.0, r]]), np.array([TRIM])), DT)
    turned = path_heading(state)
    assert turned == pytest.approx(SIDE_ACCEL_MAX_MPS2 / 16.0, rel=0.02)
    assert turned < 0.35 * r
    # the paper's airframe, by contrast, turns with r alone
    paper = banked_state(0.0)
    for _ in range(100):
        paper = PaperVehicle(PARAMS).step(paper, VehicleCommand(np.array([[0.0, 0.0, r]]),
                                                                np.array([TRIM])), DT)
    assert path_heading(paper) == pytest.approx(r, rel=1e-6)


def circle_acceleration(state: VehicleState, radius_m: float, down_m: float) -> np.ndarray:
    """A plain circle-holding law around the origin (the test's guidance): the centripetal
    acceleration of the circle plus a velocity loop onto a field that spirals onto it, and an
    altitude loop; (N, 3) NED m/s^2."""
    p, v, V = state.pos_ned_m, state.vel_ned_mps, state.speed_mps
    r_vec = p[:, :2]
    r = np.linalg.norm(r_vec, axis=1, keepdims=True)
    e_r = r_vec / r
    e_t = np.stack([-e_r[:, 1], e_r[:, 0]], 1)  # clockwise seen from above (NED)
    d = e_t + 2.0 * ((radius_m - r) / radius_m) * e_r
    v_d = V[:, None] * d / np.linalg.norm(d, axis=1, keepdims=True)
    a_h = -(V[:, None] ** 2 / radius_m) * e_r + 0.8 * (v_d - v[:, :2])
    a_d = -0.3 * (p[:, 2] - down_m) - 1.0 * v[:, 2]
    return np.concatenate([a_h, a_d[:, None]], 1)


def fly_circle(model, encoder: str, seconds: float = 80.0) -> np.ndarray:
    """Radius (m) flown over the last 20 s with the given encoder, from a start on the circle's
    tangent 20 m outside it."""
    radius, dt_ctrl = 80.0, 0.04
    state = initial_state(np.array([[100.0, 0.0, -100.0]]), np.pi / 2, 16.0)
    limits = PARAMS
    phi_d = None
    radii = []
    steps = int(round(dt_ctrl / DT))
    for k in range(int(seconds / dt_ctrl)):
        a = circle_acceleration(state, radius, -100.0)
        if encoder == "paper":
            rates = body_rate_commands(state.R_vn, state.speed_mps, a, limits, dt_ctrl, TAU).rates_rps
        else:
            R_v = level_velocity_frame(state.vel_ned_mps)
            body = body_rate_commands(R_v, state.speed_mps, a, limits, dt_ctrl, TAU)
            chi_dot, gamma_dot = path_rates(body.rates_rps, np.arcsin(-R_v[:, 2, 0]))
            rates, phi_d = coordinated_rates(chi_dot, gamma_dot, state.speed_mps, state.R_vn,
                                             phi_d, dt_ctrl, CoordinatedParams())
        for _ in range(steps):
            state = model.step(state, VehicleCommand(rates, np.array([TRIM])), DT)
        if k * dt_ctrl >= seconds - 20.0:
            radii.append(np.linalg.norm(state.pos_ned_m[0, :2]))
    return np.array(radii)


def test_the_paper_encoder_holds_the_circle_on_the_paper_airframe():
    r = fly_circle(PaperVehicle(PARAMS), "paper")
    assert np.abs(r - 80.0).max() < 0.05 * 80.0


def test_the_paper_encoder_cannot_hold_the_circle_on_the_banked_airframe():
    r = fly_circle(BankedVehicle(PARAMS), "paper")
    assert np.abs(r - 80.0).max() > 0.5 * 80.0, f"radius {r.min():.0f}..{r.max():.0f} m"


def test_the_coordinated_encoder_holds_the_circle_on_the_banked_airframe():
    r = fly_circle(BankedVehicle(PARAMS), "coordinated")
    assert np.abs(r - 80.0).max() < 0.05 * 80.0, f"radius {r.min():.1f}..{r.max():.1f} m"


def test_the_autopilot_loiter_banks_into_a_turn_of_its_radius_on_the_banked_airframe():
    state = initial_state(np.array([[0.0, 0.0, -100.0]]), 0.0, 16.0)
    model = BankedVehicle(PARAMS)
    target = HoldTarget(np.array([-100.0]), np.array([16.0]), np.array([80.0]))
    headings = []
    for k in range(3000):
        cmd = loiter_command(state, target, np.array([8.0]), np.array([0.0128]))
        state = model.step(state, cmd, DT)
        headings.append(path_heading(state))
    rate = np.diff(np.unwrap(headings[-500:])).mean() / DT
    assert rate == pytest.approx(16.0 / 80.0, rel=0.03)
    assert euler_rpy_from_R(state.R_vn)[0, 0] == pytest.approx(np.arctan(16.0**2 / (80.0 * GRAVITY_MPS2)), rel=0.03)
    assert abs(state.pos_ned_m[0, 2] + 100.0) < 1.0


def test_the_scenario_chooses_the_airframe_paper_by_default():
    sc = load_scenario("tests/companion/scenarios/single.toml")
    assert sc.vehicle.airframe == "paper"
    assert load_scenario("tests/companion/scenarios/single-banked.toml").vehicle.airframe == "banked"
    with open("tests/companion/scenarios/single.toml", "rb") as f:
        data = tomllib.load(f)
    data["vehicle"] = {"airframe": "glider"}
    with pytest.raises(ScenarioError, match="vehicle.airframe"):
        parse_scenario(data)


def _held_fleet(scenario: str, seconds: float) -> Fleet:
    """A SITL fleet of the scenario left in the autopilot's own hold for `seconds`."""
    opts = SitlOptions(load_scenario(scenario), (1,), plan_ports((1,)), clock="lockstep",
                       duration_s=600.0)
    fleet = Fleet.from_options(opts)
    fleet.start()
    for _ in range(int(round(seconds * opts.physics_hz))):
        fleet.step()
    return fleet


def test_the_sitl_flies_the_airframe_its_scenario_names():
    banked = _held_fleet("tests/companion/scenarios/single-banked.toml", 40.0)
    paper = _held_fleet("tests/companion/scenarios/single.toml", 40.0)
    radius = banked.endpoints[0].params["NAV_LOITER_RAD"]
    V = float(banked.state.speed_mps[0])
    # both loiter; the banked airframe banked into its turn, the paper one's frame stays level
    assert euler_rpy_from_R(banked.state.R_vn)[0, 0] == pytest.approx(
        np.arctan(V**2 / (radius * GRAVITY_MPS2)), rel=0.05)
    assert abs(euler_rpy_from_R(paper.state.R_vn)[0, 0]) < 1e-3
