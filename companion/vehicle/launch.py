"""When the daemon may take a vehicle: only once it is airborne, high and fast enough.

A real fixed-wing is launched by its pilot or by its autopilot's own take-off; the laws fly a
plane in the air (Eq. 33's B is singular at V = 0) and nothing of them knows the ground. So the
vehicle is taken into offboard only while it is *airborne*:
- its autopilot's EXTENDED_SYS_STATE says MAV_LANDED_STATE_IN_AIR or _TAKEOFF (PX4 reports
  TAKEOFF for the whole climb of its take-off mode; never ON_GROUND or LANDING: a landing is
  the pilot's); when it sends one: the built-in SITL has no ground and sends none;
- it flies at least `[launch] min_height` above its home (companion.vehicle.geo_frame; the
  frame's z = 0 while no HOME_POSITION was heard);
- its airspeed is at least the vehicle's v_min (FW_AIRSPD_MIN): VFR_HUD's airspeed when the
  autopilot sends it, else the speed through the scenario's wind.
With `--takeoff` the daemon launches the vehicle itself: arm, then the autopilot's own take-off
(companion.vehicle.flavour: PX4's MAV_CMD_NAV_TAKEOFF, ArduPlane's TKOFF_ALT and mode TAKEOFF)
to the UAV's scenario start altitude (its `start_position` z, in the scenario frame: the launch
point is where the vehicle stands, the start altitude where it climbs to; `takeoff_alt_amsl`);
the autopilot climbs on its own and the vehicle is taken once airborne as above.
Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.vehicle.geo_frame import GeoFrame
from companion.vehicle.telemetry import VehicleSample


@dataclass
class LaunchGate:
    min_height_m: float
    """[launch] min_height."""
    wind_ned_mps: np.ndarray
    """The scenario's wind (airspeed from ground speed when the vehicle sends no VFR_HUD)."""
    landed_state: int | None = None
    """EXTENDED_SYS_STATE.landed_state, once heard."""
    airspeed_mps: float | None = None
    """VFR_HUD.airspeed, once heard."""
    height_m: float = math.nan
    """Height above home at the last check."""

    def reset(self) -> None:
        self.landed_state = self.airspeed_mps = None
        self.height_m = math.nan

    def on_message(self, msg: Any, mavlink: Any) -> None:
        kind = msg.get_type()
        if kind == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
        elif kind == "VFR_HUD" and math.isfinite(msg.airspeed):
            self.airspeed_mps = float(msg.airspeed)

    def airborne(self, sample: VehicleSample, frame: GeoFrame, v_min_mps: float,
                 mavlink: Any) -> bool:
        """The vehicle at this sample (scenario frame) may be taken (module docstring)."""
        home_z = 0.0 if frame.home is None else float(frame.home.pos_ned_m[2])
        self.height_m = home_z - float(sample.pos_ned_m[2])
        airspeed = self.airspeed_mps
        if airspeed is None:
            airspeed = float(np.linalg.norm(sample.vel_ned_mps - self.wind_ned_mps))
        in_air = self.landed_state is None or self.landed_state in (
            mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_TAKEOFF)
        return in_air and self.height_m >= self.min_height_m and airspeed >= v_min_mps

    def why_not(self, v_min_mps: float) -> str:
        """What the last check lacked, for the log."""
        air = "-" if self.airspeed_mps is None else f"{self.airspeed_mps:.1f} m/s"
        return (f"height {self.height_m:.1f} m (at least {self.min_height_m:g}), airspeed {air} "
                f"(at least {v_min_mps:g}), landed state {self.landed_state}")


def takeoff_alt_amsl(start_z_m: float, frame: GeoFrame) -> float | None:
    """The start altitude, metres above mean sea level; None while the frame's altitude is not
    known."""
    zero = frame.zero_alt_amsl_m
    return None if zero is None else zero - start_z_m
