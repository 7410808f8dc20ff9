"""The swarm's one frame: each vehicle's local NED positions put in the scenario's NED frame.

Every autopilot keeps its own local NED origin (PX4: where its estimator started), so the
positions of two vehicles, and of the scenario's cloud, are comparable only in one shared frame:
the scenario's `[origin]` (lat_deg, lon_deg, alt_m). Between the two local tangent planes of a
mission's size (kilometres) the rotation is below 1e-3 rad, so a constant offset does it:

    p_scenario = p_local + offset_ned_m,   offset = NED(a point's geodetic position about the
                                                   origin) - the same point's local position

learnt once per link from the first of
- HOME_POSITION: the home's geodetic position (degE7, mm above mean sea level) and its local
  x, y, z: exact, whatever the vehicle does meanwhile;
- GLOBAL_POSITION_INT paired with the LOCAL_POSITION_NED of the same `time_boot_ms` (PX4 stamps
  both from one estimator step), or of one within PAIR_WINDOW_MS, carried to the global one's
  stamp along its velocity.
The geodesy is the one of cloudtrack.mavio.units (WGS-84; down as the altitude difference, as
the autopilots keep their local z), the same the SITL and the tlog reader use. Without `[origin]` the local frame is the scenario's
(offset 0, `known` at once) and the home is still learnt: its height above the frame's zero
gives the take-off altitude and the height above home (companion.vehicle.launch).
Until the offset is known the daemon flies nothing of the laws. Pure: no I/O, no clock.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cloudtrack.mavio.units import GeoPoint, geo_to_ned
from cloudtrack.scenario import OriginConfig

logger = logging.getLogger(__name__)

PAIR_WINDOW_MS = 100
"""Largest stamp difference of a GLOBAL_POSITION_INT and the LOCAL_POSITION_NED it is paired
with (carried along the velocity: a 12 m/s plane's 0.1 s is 1.2 m, exact to the velocity's
change over it)."""
MAX_OFFSET_M = 1.0e5
"""A vehicle whose local origin is further than this (100 km) from the scenario's is not on
this mission (or its position is forged): its offset is refused, logged."""


@dataclass(frozen=True)
class Home:
    """The vehicle's home in the scenario frame."""
    pos_ned_m: np.ndarray
    """Position, scenario NED, (3,), m."""
    alt_amsl_m: float
    """Altitude above mean sea level, m."""


def _geodetic(lat_e7: int, lon_e7: int, alt_mm: int) -> tuple[float, float, float] | None:
    lat, lon, alt = lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
        return None
    return lat, lon, alt


@dataclass
class GeoFrame:
    origin: OriginConfig | None
    """The scenario's geodetic origin; None: the vehicle's local frame is the scenario's."""
    offset_ned_m: np.ndarray | None = None
    """Scenario minus local position, NED, (3,), m; None until learnt."""
    home: Home | None = None
    """The vehicle's home (HOME_POSITION) in the scenario frame, once heard."""
    _local: Any = None
    """The newest LOCAL_POSITION_NED (to pair a GLOBAL_POSITION_INT with)."""

    def __post_init__(self) -> None:
        self.reset()

    @property
    def known(self) -> bool:
        return self.offset_ned_m is not None

    def reset(self) -> None:
        """A new link: learn the frame again (the vehicle may have rebooted)."""
        self.offset_ned_m = np.zeros(3) if self.origin is None else None
        self.home = None
        self._local = None

    @property
    def zero_alt_amsl_m(self) -> float | None:
        """The altitude above mean sea level of the scenario frame's z = 0 (None: not known
        yet, without [origin] until the home is heard)."""
        if self.origin is not None:
            return self.origin.alt_m
        if self.home is None:
            return None
        return self.home.alt_amsl_m + float(self.home.pos_ned_m[2])

    def _ned(self, geo: tuple[float, float, float]) -> np.ndarray:
        o = self.origin
        return geo_to_ned(*geo, GeoPoint.of_origin(o))

    def _learn(self, offset: np.ndarray, what: str) -> bool:
        if not np.isfinite(offset).all() or float(np.linalg.norm(offset)) > MAX_OFFSET_M:
            logger.warning("refusing the vehicle's %s: its local origin would be %s m from the "
                           "scenario's", what, np.round(offset, 1))
            return False
        self.offset_ned_m = offset
        logger.info("frame: the vehicle's local origin is at %s m (NED) in the scenario's, from "
                    "its %s", np.round(offset, 2), what)
        return True

    def on_message(self, msg: Any) -> bool:
        """HOME_POSITION, GLOBAL_POSITION_INT or LOCAL_POSITION_NED of the vehicle; True when
        this one made the offset known."""
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self._local = msg
            return False
        if kind == "HOME_POSITION":
            return self._home(msg)
        if kind == "GLOBAL_POSITION_INT" and not self.known and self._local is not None:
            return self._global(msg)
        return False

    def _home(self, msg: Any) -> bool:
        geo = _geodetic(msg.latitude, msg.longitude, msg.altitude)
        local = np.array([msg.x, msg.y, msg.z], dtype=float)
        if geo is None or not np.isfinite(local).all():
            return False
        learnt = False
        if not self.known:
            learnt = self._learn(self._ned(geo) - local, "HOME_POSITION")
            if not learnt:
                return False
        self.home = Home(local + self.offset_ned_m, geo[2])
        return learnt

    def _global(self, msg: Any) -> bool:
        loc = self._local
        dt_ms = int(msg.time_boot_ms) - int(loc.time_boot_ms)
        geo = _geodetic(msg.lat, msg.lon, msg.alt)
        if geo is None or abs(dt_ms) > PAIR_WINDOW_MS:
            return False
        local = np.array([loc.x, loc.y, loc.z]) + np.array([loc.vx, loc.vy, loc.vz]) * dt_ms / 1000.0
        return self._learn(self._ned(geo) - local, "GLOBAL_POSITION_INT")

    def to_scenario(self, pos_local_ned_m: np.ndarray) -> np.ndarray:
        """A local position in the scenario frame (the offset must be known)."""
        return pos_local_ned_m + self.offset_ned_m
