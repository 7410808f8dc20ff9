"""Scenario files: one TOML file describes a whole run (DESIGN.md, "Scenario files").

Read once with tomllib into frozen dataclasses; every value is checked here, so a scenario the
program cannot run is refused before anything starts, with the key's name and why
(`ScenarioError`). Positions are NED metres, angles in the file are degrees (`*_deg`), inside
the program radians. Arrays are numpy float64 and read-only.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from cloudtrack.scenario_reader import ScenarioError, TomlReader, read_only
from cloudtrack.sensor import DEFAULT_SAMPLE_VOLUME, SENSOR_MODELS

GRAVITY_MPS2 = 9.80665  # the one gravity constant of the project
AIRFRAMES = ("paper", "banked")
"""The SITL's airframe models ([vehicle] airframe)."""


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class RunConfig:
    duration_s: float
    """Sim time at which the mission stops."""
    seed: int
    """Seed of every random draw (sensor noise); same seed, same run in lockstep."""
    clock: str
    """"lockstep" (deterministic, as fast as the machine allows) or "realtime"."""
    rate_hz: float
    """Control and telemetry rate of each UAV."""
    speedup: float = 1.0
    """Real-time clock only: sim seconds per wall second."""


@dataclass(frozen=True)
class WindConfig:
    velocity_ned_mps: np.ndarray
    """v_{n,w}^n, constant (Section 2.2)."""
    frame_yaw_deg: float = 0.0
    """Yaw of the wind frame in NED; R_w^n = Rz(frame_yaw). The wind frame origin is the NED
    origin at t = 0 and drifts with `velocity_ned_mps`."""

    @property
    def R_wn(self) -> np.ndarray:
        """R_w^n: rotates wind-frame vectors into NED."""
        c, s = math.cos(math.radians(self.frame_yaw_deg)), math.sin(math.radians(self.frame_yaw_deg))
        return read_only(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))


@dataclass(frozen=True)
class Maximum:
    position_ned_m: np.ndarray
    """p_m,i in NED axes at t = 0 (Eq. 23)."""
    amplitude: float
    """A of Eq. (23); the peak density is A / 2."""
    sigma_m: float
    """sigma of Eq. (23)."""


@dataclass(frozen=True)
class FieldConfig:
    maxima: tuple[Maximum, ...]


@dataclass(frozen=True)
class FormationConfig:
    offsets_l_m: np.ndarray
    """p_{l,f}^l of each UAV in scenario order, shape (N, 3), leader frame (Eq. 5)."""


@dataclass(frozen=True)
class UavConfig:
    start_position_ned_m: np.ndarray
    start_heading_deg: float
    speed_mps: float


@dataclass(frozen=True)
class GuidanceConfig:
    holding_radius_m: float
    """r_d."""
    L1_m: float
    """Look-ahead of Eq. (12); must satisfy L1 <= 2 r_d (phi = asin(L1 / 2 r_d))."""
    L2_m: float
    """Look-ahead of Eq. (14)."""
    T_chi_s: float
    """Time constant of Eq. (16)."""
    T_gamma_s: float
    """Time constant of Eq. (17)."""
    speed_mps: float
    """V of the virtual leader (Eq. 20)."""
    gradient: str = "oracle"
    """"oracle": analytic gradient at the leader (the paper's own simulation);
    "measured": estimated from the UAVs' density samples."""
    significance: float = 4.0
    """A measured gradient is followed when |grad| exceeds this many standard errors."""


@dataclass(frozen=True)
class AvoidanceConfig:
    k_a: float
    """Attractive gain, Eq. (35)-(36)."""
    r_a: float
    """Radius where the attractive potential switches from paraboloid to cone, m."""
    k_r: float
    """Repulsive gain, Eq. (37)."""
    r_o: float
    """Radius of influence of the repulsive potential, m."""
    k: float
    """Gain of the velocity-coupling terms of Eq. (40)."""
    xi: float
    """Velocity feedback of Eq. (40), 1/s; zero inside Omega_o."""


@dataclass(frozen=True)
class SensorConfig:
    noise_std: float
    """Standard deviation of the density sensor's additive Gaussian noise (density units)."""
    model: str = "gaussian"
    """"gaussian" (noise_std alone) or "counts" (Poisson counts in sample_volume, plus
    noise_std): cloudtrack.sensor."""
    sample_volume: float = DEFAULT_SAMPLE_VOLUME
    """"counts": volume of air counted per reading, in the density's volume unit."""


