"""PX4 SITL instances and a ground station that sees them in the scenario's frame, for the
runs against the user's own PX4 build (tests/autopilot)."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio import px4
from cloudtrack.mavio.units import GeoPoint, geo_to_ned
from cloudtrack.scenario import Scenario
from cloudtrack.wire import GCS_PORT
from ground.run.px4 import px4_binary, px4_children
from tests.companion.processes import GroundStation


class Px4Instances:
    """ground.run.px4's PX4 processes (the same argv and environment), run from a test."""

    def __init__(self, binary: Path, sc: Scenario, out: Path):
        self.children = px4_children(px4_binary(binary), sc, out)
        self.procs = []
        for c in self.children:
            c.log_path.parent.mkdir(parents=True, exist_ok=True)
            log = c.log_path.open("w")
            self.procs.append(subprocess.Popen(c.argv, stdout=log, stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL,
                                               env={**os.environ, **c.env}))

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


class Px4Station(GroundStation):
    """System 255 on 14550, where every PX4 instance sends its ground-station link: each
    vehicle's position in the scenario frame (GLOBAL_POSITION_INT about [origin]) and roll,
    stamped with this process's monotonic clock, and every mode change with its time."""

    def __init__(self, sc: Scenario):
        super().__init__(GCS_PORT)
        self.sc = sc
        self.geo: dict[int, list[tuple[float, float, float, float]]] = {}
        self.roll: dict[int, list[tuple[float, float]]] = {}
        self.mode_changes: dict[int, list[tuple[float, int]]] = {}

    def _note(self, msg, addr) -> None:
        super()._note(msg, addr)
        sysid, kind, now = msg.get_srcSystem(), msg.get_type(), time.monotonic()
        if msg.get_srcComponent() != 1:
            return
        if kind == "GLOBAL_POSITION_INT":
            o = self.sc.origin
            n, e, d = geo_to_ned(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                                 GeoPoint(o.lat_deg, o.lon_deg, o.alt_m))
            self.geo.setdefault(sysid, []).append((now, n, e, d))
        elif kind == "ATTITUDE":
            self.roll.setdefault(sysid, []).append((now, msg.roll))
        elif kind == "HEARTBEAT":
            main = px4.split_custom_mode(msg.custom_mode)[0]
            changes = self.mode_changes.setdefault(sysid, [])
            if not changes or changes[-1][1] != main:
                changes.append((now, main))

    def fast_heartbeats(self, sysid: int, interval_s: float = 0.05) -> None:
        """Ask the vehicle for its HEARTBEAT every interval_s (the failsafe's time is read
        from its mode changes)."""
        self.send(mavlink.MAVLink_command_long_message(
            sysid, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_HEARTBEAT,
            interval_s * 1e6, 0, 0, 0, 0, 0), self.vehicle_addr[sysid])

    def track(self, sysid: int, since: float) -> np.ndarray:
        """(T, 4): monotonic time, n, e, d of the vehicle since `since`."""
        a = np.array(self.geo.get(sysid, []), dtype=float).reshape(-1, 4)
        return a[a[:, 0] >= since]
