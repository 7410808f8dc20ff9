"""Scenario files: one TOML file describes a whole run (DESIGN.md, "Scenario files").

Each table of the file is a frozen dataclass below whose fields declare their key once: TOML
name, unit, bounds, default and meaning (cloudtrack.schema). A value is checked when the
dataclass is made, so a scenario the program cannot run is refused before anything starts,
with the key's name and why (`ScenarioError`), and so is a section built in code. Positions are
NED metres, angles in the file are degrees (`*_deg`), inside the program radians. Arrays are
numpy float64 and read-only. `python -m cloudtrack.scenario --reference` prints the key
reference of the README.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cloudtrack.schema import (ScenarioError, Section, choice, integer, matrix, number, numbers,
                               read_only, read_table, reference, table, vector)

from cloudtrack.sensor import DEFAULT_SAMPLE_VOLUME, SENSOR_DEVICES, SENSOR_MODELS, SENSOR_SOURCES

__all__ = ["ScenarioError", "Scenario", "load_scenario", "parse_scenario"]

AIRFRAMES = ("paper", "banked")
"""The SITL's airframe models ([vehicle] airframe)."""
HOLDER_POLICIES = ("last", "first")
"""Which UAV of a group stays at a found maximum ([mission] holder_policy)."""


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class RunConfig(Section):
    TABLE = "run"
    duration_s: float = number("duration_s", "s", "Sim time at which the mission stops", gt=0)
    seed: int = integer("seed", "Seed of every random draw (sensor noise); same seed, same run "
                        "(offline, and over MAVLink in lockstep)")
    clock: str = choice("clock", ("lockstep", "realtime"),
                        "lockstep: every vehicle steps once all daemons answered, as fast as the "
                        "machine allows; two runs are the same, bit for bit")
    rate_hz: float = number("rate_hz", "Hz", "Control and telemetry rate of each UAV", gt=0)
    speedup: float = number("speedup", "", "Real-time clock only: sim seconds per wall second",
                            1.0, gt=0)


@dataclass(frozen=True)
class WindConfig(Section):
    TABLE = "wind"
    velocity_ned_mps: np.ndarray = vector("velocity_ned", "m/s",
                                          "v_{n,w}^n, constant (Section 2.2)")
    frame_yaw_deg: float = number(
        "frame_yaw_deg", "deg", "Yaw of the wind frame in NED, R_w^n = Rz(frame_yaw); its origin "
        "is the NED origin at t = 0 and drifts with the wind", 0.0)

    @property
    def R_wn(self) -> np.ndarray:
        """R_w^n: rotates wind-frame vectors into NED."""
        c, s = math.cos(math.radians(self.frame_yaw_deg)), math.sin(math.radians(self.frame_yaw_deg))
        return read_only(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))


@dataclass(frozen=True)
class Maximum(Section):
    TABLE = "field.maximum"
    position_ned_m: np.ndarray = vector("position", "m", "p_m,i in NED axes at t = 0 (Eq. 23)")
    amplitude: float = number("amplitude", "density", "A of Eq. (23); the peak density is A / 2",
                              gt=0)
    sigma_m: float = number("sigma", "m", "sigma of Eq. (23)", gt=0)


@dataclass(frozen=True)
class FieldConfig(Section):
    TABLE = "field"
    maxima: tuple[Maximum, ...] = table(Maximum, "One Gaussian patch of the cloud, Eq. (23)",
                                        many=True)


@dataclass(frozen=True)
class FormationConfig(Section):
    TABLE = "formation"
    offsets_l_m: np.ndarray = matrix(
        "offsets", "m", "p_{l,f}^l of each UAV in [[uav]] order, leader frame (Eq. 5)")


@dataclass(frozen=True)
class UavConfig(Section):
    TABLE = "uav"
    start_position_ned_m: np.ndarray = vector("start_position", "m", "NED position at t = 0")
    start_heading_deg: float = number("start_heading_deg", "deg", "Heading at t = 0")
    speed_mps: float = number("speed", "m/s", "Airspeed at t = 0, within [v_min, v_max]", gt=0)


