"""A swarm of the user's own PX4 SITL instances, SIH airplane, in place of the built-in SITL.

`run_mission.py SCENARIO --autopilot px4 --px4 PATH` starts one PX4 per UAV from the user's
build (PATH: `build/px4_sitl_default/bin/px4`; the project never builds, vendors or downloads
PX4) as PX4's multi-vehicle SITL does (Tools/simulation/sitl_multiple_run.sh): instance
i = k - 1 in its own working folder (fresh parameters each run), MAV_SYS_ID k, the onboard
link from UDP 14580+i to the companion on 14540+i, the ground-station link from 18570+i to
14550. Each plane stands at its UAV's `start_position` (north, east) about the scenario's
`[origin]`, on the ground at the origin's altitude (PX4_HOME_LAT/LON/ALT, SIH's home): the
scenario's start positions are the launch points, their z the altitude each daemon's
`--takeoff` climbs to. PX4's ports are its own, so no port offset.

The ground station heartbeats to every instance's ground-station link, as QGroundControl does:
PX4 forwards what the companion sends (its `ct:` status texts) to a link only once that link
has heard a component (mavlink_main.cpp, forward_message: `component_was_seen`), so without it
the run's tlog would hold no hold events.

`PX4_PARAMETERS` are what a user must set on a PX4 plane for the daemon (README, "Flying a
real PX4 vehicle"); they are set over the ground-station link (PARAM_SET, checked by the
PARAM_VALUE echo) before the daemons start.
"""

from __future__ import annotations

import asyncio
import logging
import os
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cloudtrack.errors import SettingError
from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.dialect import mavlink
from cloudtrack.mavio.units import GeoPoint, ned_to_geo
from cloudtrack.mavio.udp import MavUdpEndpoint
from cloudtrack.scenario import Scenario
from cloudtrack.wire import GCS_COMPONENT_ID, GCS_SYSTEM_ID, VEHICLE_COMPONENT, VEHICLE_GCS_PORT_BASE
from ground.run.processes import Child

log = logging.getLogger("ground.run")

SIH_AIRPLANE = "sihsim_airplane"
"""PX4_SIM_MODEL of airframe 10041, the SIH airplane (no Gazebo)."""
PX4_PARAMETERS: dict[str, float] = {}
"""Parameters set on every instance before its daemon starts (module docstring)."""
PARAM_WAIT_S = 30.0
"""Wall time for an instance to answer its parameters (PX4 boots in a few seconds)."""
PARAM_RETRY_S = 1.0


@dataclass(frozen=True)
class LaunchPoint:
    lat_deg: float
    lon_deg: float
    alt_m: float


def launch_points(sc: Scenario) -> list[LaunchPoint]:
    """Each UAV's start position (north, east) about the origin, on the origin's altitude."""
    o = sc.origin
    if o is None:
        raise SettingError("--autopilot", "a swarm of real autopilots needs the scenario's [origin] "
                                          "(lat_deg, lon_deg, alt_m): each has its own local frame")
    points = []
    for u in sc.uavs:
        n, e, _ = u.start_position_ned_m
        lat, lon, _alt = ned_to_geo(np.array([n, e, 0.0]), GeoPoint.of_origin(o))
        points.append(LaunchPoint(float(lat), float(lon), o.alt_m))
    return points


def px4_binary(path: Path) -> Path:
    """The user's PX4 SITL binary, checked; raises SettingError."""
    path = Path(path)
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise SettingError("--px4", f"{path} is not an executable (give build/px4_sitl_default/bin/px4 "
                                    f"of your own PX4 build)")
    if not (path.parent.parent / "etc" / "init.d-posix" / "rcS").is_file():
        raise SettingError("--px4", f"{path.parent.parent / 'etc'} holds no PX4 ROMFS (etc/init.d-posix/rcS)")
    return path


