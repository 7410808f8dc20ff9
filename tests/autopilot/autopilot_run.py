"""Autopilot SITL instances (ground.run.px4's, ground.run.arduplane's) and a ground station
that sees them in the scenario's frame, for the runs against the user's own PX4 and ArduPilot
builds (tests/autopilot)."""

from __future__ import annotations

import math
import os
import subprocess
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink, development

from cloudtrack.mavio import px4
from cloudtrack.mavio.units import GeoPoint, geo_to_ned
from cloudtrack.scenario import Scenario
from cloudtrack.wire import GCS_PORT
from ground.run.processes import Child
from tests.companion.processes import GroundStation


def px4_main_mode(custom_mode: int) -> int:
    return px4.split_custom_mode(custom_mode)[0]


class Instances:
    """The run's autopilot processes (the same argv, environment and working folder), run
    from a test."""

    def __init__(self, children: list[Child]):
        self.children = children
        self.procs = []
        for c in self.children:
            c.log_path.parent.mkdir(parents=True, exist_ok=True)
            log = c.log_path.open("w")
            self.procs.append(subprocess.Popen(c.argv, stdout=log, stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL,
                                               env={**os.environ, **c.env}, cwd=c.cwd))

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


class Station(GroundStation):
    """System 255 on 14550, where every instance sends its ground-station link: each
    vehicle's position in the scenario frame (GLOBAL_POSITION_INT about [origin]) and roll,
    stamped with this process's monotonic clock, and every mode change with its time
    (`mode_of` the custom_mode of HEARTBEAT or CURRENT_MODE: PX4's main mode, ArduPilot's mode
    number). It parses MAVLink's development dialect, a superset of common with CURRENT_MODE."""

    def __init__(self, sc: Scenario, mode_of=px4_main_mode):
        super().__init__(GCS_PORT)
        self.mav = development.MAVLink(None, srcSystem=self.mav.srcSystem,
                                       srcComponent=self.mav.srcComponent)
        self.mav.robust_parsing = True
        self.sc, self.mode_of = sc, mode_of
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
                                 GeoPoint.of_origin(o))
            self.geo.setdefault(sysid, []).append((now, n, e, d))
        elif kind == "ATTITUDE":
            self.roll.setdefault(sysid, []).append((now, msg.roll))
        elif kind in ("HEARTBEAT", "CURRENT_MODE"):
            main = self.mode_of(msg.custom_mode)
            changes = self.mode_changes.setdefault(sysid, [])
            if not changes or changes[-1][1] != main:
                changes.append((now, main))

    def flight_mode(self, sysid: int) -> int | None:
        hb = self.heartbeats.get(sysid)
        return None if hb is None else self.mode_of(hb.custom_mode)

    def fast_modes(self, sysid: int, interval_s: float = 0.05) -> None:
        """Ask the vehicle for CURRENT_MODE every interval_s (the failsafe's time is read from
        its mode changes): PX4 sends HEARTBEAT at a fixed 1 Hz whatever is asked
        (mavlink_main.cpp: "HEARTBEAT is constant rate stream"), which timed its offboard
        failsafe to within a second only."""
        self.ask_interval(sysid, development.MAVLINK_MSG_ID_CURRENT_MODE, interval_s)

    def ask_interval(self, sysid: int, msg_id: int, interval_s: float) -> None:
        """Ask the vehicle for message msg_id every interval_s on this link."""
        self.send(mavlink.MAVLink_command_long_message(
            sysid, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
            interval_s * 1e6, 0, 0, 0, 0, 0), self.vehicle_addr[sysid])

    def track(self, sysid: int, since: float) -> np.ndarray:
        """(T, 4): monotonic time, n, e, d of the vehicle since `since`."""
        a = np.array(self.geo.get(sysid, []), dtype=float).reshape(-1, 4)
        return a[a[:, 0] >= since]

    def circle_figures(self, sysid: int, since: float, centre_ne_m: np.ndarray) -> dict:
        """What the vehicle flew since `since` as a holding circle: the fitted circle's centre
        error from `centre_ne_m`, its radius (min, mean, max), mean altitude and the spread
        about it, and the mean bank against a coordinated turn's tan(phi) = V^2 / (g r_d) at
        the scenario's speed and radius."""
        window = self.track(sysid, since)
        circle_centre, r = fitted_circle(window)
        dz = window[:, 3] - window[:, 3].mean()
        roll = np.array([x for t, x in self.roll[sysid] if t >= since])
        g = self.sc.guidance
        return dict(hold_window_s=float(window[-1, 0] - window[0, 0]),
                    circle_centre_error_m=float(math.dist(circle_centre, centre_ne_m)),
                    radius_m=[float(r.min()), float(r.mean()), float(r.max())],
                    altitude_m=float(-window[:, 3].mean()),
                    altitude_error_m=[float(dz.min()), float(dz.max())],
                    bank_deg_mean=float(np.degrees(np.abs(roll).mean())),
                    bank_deg_theory=math.degrees(math.atan(g.speed_mps ** 2 / (9.80665 * g.holding_radius_m))))


def fitted_circle(track: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The circle the plane flew (algebraic least squares over its horizontal track (T, 4)):
    its centre (n, e) and each sample's distance from it."""
    n, e = track[:, 1], track[:, 2]
    a = np.c_[2 * n, 2 * e, np.ones_like(n)]
    cn, ce, _ = np.linalg.lstsq(a, n * n + e * e, rcond=None)[0]
    return np.array([cn, ce]), np.hypot(n - cn, e - ce)
