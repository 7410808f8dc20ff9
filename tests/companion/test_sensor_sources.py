"""The particle density as its own stream (vehicle, synthetic, a device), the mission clock,
and a core fed as PX4 feeds it: attitude and position stamped apart, at rates of their own,
no PDENS. In memory, on explicit time (the core bench of test_core)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio import px4
from cloudtrack.scenario import load_scenario
from cloudtrack.sensor import SensorNoise
from companion.config import ConfigError, build_config
from companion.control.field import GaussianField
from companion.control.frames import WindFrame
from companion.sensor.sources import (STALE_PERIODS, DensityReading, SensorFeed, VehicleDensity,
                                      source_for)
from companion.vehicle.mission_clock import MissionClock
from companion.vehicle.supervisor import Stage
from companion.vehicle.telemetry import VehicleSample
from companion.core import STATUS_PERIOD_S
from tests.companion.test_core import (SCENARIO, T0, VEHICLE_PARAMS, Bench, bus_states, realtime_scenario,
                                       vehicle_heartbeat)

SCENARIO_TEXT = SCENARIO.read_text()


def sample(t_ms: int, pos=(-150.0, -80.0, -100.0)) -> VehicleSample:
    return VehicleSample(t_ms, np.array(pos), np.array([16.0, 0.0, 0.0]), np.array([1.0, 0, 0, 0]),
                         np.eye(3))


def test_the_synthetic_sensor_reads_the_scenarios_drifting_cloud_through_its_noise_model():
    sc = load_scenario(SCENARIO)
    src = source_for("synthetic", sc, 1)
    wind = WindFrame.from_config(sc.wind)
    field = GaussianField.from_maxima(sc.field.maxima, wind)
    pos = np.array([30.0, 20.0, -100.0])
    times = range(40_000, 60_000, 40)
    readings = np.array([src.on_tick(sample(t, pos)).value for t in times])
    true = np.array([float(field.density(wind.pos_from_ned(pos, t / 1000)[None])[0]) for t in times])
    assert true[0] - true[-1] > 1.0, "the cloud drifts past the point (1.1 m/s wind)"
    noise = SensorNoise.from_config(sc.sensor)
    residual = readings - true
    assert abs(residual.mean()) < 4 * noise.noise_std / math.sqrt(len(readings))
    assert abs(residual.std() - noise.noise_std) < 0.1 * noise.noise_std
    again = source_for("synthetic", sc, 1)
    assert again.on_tick(sample(40_000, pos)).value == readings[0], "seeded by (seed, UAV)"


def test_a_feed_hands_each_reading_on_once_and_says_when_the_sensor_is_stale():
    feed = SensorFeed(VehicleDensity(period_s=0.04))
    stale_ms = STALE_PERIODS * 40
    feed.add(DensityReading(1000, 3.0))
    assert feed.for_tick(1000) == 3.0
    assert math.isnan(feed.for_tick(1040)), "no new reading: NaN, the estimator skips it"
    assert not feed.stale
    feed.add(DensityReading(1000, 9.0))
    assert feed.counters.out_of_order == 1
    assert math.isnan(feed.for_tick(int(1000 + stale_ms) + 1)) and feed.stale
    assert feed.counters.stale_onsets == 1
    feed.add(DensityReading(1200, 4.0))
    assert feed.for_tick(1200) == 4.0 and not feed.stale
    feed.add(DensityReading(1240, math.inf))
    assert feed.counters.non_finite == 1


def test_mission_time_comes_from_the_agreed_epoch_through_system_time_not_the_boot():
    clock = MissionClock(epoch_unix_s=1_800_000_000.0)
    assert not clock.known
    assert not clock.on_system_time(mavlink.MAVLink_system_time_message(0, 48_000)), "no GPS time yet"
    # booted 48 s before the epoch: at boot time 50 s the mission is at 2 s
    unix_us = (1_800_000_000_000 + 2_000) * 1000
    assert clock.on_system_time(mavlink.MAVLink_system_time_message(unix_us, 50_000))
    assert clock.offset_ms == 48_000
    assert MissionClock(None).offset_ms == 0, "no epoch: the vehicle's boot is mission time"


def test_the_sensor_option_is_checked_by_the_scenarios_own_key():
    base = {"scenario": str(SCENARIO), "uav": 1}
    assert build_config(base).sensor == "vehicle"
    with pytest.raises(ConfigError, match="--sensor: sps30:/dev/ttyUSB0 measures on the wall clock"):
        build_config({**base, "sensor": "sps30:/dev/ttyUSB0"})  # single.toml is lockstep
    with pytest.raises(ConfigError, match="--sensor: must be one of vehicle, synthetic, sps30:ARG"):
        build_config({**base, "sensor": "sps31:/dev/x"})
    with pytest.raises(ConfigError, match="--sensor"):
        build_config({**base, "sensor": "sps30:"})


def px4_streams(t0_ms: int, t1_ms: int):
    """PX4-like: ATTITUDE_QUATERNION every 20 ms, LOCAL_POSITION_NED every 33 ms 7 ms later,
    SYSTEM_TIME every second, no PDENS; level flight north at 16 m/s."""
    events = [(t, 0) for t in range(t0_ms, t1_ms, 20)] + [(t + 7, 1) for t in range(t0_ms, t1_ms, 33)]
    out = []
    for t, kind in sorted(events):
        if kind == 0:
            out.append(mavlink.MAVLink_attitude_quaternion_message(t, 1.0, 0.0, 0.0, 0.0, 0, 0, 0))
        else:
            out.append(mavlink.MAVLink_local_position_ned_message(
                t, -150.0 + 16.0 * t / 1000, -80.0, -100.0, 16.0, 0.0, 0.0))
    return out


def test_a_px4_like_vehicle_without_pdens_ticks_on_each_position_with_the_synthetic_sensor(tmp_path):
    # PX4 flies in real time (a lockstep daemon would ask for its parameters on its ticks)
    b = Bench(scenario=realtime_scenario(tmp_path), sensor="synthetic", mission_epoch=1_800_000_000.0)
    b.up()
    asked = {m.param1 for m in b.of("COMMAND_LONG") if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    boot_ms = 48_000  # the vehicle booted 48 s before the epoch
    b.send(mavlink.MAVLink_system_time_message((1_800_000_000_000 - boot_ms + 48_000) * 1000, 48_000))
    msgs = px4_streams(48_000, 52_000)
    for m in msgs:
        b.send(m)
        b.run_until(b.now - T0 + 0.001)
    sps = b.of("SET_ATTITUDE_TARGET")
    positions = [m.time_boot_ms for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert [sp.time_boot_ms for sp in sps] == positions, "every position answered, stamped as it came"
    assert b.core.feed.assembler.counters.no_attitude == 0
    assert b.core.node is not None and b.core.sensor.counters.readings == len(positions)
    states = bus_states(b)
    assert states and all(0.0 <= s.time_boot_ms <= 4_000 for s in states), "mission time on the bus"
    assert all(math.isfinite(s.density) for s in states)
    assert mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT not in asked, "no PDENS stream asked for"


def test_a_lone_uav_on_measured_gradients_with_a_silent_sensor_is_handed_to_its_hold(tmp_path):
    path = tmp_path / "measured.toml"
    path.write_text(SCENARIO_TEXT.replace('gradient = "oracle"', 'gradient = "measured"'))
    b = Bench(scenario=str(path))
    b.up()
    b.send(vehicle_heartbeat(armed=True))
    t = 20

    def fly(n, density):
        nonlocal t
        for _ in range(n):
            dens = [mavlink.MAVLink_named_value_float_message(t, b"PDENS", 5.0)] if density else []
            b.send(*dens, *tick_without_density(t))
            b.run_until(b.now - T0 + 0.04)
            t += 40

    fly(50, density=True)
    assert b.core.supervisor.stage is Stage.ENGAGING
    b.send(vehicle_heartbeat(mode=px4.OFFBOARD, armed=True))
    assert b.core.supervisor.stage is Stage.OFFBOARD
    b.got.clear()
    fly(int(STALE_PERIODS) + 2, density=False)
    assert b.core.supervisor.stage is Stage.NO_SENSOR
    assert b.core.sensor.stale and b.core.sensor.counters.stale_onsets == 1
    hold, = [m for m in b.of("COMMAND_LONG") if m.command == mavlink.MAV_CMD_DO_SET_MODE]
    assert (hold.param2, hold.param3) == (px4.MainMode.AUTO, px4.AutoSubMode.LOITER)
    fly(3, density=True)
    assert b.core.supervisor.stage is Stage.ENGAGING and not b.core.sensor.stale


def tick_without_density(t_ms):
    return [mavlink.MAVLink_attitude_quaternion_message(t_ms, 1.0, 0.0, 0.0, 0.0, 0, 0, 0),
            mavlink.MAVLink_local_position_ned_message(t_ms, -150.0 + 16.0 * t_ms / 1000, -80.0,
                                                       -100.0, 16.0, 0.0, 0.0)]


def up_as_px4(b: Bench, heartbeat_type=mavlink.MAV_TYPE_FIXED_WING):
    """The vehicle heard as PX4 is: a fixed-wing without the paper model's CT_* parameters."""
    px4_params = {k: v for k, v in VEHICLE_PARAMS.items() if not k.startswith("CT_")}
    b.send(mavlink.MAVLink_heartbeat_message(heartbeat_type, mavlink.MAV_AUTOPILOT_PX4,
                                             mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                             px4.AUTO_LOITER, mavlink.MAV_STATE_STANDBY, 3))
    while b.core.supervisor.params is None:
        b.run_until(b.now - T0 + 0.05)
        for req in b.of("PARAM_REQUEST_READ"):
            if req.param_id in px4_params:
                b.send(mavlink.MAVLink_param_value_message(
                    req.param_id.encode(), px4_params[req.param_id],
                    mavlink.MAV_PARAM_TYPE_REAL32, len(px4_params), 0))
        b.got.clear()


@pytest.mark.parametrize("options, refused", [({}, True), ({"force_encoder": True}, False),
                                              ({"encoder": "coordinated"}, False)])
def test_the_paper_encoder_is_refused_on_a_real_fixed_wing_unless_forced(options, refused, caplog,
                                                                          tmp_path):
    b = Bench(scenario=realtime_scenario(tmp_path), **options)  # PX4 flies in real time
    up_as_px4(b)
    for t in range(20, 400, 40):
        b.send(*tick_without_density(t))
    assert (b.core.node is None) is refused
    assert ("refusing --encoder paper on a real fixed-wing" in caplog.text) is refused
    assert len(b.of("SET_ATTITUDE_TARGET")) == 10, "streamed all the same (neutral when refused)"


def test_a_stream_slower_than_asked_is_logged(caplog):
    b = Bench()
    b.up()
    for t in range(20, 2000, 100):  # 10 Hz where 25 Hz was asked for
        b.send(*tick_without_density(t))
    b.run_until(b.now - T0 + STATUS_PERIOD_S)
    assert "the vehicle streams LOCAL_POSITION_NED at 10.0 Hz, 25 Hz asked for" in caplog.text
