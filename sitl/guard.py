"""Whom the vehicle obeys, and what it obeys (issue 13: "the SITL obeys anyone").

- **The companion is bound at link-up.** The companion link binds the (system id, component id,
  source address) of the first HEARTBEAT it hears (the daemon's, system k component 191, or a
  MAVSDK app's). From then on the messages that steer the vehicle (`CONTROL_MESSAGES`:
  setpoints, commands, PARAM_SET) are obeyed on that link only from the bound peer; from anyone
  else they are dropped as `forged`, so that an impostor can neither steer the vehicle nor answer
  its lockstep ticks. The vehicle always replies to its configured companion address, never to
  where a datagram came from. When the bound peer has been silent for `REBIND_AFTER_US` of sim
  time (its vehicle has failed safe long before: COM_OF_LOSS_T), the next HEARTBEAT binds again,
  so that a companion restarted elsewhere gets its vehicle back. Setpoints on the ground-station
  link are `forged` too: only the companion flies the vehicle.
- **With a signing key** the codec refuses unsigned `CONTROL_MESSAGES` even when
  `--allow-unsigned` lets other unsigned input in (PX4's and ArduPilot's "signing required").
- **Every setpoint is checked before it can reach the physics**: finite, |[p, q, r]| at most
  `RATE_BOUND_FACTOR` omega_max, throttle in 0..1; else `out_of_range`.
- **Stream commands cannot starve the companion**: SET_MESSAGE_INTERVAL acts on the link it
  came in on, and on the companion link only the bound peer is obeyed, so nobody else can slow
  down or stop the tick telemetry (ATTITUDE_QUATERNION, LOCAL_POSITION_NED, PDENS) a companion
  needs every tick; an interval is -1 (stop), 0 (default) or at least one physics step (a
  faster stream cannot be served); anything else is `out_of_range` (and DENIED).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cloudtrack.mavio.dialect import mavlink as ml
from sitl.streams import DISABLED

Address = tuple[str, int]

CONTROL_MESSAGES = frozenset({
    ml.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, ml.MAVLINK_MSG_ID_COMMAND_LONG,
    ml.MAVLINK_MSG_ID_COMMAND_INT, ml.MAVLINK_MSG_ID_PARAM_SET})
"""What steers the vehicle or its streams: only from the bound companion, only signed with a key."""
REBIND_AFTER_US = 5_000_000
"""Sim time without a word from the bound companion after which a new HEARTBEAT binds: five
missed 1 Hz companion heartbeats, ten setpoint timeouts (COM_OF_LOSS_T = 0.5 s)."""
RATE_BOUND_FACTOR = 4.0
"""A setpoint's |[p, q, r]| may be at most this many times CT_OMEGA_MAX. The model saturates at
omega_max (`clip_rates`), so a controller that asks a little beyond it is only saturating; a rate
four times the bound is not a command any controller of this airframe gives, it is garbage."""


@dataclass(frozen=True)
class Peer:
    system_id: int
    component_id: int
    address: Address


class CompanionBinding:
    """The companion link's bound peer, on sim time."""

    def __init__(self) -> None:
        self.peer: Peer | None = None
        self._last_heard_us = 0

    def hear(self, msg, address: Address, t_us: int) -> bool:
        """A message on the companion link; True when it is from the bound peer (binding it
        first when it is a HEARTBEAT and nobody is bound, or the bound peer has gone quiet)."""
        peer = Peer(msg.get_srcSystem(), msg.get_srcComponent(), address)
        if peer == self.peer:
            self._last_heard_us = t_us
            return True
        if msg.get_msgId() == ml.MAVLINK_MSG_ID_HEARTBEAT and (
                self.peer is None or t_us - self._last_heard_us > REBIND_AFTER_US):
            self.peer = peer
            self._last_heard_us = t_us
            return True
        return False


def may_control(on_companion_link: bool, bound: bool, msg_id: int) -> bool:
    """Whether a message of CONTROL_MESSAGES is obeyed: on the companion link only from the
    bound peer; on the ground-station link anything but a setpoint (commands and parameters
    are a ground station's to send, with signing only signed ones; only the companion flies)."""
    if on_companion_link:
        return bound
    return msg_id != ml.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET


def setpoint_in_bounds(rates_rps: tuple[float, float, float], throttle: float,
                       omega_max_rps: float) -> bool:
    """Finite, |[p, q, r]| <= RATE_BOUND_FACTOR omega_max, throttle in 0..1."""
    if not all(math.isfinite(v) for v in (*rates_rps, throttle)):
        return False
    return (math.sqrt(sum(v * v for v in rates_rps)) <= RATE_BOUND_FACTOR * omega_max_rps
            and 0.0 <= throttle <= 1.0)


def interval_in_range(interval_us: int, physics_step_us: int) -> bool:
    """-1 (stop), 0 (the default) or at least one physics step."""
    return interval_us in (DISABLED, 0) or interval_us >= physics_step_us