@dataclass(frozen=True)
class VehicleConfig:
    """The airframe the SITL flies and the limits the allocation respects."""

    v_min_mps: float = 10.0
    v_max_mps: float = 25.0
    omega_max_rps: float = 0.7
    """Bound on |[p, q, r]| (Section 4)."""
    thrust_accel_mps2: float = 8.0
    """Acceleration along the path at full throttle."""
    drag_coeff_per_m: float = 0.0128
    """Drag deceleration = drag_coeff * V^2."""
    setpoint_timeout_s: float = 0.5
    """Without a fresh setpoint for this long the vehicle leaves offboard for its failsafe."""
    airframe: str = "paper"
    """What the SITL flies: "paper" (Section 4's model, body = velocity frame, turns with r
    alone) or "banked" (sitl.banked: turns its path by banking, as a real plane)."""


@dataclass(frozen=True)
class MissionConfig:
    """The mission state machine's policies (search -> converge -> hold -> hand-off)."""

    holder_policy: str = "last"
    """Which UAV of a group stays at a found maximum: "last" in formation order (Section 6)."""
    converge_time_s: float = 40.0
    """The group counts as converged when its maximum estimate and formation errors have stayed
    within tolerance for this long."""
    converge_tol_m: float = 5.0
    """Tolerance on the spread of the maximum estimate and on each follower's |p - p_d|."""
    cancel_scale: float = 1.2
    """Hand-off: the searchers subtract this multiple of the estimated patch (Section 3.1)."""
    search_heading_deg: tuple[float, ...] = ()
    """Heading (wind frame) of the first search leg after each release, in release order;
    when the list runs out the searchers keep the heading they have."""
    search_leg_m: float = 300.0
    """First leg of the expanding-square search; legs grow by this every two turns."""


