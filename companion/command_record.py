"""Why the daemon commands what it commands: one record per tick of the chain from Eq. (40) to
the setpoint (`--record FILE`, off by default), as JSON lines.

A tick's command is Eq. (40)'s nominal acceleration a_nom, changed by the roundabout rule
(companion.control.safety.roundabout) and by the safety filter, then made body rates by
Eq. (34) with the vehicle's limits (companion.control.allocation) and by the encoder. A flight
of a real autopilot is read afterwards for which of those terms asked what: each record has
every stage's output beside the vehicle's state it was computed for (airspeed V and the
flight path gamma of Eq. (34)'s velocity frame, the body's roll and pitch, the altitude).

Built by the node in the second half of a tick (after the setpoint is out) and only when asked:
the tick's own path does not change. Pure, no I/O: the daemon's shell writes the line.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

import numpy as np

from cloudtrack.geometry import euler_rpy_from_R
from companion.control.frames import flight_path_angle
from companion.control.tick import FollowerCommand
from companion.vehicle.telemetry import VehicleSample


def _vec(a: np.ndarray) -> tuple[float, float, float]:
    return tuple(float(x) for x in np.asarray(a, dtype=float).reshape(3))


@dataclass(frozen=True)
class CommandRecord:
    t_s: float
    """Mission time of the tick, s."""
    pos_ned_m: tuple[float, float, float]
    airspeed_mps: float
    """V of Eq. (34): |v - w|."""
    gamma_rad: float
    """Flight path of Eq. (34)'s velocity frame, positive climbing."""
    roll_rad: float
    pitch_rad: float
    """The body's attitude (Z-Y-X Euler angles) at the tick."""
    a_nominal_ned_mps2: tuple[float, float, float]
    """Eq. (40)."""
    a_routed_ned_mps2: tuple[float, float, float]
    """After the wider turn and the roundabout rule (equal to Eq. 40's where neither applies)."""
    a_filtered_ned_mps2: tuple[float, float, float]
    """After the safety filter: what Eq. (34) was given."""
    filter_active: bool
    unsafe: bool
    vdot_mps2: float
    q_v_rps: float
    r_v_rps: float
    """Eq. (34) with the limits: the velocity frame's [Vdot, q, r]."""
    a_allocated_ned_mps2: tuple[float, float, float]
    """What that [Vdot, q, r] asks of the vehicle (Eq. 32): a_filtered less the limits."""
    body_rates_rps: tuple[float, float, float]
    """The encoder's body rates [p, q, r]: the setpoint."""
    throttle: float

    @classmethod
    def of(cls, sample: VehicleSample, cmd: FollowerCommand, rates_rps: np.ndarray,
           throttle: float) -> "CommandRecord":
        """The record of a tick's command `cmd` (one follower) for `sample`, and the setpoint
        (rates, throttle) sent for it."""
        R_v = cmd.own.R_vn[0]
        roll, pitch, _ = euler_rpy_from_R(sample.R_vn).tolist()
        safety = cmd.safety
        _, q, r = cmd.body.rates_rps[0].tolist()
        return cls(
            t_s=sample.t_s, pos_ned_m=_vec(sample.pos_ned_m),
            airspeed_mps=float(cmd.own.speed_mps[0]), gamma_rad=float(flight_path_angle(R_v)),
            roll_rad=roll, pitch_rad=pitch,
            a_nominal_ned_mps2=_vec(cmd.acc_nominal_ned_mps2[0]),
            a_routed_ned_mps2=_vec(cmd.acc_routed_ned_mps2[0]),
            a_filtered_ned_mps2=_vec(cmd.acc_ned_mps2[0]),
            filter_active=safety is not None and bool(safety.active[0]),
            unsafe=safety is not None and bool(safety.unsafe[0]),
            vdot_mps2=float(cmd.body.vdot_mps2[0]), q_v_rps=q, r_v_rps=r,
            a_allocated_ned_mps2=_vec(cmd.acc_achieved_ned_mps2[0]),
            body_rates_rps=_vec(rates_rps), throttle=float(throttle))

    def json_line(self) -> str:
        """One line of JSON (no NaN: JSON has none; a non-finite value is null)."""
        return json.dumps({k: _finite(v) for k, v in asdict(self).items()}, allow_nan=False)

    @classmethod
    def from_json_line(cls, line: str) -> "CommandRecord":
        d = json.loads(line)
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def _finite(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, tuple):
        return [_finite(x) for x in v]
    return v
