"""cloudtrack.mavio: unit conversion at the edge, the tlog format, the UDP endpoint."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from pymap3d import vincenty
from pymavlink import mavutil

from cloudtrack.mavio import px4, units
from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.tlog import TlogWriter
from cloudtrack.mavio.flood import TokenBucket
from cloudtrack.mavio.udp import MavUdpEndpoint
from cloudtrack.mavio.units import GeoPoint

HOME = GeoPoint(47.397742, 8.545594, 488.0)


def test_a_ned_offset_and_back_is_exact_and_down_is_the_altitude_difference():
    p = np.array([[1234.5, -987.6, -100.0], [0.0, 0.0, 0.0], [-9000.0, 9000.0, 50.0]])
    lat, lon, alt = units.ned_to_geo(p, HOME)
    np.testing.assert_allclose(units.geo_to_ned(lat, lon, alt, HOME), p, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(alt, HOME.alt_amsl_m - p[:, 2])


@pytest.mark.parametrize("lat0_deg", [-70.0, -30.0, 0.0, HOME.lat_deg, 70.0])
def test_ned_distances_are_wgs84_geodesics_to_third_order(lat0_deg):
    # The independent reference: pymap3d's Vincenty geodesic on the WGS-84 ellipsoid. An
    # equirectangular projection at the mid latitude errs by about d^3 / R^2 (2.5 cm at 10 km,
    # a mission's extent is a few km), the doubles' rounding adds well under a millimetre.
    home = GeoPoint(lat0_deg, 8.5, 0.0)
    for d in (100.0, 1000.0, 5000.0, 10_000.0):
        for bearing in np.radians(np.arange(0.0, 360.0, 15.0)):
            p = np.array([d * np.cos(bearing), d * np.sin(bearing), 0.0])
            lat, lon, _ = units.ned_to_geo(p, home)
            geodesic_m, _ = vincenty.vdist(lat0_deg, 8.5, float(lat), float(lon))
            assert abs(geodesic_m - d) <= 1e-3 + d ** 3 / units.WGS84_A_M ** 2, (d, bearing)


def test_a_degree_of_latitude_is_the_wgs84_meridian_arc():
    # 111 188.33 m from 47.4 to 48.4 deg (Vincenty), not the equatorial sphere's 111 319.49 m
    north_m = units.geo_to_ned(HOME.lat_deg + 1.0, HOME.lon_deg, 0.0, GeoPoint(HOME.lat_deg, HOME.lon_deg, 0.0))[0]
    geodesic_m, _ = vincenty.vdist(HOME.lat_deg, HOME.lon_deg, HOME.lat_deg + 1.0, HOME.lon_deg)
    assert north_m == pytest.approx(geodesic_m, abs=0.01)


def test_mavlink_integer_units():
    assert units.deg_e7(47.397742) == 473977420
    assert units.from_deg_e7(473977420) == pytest.approx(47.397742)
    assert units.m_to_mm(-1.2345) == -1234 and units.mps_to_cmps(15.996) == 1600
    assert units.heading_cdeg(0.0, 5.0) == 9000 and units.heading_cdeg(-1.0, -1.0) == 22500
    assert units.heading_cdeg(0.0, 0.0) == 65535
    assert units.us_to_ms(20_999) == 20 and units.s_to_ms(0.0205) == 20


def test_px4_custom_modes_put_main_mode_in_bits_16_to_23_and_sub_mode_above():
    assert px4.OFFBOARD == 6 << 16
    assert px4.AUTO_LOITER == (4 << 16) | (3 << 24)
    assert px4.split_custom_mode(px4.AUTO_LOITER) == (px4.MainMode.AUTO, px4.AutoSubMode.LOITER)


def test_a_tlog_is_read_back_by_pymavlinks_log_reader_with_its_timestamps(tmp_path):
    codec = MavCodec(1, 1)
    stamps = [1_700_000_000_000_000, 1_700_000_000_020_000, 1_700_000_001_000_000]
    msgs = [codec.mav.heartbeat_encode(1, 12, 0, 0, 3),
            codec.mav.attitude_encode(20, 0.1, 0.2, 0.3, 0, 0, 0),
            codec.mav.named_value_float_encode(1000, b"PDENS", 3.5)]
    path = tmp_path / "telemetry.tlog"
    with TlogWriter(path) as tlog:
        for m, t in zip(msgs, stamps):
            codec.encode(m)
            tlog.write_message(m, t)
    log = mavutil.mavlink_connection(str(path), dialect="common")
    read = []
    while (m := log.recv_match()) is not None:
        read.append(m)
    assert [m.get_type() for m in read] == ["HEARTBEAT", "ATTITUDE", "NAMED_VALUE_FLOAT"]
    assert [round(m._timestamp * 1e6) for m in read] == stamps
    assert read[2].value == pytest.approx(3.5)


def test_token_bucket_lets_a_burst_through_then_the_rate():
    b = TokenBucket(rate_per_s=10.0, burst=3)
    assert [b.take(0.0) for _ in range(4)] == [True, True, True, False]
    assert b.take(0.05) is False and b.take(0.1) is True  # one token per 0.1 s
    assert sum(b.take(10.0) for _ in range(10)) == 3  # refills to the burst, not beyond


async def test_udp_endpoints_deliver_decoded_messages_and_count_bad_datagrams():
    got: asyncio.Queue = asyncio.Queue()
    a = await MavUdpEndpoint.open(MavCodec(1, 1), lambda msgs, addr: got.put_nowait((msgs, addr)),
                                  local=("127.0.0.1", 0))
    b = await MavUdpEndpoint.open(MavCodec(2, 191), lambda msgs, addr: None,
                                  local=("127.0.0.1", 0), remote=a.local_address)
    try:
        b.send_bytes(b"\x00 not mavlink")
        b.send(b.codec.mav.heartbeat_encode(18, 8, 0, 0, 4))
        msgs, addr = await asyncio.wait_for(got.get(), 2.0)
        assert [m.get_type() for m in msgs] == ["HEARTBEAT"] and addr == b.local_address
        assert msgs[0].get_srcSystem() == 2
        assert a.codec.counters.malformed == 1
        assert a.datagrams_received == 2
        assert a.transport.max_size == 2048
    finally:
        a.close()
        b.close()