@dataclass(frozen=True)
class Scenario:
    path: Path | None
    run: RunConfig
    wind: WindConfig
    field: FieldConfig
    formation: FormationConfig
    uavs: tuple[UavConfig, ...]
    guidance: GuidanceConfig
    avoidance: AvoidanceConfig
    sensor: SensorConfig
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)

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
    r = TomlReader(data)
    run = RunConfig(
        duration_s=r.positive("run.duration_s"),
        seed=r.integer("run.seed"),
        clock=r.choice("run.clock", ("lockstep", "realtime")),
        rate_hz=r.positive("run.rate_hz"),
        speedup=r.positive("run.speedup", default=1.0),
    )
    wind = WindConfig(
        velocity_ned_mps=r.vector("wind.velocity_ned"),
        frame_yaw_deg=r.number("wind.frame_yaw_deg", default=0.0),
    )
    maxima = []
    for i, _ in enumerate(r.table_list("field.maximum")):
        k = f"field.maximum[{i}]"
        maxima.append(
            Maximum(
                position_ned_m=r.vector(f"{k}.position"),
                amplitude=r.positive(f"{k}.amplitude"),
                sigma_m=r.positive(f"{k}.sigma"),
            )
        )
    offsets = r.matrix("formation.offsets")
    uavs = []
    for i, _ in enumerate(r.table_list("uav")):
        k = f"uav[{i}]"
        uavs.append(
            UavConfig(
                start_position_ned_m=r.vector(f"{k}.start_position"),
                start_heading_deg=r.number(f"{k}.start_heading_deg"),
                speed_mps=r.positive(f"{k}.speed"),
            )
        )
    if len(uavs) != offsets.shape[0]:
        raise ScenarioError(
            "formation.offsets", f"has {offsets.shape[0]} offsets for {len(uavs)} [[uav]] tables"
        )
    guidance = GuidanceConfig(
        holding_radius_m=r.positive("guidance.holding_radius"),
        L1_m=r.positive("guidance.L1"),
        L2_m=r.positive("guidance.L2"),
        T_chi_s=r.positive("guidance.T_chi"),
        T_gamma_s=r.positive("guidance.T_gamma"),
        speed_mps=r.positive("guidance.speed"),
        gradient=r.choice("guidance.gradient", ("oracle", "measured"), default="oracle"),
        significance=r.positive("guidance.significance", default=4.0),
    )
    if guidance.L1_m > 2.0 * guidance.holding_radius_m:
        raise ScenarioError(
            "guidance.L1",
            f"L1 = {guidance.L1_m:g} m exceeds 2 r_d = {2 * guidance.holding_radius_m:g} m "
            "(phi = asin(L1 / 2 r_d) needs L1 <= 2 r_d)",
        )
    avoidance = AvoidanceConfig(
        k_a=r.positive("avoidance.k_a"),
        r_a=r.positive("avoidance.r_a"),
        k_r=r.positive("avoidance.k_r"),
        r_o=r.positive("avoidance.r_o"),
        k=r.nonnegative("avoidance.k"),
        xi=r.positive("avoidance.xi"),
    )
    sensor = SensorConfig(
        noise_std=r.nonnegative("sensor.noise_std"),
        model=r.choice("sensor.model", SENSOR_MODELS, default="gaussian"),
        sample_volume=r.positive("sensor.sample_volume", default=DEFAULT_SAMPLE_VOLUME),
    )
    d = VehicleConfig()
    vehicle = VehicleConfig(
        v_min_mps=r.positive("vehicle.v_min", default=d.v_min_mps),
        v_max_mps=r.positive("vehicle.v_max", default=d.v_max_mps),
        omega_max_rps=r.positive("vehicle.omega_max", default=d.omega_max_rps),
        thrust_accel_mps2=r.positive("vehicle.thrust_accel", default=d.thrust_accel_mps2),
        drag_coeff_per_m=r.positive("vehicle.drag_coeff", default=d.drag_coeff_per_m),
        setpoint_timeout_s=r.positive("vehicle.setpoint_timeout", default=d.setpoint_timeout_s),
        airframe=r.choice("vehicle.airframe", AIRFRAMES, default=d.airframe),
    )
    if vehicle.v_min_mps >= vehicle.v_max_mps:
        raise ScenarioError("vehicle.v_min", f"must be below vehicle.v_max = {vehicle.v_max_mps:g}")
    for key, v in [("guidance.speed", guidance.speed_mps)] + [
        (f"uav[{i}].speed", u.speed_mps) for i, u in enumerate(uavs)
    ]:
        if not vehicle.v_min_mps <= v <= vehicle.v_max_mps:
            raise ScenarioError(
                key, f"{v:g} m/s is outside [vehicle.v_min, vehicle.v_max] = "
                f"[{vehicle.v_min_mps:g}, {vehicle.v_max_mps:g}]"
            )
    m = MissionConfig()
    mission = MissionConfig(
        holder_policy=r.choice("mission.holder_policy", ("last", "first"), default=m.holder_policy),
        converge_time_s=r.positive("mission.converge_time", default=m.converge_time_s),
        converge_tol_m=r.positive("mission.converge_tol", default=m.converge_tol_m),
        cancel_scale=r.positive("mission.cancel_scale", default=m.cancel_scale),
        search_heading_deg=tuple(r.numbers("mission.search_heading_deg", default=())),
        search_leg_m=r.positive("mission.search_leg", default=m.search_leg_m),
    )
    r.refuse_unknown(_KNOWN_KEYS)
    return Scenario(
        path=path,
        run=run,
        wind=wind,
        field=FieldConfig(tuple(maxima)),
        formation=FormationConfig(offsets),
        uavs=tuple(uavs),
        guidance=guidance,
        avoidance=avoidance,
        sensor=sensor,
        vehicle=vehicle,
        mission=mission,
    )


_KNOWN_KEYS = {
    "run": {"duration_s", "seed", "clock", "rate_hz", "speedup"},
    "wind": {"velocity_ned", "frame_yaw_deg"},
    "field": {"maximum"},
    "field.maximum": {"position", "amplitude", "sigma"},
    "formation": {"offsets"},
    "uav": {"start_position", "start_heading_deg", "speed"},
    "guidance": {"holding_radius", "L1", "L2", "T_chi", "T_gamma", "speed", "gradient",
                 "significance"},
    "avoidance": {"k_a", "r_a", "k_r", "r_o", "k", "xi"},
    "sensor": {"noise_std", "model", "sample_volume"},
    "vehicle": {"v_min", "v_max", "omega_max", "thrust_accel", "drag_coeff", "setpoint_timeout",
                "airframe"},
    "mission": {"holder_policy", "converge_time", "converge_tol", "cancel_scale",
                "search_heading_deg", "search_leg"},
}
