"""The vehicle parameters the laws need, read over the MAVLink parameter protocol.

The speed limits and the longitudinal model belong to the airframe, so the daemon asks the
vehicle for them by name (PX4's names where PX4 has the parameter, cloudtrack's `CT_*` for the
paper model's own) and never hard-codes them. An autopilot that lacks one (a real PX4 has no
`CT_THR_ACC`) is answered from the scenario's [vehicle] section, with a warning naming it.
`ParamRequests` is the pure bookkeeping: which names are still missing, when to ask again. An
answer outside the scenario key's range is refused (and asked again) like a missing one.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

from cloudtrack.scenario import VehicleConfig
from cloudtrack.schema import ScenarioError, key_of

logger = logging.getLogger(__name__)

PARAM_NAMES: dict[str, str] = {
    "FW_AIRSPD_MIN": "v_min_mps",
    "FW_AIRSPD_MAX": "v_max_mps",
    "FW_P_LIM_MAX": "flight_path_max_deg",
    "CT_OMEGA_MAX": "omega_max_rps",
    "CT_THR_ACC": "thrust_accel_mps2",
    "CT_DRAG_K": "drag_coeff_per_m",
    "COM_OF_LOSS_T": "setpoint_timeout_s",
}
"""Vehicle parameter name -> the VehicleConfig field it fills."""
LOITER_PARAMS: dict[str, tuple[float, float, float]] = {
    "NAV_LOITER_RAD": (10.0, 1000.0, 80.0),
    "FW_AIRSPD_TRIM": (1.0, 100.0, 15.0),
}
"""The autopilot's hold and failsafe loiter (PX4's names): its radius, m, and its airspeed,
m/s, what a neighbour whose daemon died flies (companion.swarm.neighbours); no fields of the
scenario's airframe. Name -> (lowest, highest, PX4's default for an autopilot that lacks it)."""
REQUESTED_PARAMS = (*PARAM_NAMES, *LOITER_PARAMS)
"""Every name the daemon asks a PX4 vehicle (or the built-in SITL) for."""


@dataclass(frozen=True)
class ParamSet:
    """One autopilot's names: `fields` as PARAM_NAMES, `loiter` as LOITER_PARAMS (its radius
    first, its airspeed second), `fixed` the VehicleConfig fields the autopilot hard-codes (no
    parameter to ask for) and their values."""

    fields: dict[str, str]
    loiter: dict[str, tuple[float, float, float]]
    fixed: dict[str, float] = field(default_factory=dict)

    @property
    def requested(self) -> tuple[str, ...]:
        return (*self.fields, *self.loiter)


PX4_PARAMS = ParamSet(PARAM_NAMES, LOITER_PARAMS)
ARDUPLANE_PARAMS = ParamSet(
    {"AIRSPEED_MIN": "v_min_mps", "AIRSPEED_MAX": "v_max_mps",
     "PTCH_LIM_MAX_DEG": "flight_path_max_deg", "CT_OMEGA_MAX": "omega_max_rps",
     "CT_THR_ACC": "thrust_accel_mps2", "CT_DRAG_K": "drag_coeff_per_m"},
    {"WP_LOITER_RAD": (10.0, 1000.0, 60.0), "AIRSPEED_CRUISE": (1.0, 100.0, 12.0)},
    {"setpoint_timeout_s": 3.0})
"""ArduPlane's names (4.5 and later: AIRSPEED_MIN/MAX, AIRSPEED_CRUISE), its defaults for the
loiter (config.h: LOITER_RADIUS_DEFAULT 60 m, AIRSPEED_CRUISE 12 m/s). GUIDED holds an external
attitude target for 3 s, hard-coded (ArduPlane/mode_guided.cpp, `< 3000` ms; there is no
parameter for it): the daemon's setpoint timeout on an ArduPlane is that, whatever the
scenario says."""
CLOUDTRACK_PARAM = "CT_THR_ACC"
"""Only the built-in SITL has it (the paper airframe's longitudinal model)."""
RETRY_S = 0.3
"""Wall time between requests for a parameter not yet answered."""
ATTEMPTS = 5
"""Requests per parameter before the scenario's value is used instead."""


@dataclass
class ParamRequests:
    fallback: VehicleConfig
    """Where a parameter the vehicle does not have comes from."""
    names: ParamSet = PX4_PARAMS
    """The autopilot's parameter names (companion.vehicle.flavour)."""
    values: dict[str, float] = field(default_factory=dict)
    """Answers so far, by parameter name."""
    answered: set[str] = field(default_factory=set)
    """The names the vehicle itself answered (the others fell back)."""
    _asked: dict[str, tuple[int, float]] = field(default_factory=dict)

    def due(self, now_s: float) -> list[str]:
        """Names to request now (never asked, or unanswered for RETRY_S); gives up on a name
        after ATTEMPTS requests."""
        out = []
        fields, loiter = self.names.fields, self.names.loiter
        for name in self.names.requested:
            if name in self.values:
                continue
            attempts, last = self._asked.get(name, (0, -float("inf")))
            if now_s - last < RETRY_S:
                continue
            if attempts >= ATTEMPTS:
                if name in fields:
                    value = float(getattr(self.fallback, fields[name]))
                    source = f"the scenario's {fields[name]}"
                else:
                    value, source = loiter[name][2], "the autopilot's default"
                logger.warning("vehicle has no parameter %s: using %s = %g", name, source, value)
                self.values[name] = value
                continue
            self._asked[name] = (attempts + 1, now_s)
            out.append(name)
        return out

    def answer(self, name: str, value: float) -> bool:
        """A PARAM_VALUE arrived; True when it was one of ours and in its key's range."""
        fields, loiter = self.names.fields, self.names.loiter
        if name in loiter:
            lo, hi, _ = loiter[name]
            if not lo <= value <= hi:  # NaN too
                logger.warning("vehicle parameter refused: %s = %r is outside [%g, %g]",
                               name, value, lo, hi)
                return False
            self.values[name] = float(value)
            self.answered.add(name)
            return True
        if name not in fields:
            return False
        try:
            self.values[name] = key_of(VehicleConfig, fields[name]).value(name, value)
        except ScenarioError as exc:
            logger.warning("vehicle parameter refused: %s", exc)
            return False
        self.answered.add(name)
        return True

    @property
    def cloudtrack_vehicle(self) -> bool:
        """The vehicle has the paper model's own parameters: it is the built-in SITL."""
        return CLOUDTRACK_PARAM in self.answered

    @property
    def complete(self) -> bool:
        return len(self.values) == len(self.names.requested)

    @property
    def loiter(self) -> tuple[float, float]:
        """(NAV_LOITER_RAD m, FW_AIRSPD_TRIM m/s) as the vehicle reports them, once `complete`."""
        radius, speed = self.names.loiter
        return self.values[radius], self.values[speed]

    def result(self) -> VehicleConfig:
        """The airframe as the vehicle reports it, once `complete` (the scenario's airframe
        choice, which is no vehicle parameter, kept)."""
        fields = self.names.fields
        reported = {fields[n]: v for n, v in self.values.items() if n in fields}
        try:
            return replace(self.fallback, **reported, **self.names.fixed)
        except ScenarioError as exc:  # each in range, together not (e.g. FW_AIRSPD_MIN >= MAX)
            logger.warning("vehicle parameters refused together: %s; flying the scenario's "
                           "[vehicle] instead", exc)
            return self.fallback
