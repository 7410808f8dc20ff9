"""The SPS30 path: Sensirion's own driver (sensirion-uart-sps30) on a pseudo-terminal against
the SHDLC emulator (sitl.sps30), then a daemon flying the built-in SITL with --sensor sps30:PTY,
the emulator answering with the cloud's density at the vehicle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cloudtrack.mavio import px4
from cloudtrack.scenario import load_scenario
from companion.sensor.devices import Sps30Uart
from sitl.cloud import ParticleCloud
from sitl.sps30 import PERIOD_S, PtySps30, Sps30Protocol, checksum, stuff
from tests.companion.processes import BusListener, LISTENING, GroundStation, Ports, companion, sitl

SCENARIO = "tests/companion/scenarios/single.toml"


def test_the_drivers_frames_are_answered_and_a_measurement_comes_once_per_period():
    clock = [0.0]
    emu = PtySps30(Sps30Protocol(lambda: 42.5, now_s=lambda: clock[0]))
    device = Sps30Uart(emu.port_path)
    try:
        device.open()
        assert emu.protocol.measuring
        assert device.read() is None, "no measurement within the first period"
        clock[0] = PERIOD_S
        assert device.read() == pytest.approx(42.5)
        assert device.read() is None, "read once: nothing new until the next period"
    finally:
        device.close()
        emu.close()
    assert not emu.protocol.measuring and emu.protocol.bad_frames == 0


def test_a_frame_with_a_bad_checksum_is_not_answered_and_stuffed_bytes_are_undone():
    p = Sps30Protocol(lambda: 1.0, now_s=lambda: 0.0)
    content = bytes([0x00, 0x00, 0x02, 0x01, 0x03])
    good = stuff(content + bytes([checksum(content)]))
    assert p.feed(good[:-1] + bytes([0x7E])) != b"" and p.measuring
    bad = stuff(content + bytes([checksum(content) ^ 1]))
    assert p.feed(bad) == b"" and p.bad_frames == 1
    # the checksum of a 0x7E-valued content byte is escaped on the wire
    assert stuff(bytes([0x7E])) == bytes([0x7E, 0x7D, 0x5E, 0x7E])


@pytest.mark.e2e
def test_a_daemon_flies_the_sitl_on_the_sps30_emulators_readings_of_the_cloud(tmp_path):
    scenario = tmp_path / "single-realtime.toml"
    scenario.write_text(open(SCENARIO).read().replace('clock = "lockstep"', 'clock = "realtime"\nspeedup = 2.0'))
    sc = load_scenario(scenario)
    cloud = ParticleCloud.from_scenario(sc)
    ports = Ports(1)
    gcs = GroundStation(ports.gcs)
    bus = BusListener(ports.bus_listener)
    served = []

    def density_at_vehicle() -> float:
        track = gcs.positions.get(1)
        if not track:
            return 0.0
        t, n, e = track[-1]
        value = float(cloud.density(np.array([[n, e, -100.0]]), t)[0])
        served.append(value)
        return value

    emu = PtySps30(Sps30Protocol(density_at_vehicle))
    daemon = companion(str(scenario), ports, 1, tmp_path / "companion.log",
                       "--sensor", f"sps30:{emu.port_path}")
    vehicle = None
    try:
        daemon.wait_for_log(LISTENING)
        vehicle = sitl(str(scenario), ports, tmp_path / "sitl.log", 75.0)

        def wait(condition, timeout_s, what):
            def check():
                bus.poll()
                return condition()
            return gcs.wait_for(check, timeout_s, what)

        wait(lambda: gcs.mode(1) == px4.MainMode.OFFBOARD, 20, "offboard")
        wait(lambda: gcs.text_starting("ct:hold 1 "), 60, "the hold event")
    finally:
        daemon.stop()
        if vehicle is not None:
            vehicle.stop()
        gcs.close()
        emu.close()
    readings = [m.density for m in bus.history if not math.isnan(m.density)]
    assert len(readings) >= 5, f"{len(readings)} readings on the bus"
    expected = {float(np.float32(v)) for v in served}
    assert all(r in expected for r in readings), "the bus carries exactly what the sensor answered"
    assert "particle sensor Sps30Uart open" in daemon.log()