@dataclass(frozen=True)
class GuidanceConfig(Section):
    """The virtual leader's guidance, Eq. (11)-(26)."""

    TABLE = "guidance"
    holding_radius_m: float = number("holding_radius", "m",
                                     "r_d: radius of the holding circle around a maximum", gt=0)
    L1_m: float = number("L1", "m", "Look-ahead of Eq. (12)-(13); L1 <= 2 r_d", gt=0)
    L2_m: float = number("L2", "m", "Look-ahead of Eq. (14)", gt=0)
    T_chi_s: float = number("T_chi", "s", "Time constant of the heading-rate filter, Eq. (16)",
                            gt=0)
    T_gamma_s: float = number("T_gamma", "s",
                              "Time constant of the flight-path-rate filter, Eq. (17)", gt=0)
    speed_mps: float = number("speed", "m/s", "V of the virtual leader, constant (Eq. 20-21)",
                              gt=0)
    gradient: str = choice("gradient", ("oracle", "measured"),
                           "oracle: the analytic gradient at the leader (the paper's own "
                           "simulation); measured: estimated from the UAVs' density samples",
                           "oracle")
    significance: float = number("significance", "",
                                 "A measured gradient is followed when |grad| exceeds this many "
                                 "standard errors", 4.0, gt=0)
    gamma_max_deg: float = number("gamma_max_deg", "deg",
                                  "Bound on |gamma| and |gamma_d|: the steepest climb or descent "
                                  "the formation flies", 20.0, gt=0, lt=90)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.L1_m > 2.0 * self.holding_radius_m:
            raise ScenarioError(
                "guidance.L1",
                f"L1 = {self.L1_m:g} m exceeds 2 r_d = {2 * self.holding_radius_m:g} m "
                "(phi = asin(L1 / 2 r_d) needs L1 <= 2 r_d)",
            )

    @property
    def phi_rad(self) -> float:
        """phi = asin(L1 / 2 r_d): angle between the circle's tangent and the look-ahead chord."""
        return math.asin(self.L1_m / (2.0 * self.holding_radius_m))

    @property
    def gamma_max_rad(self) -> float:
        return math.radians(self.gamma_max_deg)


@dataclass(frozen=True)
class AvoidanceConfig(Section):
    """The collision-avoidance controller, Eq. (35)-(42)."""

    TABLE = "avoidance"
    k_a: float = number("k_a", "1/s^2", "Attractive gain on the paraboloid, Eq. (35)-(36)", gt=0)
    r_a: float = number("r_a", "m", "Paraboloid / cone switch radius; the cone pulls with k_a r_a",
                        gt=0)
    k_r: float = number("k_r", "m^4/s^2", "Repulsive gain, Eq. (37)", gt=0)
    r_o: float = number("r_o", "m", "Radius of influence of each obstacle", gt=0)
    k: float = number("k", "s^3/m^2", "Gain of the velocity-coupling terms of Eq. (40)", ge=0)
    xi: float = number("xi", "1/s", "Velocity feedback of Eq. (40); zero inside Omega_o (Eq. 42)",
                       gt=0)


@dataclass(frozen=True)
class SensorConfig(Section):
    TABLE = "sensor"
    noise_std: float = number("noise_std", "density",
                              "Standard deviation of the density sensor's Gaussian noise",
                              ge=0, le=1e6)
    model: str = choice("model", SENSOR_MODELS, "The sensor's noise model: \"gaussian\" "
                        "(noise_std alone) or \"counts\" (Poisson counts in sample_volume, plus "
                        "noise_std; cloudtrack.sensor)", "gaussian")
    sample_volume: float = number("sample_volume", "volume", "\"counts\": the volume of air "
                                  "counted per reading, in the density's volume unit",
                                  DEFAULT_SAMPLE_VOLUME, gt=0)
    source: str = choice("source", SENSOR_SOURCES, "Where each daemon's density comes from: "
                         "\"vehicle\" (its NAMED_VALUE_FLOAT PDENS), \"synthetic\" (this scenario's "
                         "cloud at the vehicle through this noise model, in the daemon), "
                         "\"sps30:PORT\" (a Sensirion SPS30 on a serial port; companion --sensor "
                         "overrides)", "vehicle", prefixes=SENSOR_DEVICES)