def px4_children(binary: Path, sc: Scenario, out: Path) -> list[Child]:
    """One PX4 SITL Child per UAV (module docstring)."""
    rootfs = binary.parent.parent / "etc"
    children = []
    for k, point in enumerate(launch_points(sc), start=1):
        work = out / "px4" / str(k - 1)
        work.mkdir(parents=True, exist_ok=True)
        for stale in ("parameters.bson", "parameters_backup.bson"):
            (work / stale).unlink(missing_ok=True)  # PX4's defaults each run
        env = {"PX4_SIM_MODEL": SIH_AIRPLANE, "PX4_HOME_LAT": f"{point.lat_deg:.7f}",
               "PX4_HOME_LON": f"{point.lon_deg:.7f}", "PX4_HOME_ALT": f"{point.alt_m:.2f}"}
        children.append(Child(f"PX4 UAV {k}", [str(binary), "-i", str(k - 1), "-d", str(rootfs),
                                                "-w", str(work)], out / "logs" / f"px4-{k}.log",
                              env=env))
    return children


async def set_parameters(n_uav: int, params: dict[str, float],
                         wait_s: float = PARAM_WAIT_S) -> None:
    """Set `params` on every instance over its ground-station link, until each echoes each
    value (PARAM_VALUE); raises TimeoutError naming what was not confirmed."""
    if not params:
        return
    confirmed: set[tuple[int, str]] = set()

    def on_messages(msgs, _addr) -> None:
        for m in msgs:
            if m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == VEHICLE_COMPONENT:
                name = m.param_id
                want = params.get(name)
                if want is not None and _same(m.param_value, want):
                    confirmed.add((m.get_srcSystem(), name))

    endpoint = await MavUdpEndpoint.open(MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID), on_messages,
                                         local=("127.0.0.1", 0))
    want = {(k, n) for k in range(1, n_uav + 1) for n in params}
    try:
        async with asyncio.timeout(wait_s):
            while want - confirmed:
                for k, name in sorted(want - confirmed):
                    endpoint.send(mavlink.MAVLink_param_set_message(
                        k, VEHICLE_COMPONENT, name.encode(), float(params[name]),
                        _param_type(name)), ("127.0.0.1", VEHICLE_GCS_PORT_BASE + k - 1))
                await asyncio.sleep(PARAM_RETRY_S)
    except TimeoutError:
        raise TimeoutError(f"PX4 did not confirm {sorted(want - confirmed)} within {wait_s:g} s") from None
    finally:
        endpoint.close()
    log.info("PX4 parameters set on %d vehicles: %s", n_uav, params)


GCS_HEARTBEAT_PERIOD_S = 1.0


def gcs_addresses(n_uav: int) -> list[tuple[str, int]]:
    """Every instance's ground-station link (PX4's ports: 18570 + i)."""
    return [("127.0.0.1", VEHICLE_GCS_PORT_BASE + k - 1) for k in range(1, n_uav + 1)]


async def gcs_heartbeats(endpoint: MavUdpEndpoint, addresses: Callable[[], Iterable[tuple]]) -> None:
    """A ground station's HEARTBEAT to every address `addresses()` gives, once a second,
    until cancelled (module docstring; ArduPlane likewise forwards its companion's messages
    only on a link with a route learnt from what came in on it, MAVLink_routing.cpp)."""
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                           0, 0, mavlink.MAV_STATE_ACTIVE, 3)
    while True:
        for addr in addresses():
            endpoint.send(hb, addr)
        await asyncio.sleep(GCS_HEARTBEAT_PERIOD_S)


INT_PARAMS = frozenset()
"""Names of integer parameters among PX4_PARAMETERS (sent as MAV_PARAM_TYPE_INT32)."""


def _param_type(name: str) -> int:
    return mavlink.MAV_PARAM_TYPE_INT32 if name in INT_PARAMS else mavlink.MAV_PARAM_TYPE_REAL32


def _same(value: float, want: float) -> bool:
    """A PARAM_VALUE echo of `want` (a float32, or an int32's bytes carried in the float)."""
    as_int = struct.unpack("<i", struct.pack("<f", value))[0]
    return abs(value - want) <= 1e-6 * max(1.0, abs(want)) or as_int == want
