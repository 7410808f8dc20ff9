"""The vehicle's parameters as the MAVLink parameter protocol serves them.

PX4's names where PX4 has the parameter, `CT_*` for cloudtrack's own. Every parameter is a
REAL32 with a unit, a meaning and a range; `ParamTable.set` refuses a value outside its range or
one that would break a relation between parameters (FW_AIRSPD_MIN < FW_AIRSPD_TRIM <
FW_AIRSPD_MAX) and leaves the old value in place. A set takes effect at once: the physics reads
`vehicle_params()` and the endpoint reads the timeout and noise on every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cloudtrack.scenario import SensorConfig, VehicleConfig
from cloudtrack.schema import key_of


@dataclass(frozen=True)
class ParamSpec:
    name: str
    """At most 16 characters (PARAM_VALUE.param_id)."""
    unit: str
    min: float
    max: float
    description: str

    @classmethod
    def of(cls, name: str, section: type, field_name: str) -> "ParamSpec":
        """The parameter that serves a scenario key: its unit, range and meaning."""
        key = key_of(section, field_name)
        return cls(name, key.unit, key.ge, key.le, key.doc)


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec.of("FW_AIRSPD_MIN", VehicleConfig, "v_min_mps"),
    ParamSpec("FW_AIRSPD_TRIM", "m/s", 1.0, 100.0, "Airspeed the autopilot holds in loiter"),
    ParamSpec.of("FW_AIRSPD_MAX", VehicleConfig, "v_max_mps"),
    ParamSpec("NAV_LOITER_RAD", "m", 10.0, 1000.0, "Radius of the hold / failsafe loiter turn"),
    ParamSpec.of("FW_P_LIM_MAX", VehicleConfig, "flight_path_max_deg"),
    ParamSpec.of("COM_OF_LOSS_T", VehicleConfig, "setpoint_timeout_s"),
    ParamSpec.of("CT_OMEGA_MAX", VehicleConfig, "omega_max_rps"),
    ParamSpec.of("CT_THR_ACC", VehicleConfig, "thrust_accel_mps2"),
    ParamSpec.of("CT_DRAG_K", VehicleConfig, "drag_coeff_per_m"),
    ParamSpec.of("CT_SENS_NOISE", SensorConfig, "noise_std"),
)
NAMES: tuple[str, ...] = tuple(s.name for s in SPECS)
_BY_NAME = {s.name: s for s in SPECS}


class ParamError(ValueError):
    """A parameter set that was refused; the message says why."""


class ParamTable:
    """One vehicle's parameter values, in `NAMES` order (the PARAM_VALUE index)."""

    def __init__(self, values: dict[str, float], airframe: str = "paper"):
        missing = set(NAMES) - set(values)
        if missing:
            raise ParamError(f"no value for {sorted(missing)}")
        self._values = {n: float(values[n]) for n in NAMES}
        self.airframe = airframe
        """What the SITL flies ([vehicle] airframe); not a parameter."""
        for name in NAMES:
            self._check(name, self._values[name], self._values)
        self._vehicle = self._make_vehicle_params()

    @classmethod
    def from_config(cls, vehicle: VehicleConfig, sensor: SensorConfig, trim_speed_mps: float,
                    loiter_radius_m: float = 100.0) -> "ParamTable":
        return cls({
            "FW_AIRSPD_MIN": vehicle.v_min_mps,
            "FW_AIRSPD_TRIM": trim_speed_mps,
            "FW_AIRSPD_MAX": vehicle.v_max_mps,
            "NAV_LOITER_RAD": loiter_radius_m,
            "FW_P_LIM_MAX": vehicle.flight_path_max_deg,
            "COM_OF_LOSS_T": vehicle.setpoint_timeout_s,
            "CT_OMEGA_MAX": vehicle.omega_max_rps,
            "CT_THR_ACC": vehicle.thrust_accel_mps2,
            "CT_DRAG_K": vehicle.drag_coeff_per_m,
            "CT_SENS_NOISE": sensor.noise_std,
        }, vehicle.airframe)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __len__(self) -> int:
        return len(NAMES)

    def items(self) -> list[tuple[str, float]]:
        return list(self._values.items())

    @staticmethod
    def index(name: str) -> int:
        return NAMES.index(name)

    def set(self, name: str, value: float) -> float:
        """Set a parameter, returning the value now in force; raises ParamError (and keeps the
        old value) for an unknown name, a value out of range or a broken relation."""
        if name not in _BY_NAME:
            raise ParamError(f"unknown parameter {name!r}")
        trial = dict(self._values)
        trial[name] = float(value)
        self._check(name, trial[name], trial)
        self._values = trial
        self._vehicle = self._make_vehicle_params()
        return trial[name]

    @staticmethod
    def _check(name: str, value: float, values: dict[str, float]) -> None:
        spec = _BY_NAME[name]
        if not math.isfinite(value) or not spec.min <= value <= spec.max:
            raise ParamError(f"{name} = {value:g} {spec.unit} is outside "
                             f"[{spec.min:g}, {spec.max:g}]")
        lo, trim, hi = values["FW_AIRSPD_MIN"], values["FW_AIRSPD_TRIM"], values["FW_AIRSPD_MAX"]
        if not name.startswith("FW_AIRSPD"):
            return
        if not lo < hi:
            raise ParamError(f"{name}: FW_AIRSPD_MIN = {lo:g} must stay below "
                             f"FW_AIRSPD_MAX = {hi:g}")
        if not lo <= trim <= hi:
            raise ParamError(f"{name}: FW_AIRSPD_TRIM = {trim:g} must lie in [{lo:g}, {hi:g}]")

    def vehicle_params(self) -> VehicleConfig:
        """The airframe the physics flies now."""
        return self._vehicle

    def _make_vehicle_params(self) -> VehicleConfig:
        return VehicleConfig(
            v_min_mps=self["FW_AIRSPD_MIN"],
            v_max_mps=self["FW_AIRSPD_MAX"],
            omega_max_rps=self["CT_OMEGA_MAX"],
            thrust_accel_mps2=self["CT_THR_ACC"],
            drag_coeff_per_m=self["CT_DRAG_K"],
            flight_path_max_deg=self["FW_P_LIM_MAX"],
            setpoint_timeout_s=self["COM_OF_LOSS_T"],
            airframe=self.airframe,
        )