@dataclass(frozen=True)
class VehicleConfig(Section):
    """The airframe: what the SITL flies and serves as its parameters, what the laws respect,
    and (read back over MAVLink) what the daemon learns from the vehicle."""

    TABLE = "vehicle"
    v_min_mps: float = number("v_min", "m/s", "Lowest airspeed commanded; half of it is the "
                              "stall floor", 10.0, ge=1, le=100)
    v_max_mps: float = number("v_max", "m/s", "Highest airspeed commanded", 25.0, ge=1, le=100)
    omega_max_rps: float = number("omega_max", "rad/s", "Bound on |[p, q, r]| (Section 4)",
                                  0.7, ge=0.01, le=10)
    thrust_accel_mps2: float = number("thrust_accel", "m/s^2",
                                      "Acceleration along the path at full throttle", 8.0,
                                      ge=0.1, le=100)
    drag_coeff_per_m: float = number("drag_coeff", "1/m", "Drag deceleration = drag_coeff V^2",
                                     0.0128, ge=1e-5, le=1)
    flight_path_max_deg: float = number("flight_path_max", "deg",
                                        "Steepest flight path commanded, climbing or diving "
                                        "(the autopilot's pitch limit: PX4 FW_P_LIM_MAX, "
                                        "ArduPlane PTCH_LIM_MAX_DEG)", 30.0, ge=1, le=89)
    speed_lag_s: float = number("speed_lag", "s",
                                "Delay from a throttle command to the airspeed's answer (autopilot, "
                                "motor and airspeed filter); the speed floor's time constant is "
                                "e times it (0: V may reach v_min in one control period)", 0.0,
                                ge=0, le=10)
    setpoint_timeout_s: float = number("setpoint_timeout", "s",
                                       "Without a fresh setpoint for this long the vehicle leaves "
                                       "offboard for its failsafe", 0.5, ge=0.05, le=60)
    airframe: str = choice("airframe", AIRFRAMES,
                           "paper: Section 4's model, turns with r alone; banked: turns its path "
                           "by banking, as a real plane (sitl.banked)", "paper")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.v_min_mps >= self.v_max_mps:
            raise ScenarioError("vehicle.v_min",
                                f"must be below vehicle.v_max = {self.v_max_mps:g}")


@dataclass(frozen=True)
class MissionConfig(Section):
    """The mission state machine's policies (search -> converge -> hold -> hand-off)."""

    TABLE = "mission"
    holder_policy: str = choice("holder_policy", HOLDER_POLICIES,
                                "Which UAV of a group stays at a found maximum, in formation "
                                "order (Section 6: the last)", "last")
    converge_time_s: float = number("converge_time", "s",
                                    "The group has converged when its maximum estimate and "
                                    "formation errors have stayed within tolerance this long",
                                    40.0, gt=0)
    converge_tol_m: float = number("converge_tol", "m", "Tolerance on the spread of the maximum "
                                   "estimate and on each follower's |p - p_d|", 5.0, gt=0)
    cancel_scale: float = number("cancel_scale", "", "Hand-off: the searchers subtract this "
                                 "multiple of the estimated patch (Section 3.1)", 1.2, gt=0)
    search_heading_deg: tuple[float, ...] = numbers(
        "search_heading_deg", "deg", "Compass heading (wind frame: 0 along x, north; 90 along y, "
        "east) of the first search leg after each release, in release order; past its end the "
        "searchers keep their heading", ())
    search_leg_m: float = number("search_leg", "m", "First leg of the expanding-square search; "
                                 "legs grow by this every two turns. 0: derived, 2 sigma plus "
                                 "the group's cross-track width (sigma the narrowest "
                                 "maximum's)", 0.0, ge=0)


@dataclass(frozen=True)
class SafetyConfig(Section):
    """The safety layer (companion.control.safety) between Eq. (40) and the allocation."""

    TABLE = "safety"
    min_separation_m: float = number("min_separation", "m", "d_s: no two UAVs closer than this; "
                                     "0 turns the filter off (Eq. 40 alone)", 10.0, ge=0)
    min_altitude_m: float = number("min_altitude", "m",
                                   "The lowest altitude (above the frame's origin, -z) a UAV's "
                                   "slot is led to: every virtual leader levels off above it by "
                                   "its formation's depth below the leader (guidance.floor_gamma)",
                                   10.0)


@dataclass(frozen=True)
class OriginConfig(Section):
    """The swarm's one geodetic frame: the scenario's NED positions are about this point
    (companion.vehicle.geo_frame). Without it each vehicle's own local NED frame is used (the
    built-in SITL's, or one real vehicle whose local origin is the mission's)."""

    TABLE = "origin"
    lat_deg: float = number("lat_deg", "deg", "Geodetic latitude (WGS-84) of the NED origin",
                            ge=-90, le=90)
    lon_deg: float = number("lon_deg", "deg", "Geodetic longitude (WGS-84) of the NED origin",
                            ge=-180, le=180)
    alt_m: float = number("alt_m", "m", "Altitude of the NED origin above mean sea level (the "
                          "autopilots' GLOBAL_POSITION_INT / HOME_POSITION altitude)", 0.0,
                          ge=-500, le=9000)


@dataclass(frozen=True)
class LaunchConfig(Section):
    """How a real vehicle is taken from its pilot or its own take-off (companion.vehicle.launch)."""

    TABLE = "launch"
    min_height_m: float = number("min_height", "m", "The daemon takes a vehicle into offboard "
                                 "only once it flies this high above its home (and at least "
                                 "vehicle.v_min through the air)", 30.0, ge=0, le=10000)


@dataclass(frozen=True)
class Scenario:
    path: Path | None
    run: RunConfig = table(RunConfig, "The run")
    wind: WindConfig = table(WindConfig, "The wind")
    field: FieldConfig = table(FieldConfig, "The particle cloud")
    formation: FormationConfig = table(FormationConfig, "The formation")
    uavs: tuple[UavConfig, ...] = table(UavConfig, "One UAV", many=True)
    guidance: GuidanceConfig = table(GuidanceConfig, "The virtual leader")
    avoidance: AvoidanceConfig = table(AvoidanceConfig, "Collision avoidance")
    sensor: SensorConfig = table(SensorConfig, "The density sensor")
    vehicle: VehicleConfig = table(VehicleConfig, "The airframe", optional=True)
    mission: MissionConfig = table(MissionConfig, "The mission", optional=True)
    safety: SafetyConfig = table(SafetyConfig, "The safety layer", optional=True)
    launch: LaunchConfig = table(LaunchConfig, "Taking a real vehicle", optional=True)
    origin: OriginConfig | None = table(OriginConfig, "The geodetic origin of the NED frame; "
                                        "absent: each vehicle's local frame", absent_none=True)

    def __post_init__(self) -> None:
        """The checks across tables."""
        n_offsets = self.formation.offsets_l_m.shape[0]
        if n_offsets != len(self.uavs):
            raise ScenarioError(
                "formation.offsets", f"has {n_offsets} offsets for {len(self.uavs)} [[uav]] tables"
            )
        v = self.vehicle
        for key, speed in [("guidance.speed", self.guidance.speed_mps)] + [
            (f"uav[{i}].speed", u.speed_mps) for i, u in enumerate(self.uavs)
        ]:
            if not v.v_min_mps <= speed <= v.v_max_mps:
                raise ScenarioError(
                    key, f"{speed:g} m/s is outside [vehicle.v_min, vehicle.v_max] = "
                    f"[{v.v_min_mps:g}, {v.v_max_mps:g}]"
                )

        self._check_slot_airspeeds()

    def _check_slot_airspeeds(self) -> None:
        """Every slot can fly the holding circle within [v_min, v_max] airspeed.

        The formation is rigid in the leader frame (Eq. 5-10). On the holding circle, flown in
        the wind frame (the cloud's: airspeed is wind-frame speed) at V with the centre r_d to
        the leader's right (Eq. 13 turns chi_dot > 0), the whole formation turns at V / r_d
        about the centre, so slot (x, y) flies V sqrt(x^2 + (r_d - y)^2) / r_d: the paper's
        triangle 12.6 and 20.4 m/s around 16. A slot outside the limits cannot keep its place
        and the group never converges."""
        g, v = self.guidance, self.vehicle
        r_d = g.holding_radius_m
        for k, (x, y, _z) in enumerate(self.formation.offsets_l_m):
            airspeed = g.speed_mps * math.hypot(x, r_d - y) / r_d
            if not v.v_min_mps <= airspeed <= v.v_max_mps:
                raise ScenarioError(
                    f"formation.offsets[{k}]",
                    f"slot [{x:g}, {y:g}] flies {airspeed:.1f} m/s on the {r_d:g} m holding "
                    f"circle at guidance.speed {g.speed_mps:g} m/s, outside [vehicle.v_min, "
                    f"vehicle.v_max] = [{v.v_min_mps:g}, {v.v_max_mps:g}]")

    @property
    def n_uav(self) -> int:
        return len(self.uavs)

    def with_duration(self, duration_s: float) -> "Scenario":
        """A copy that runs for `duration_s` (for shortened test runs)."""
        return replace(self, run=replace(self.run, duration_s=float(duration_s)))


# --------------------------------------------------------------------------- loading


def load_scenario(path: str | Path) -> Scenario:
    """Read and check a scenario file; raises ScenarioError (a ValueError) with the key."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ScenarioError(str(path), "no such scenario file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), f"not valid TOML: {exc}") from None
    return parse_scenario(data, path)


def parse_scenario(data: dict[str, Any], path: Path | None = None) -> Scenario:
    """Check a scenario given as the dict tomllib makes of it."""
    return read_table(Scenario, data, "", path=path)


def key_reference() -> str:
    """The markdown table of every scenario key (the README's "Writing a scenario")."""
    return reference(Scenario)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        prog="python -m cloudtrack.scenario",
        description="Check a scenario file, or print the key reference.")
    parser.add_argument("scenario", nargs="?", help="a scenario file to check")
    parser.add_argument("--reference", action="store_true", help="print every key as markdown")
    args = parser.parse_args()
    if args.reference:
        print(key_reference(), end="")
    elif args.scenario:
        try:
            load_scenario(args.scenario)
        except ScenarioError as exc:
            parser.exit(2, f"error: scenario {args.scenario}: {exc}\n")
        print(f"{args.scenario}: ok")
    else:
        parser.print_usage()
