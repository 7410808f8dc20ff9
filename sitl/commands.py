"""COMMAND_LONG and COMMAND_INT: each is answered with one COMMAND_ACK.

Supported: MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE (PX4 custom modes OFFBOARD and
AUTO.LOITER), MAV_CMD_REQUEST_MESSAGE and MAV_CMD_SET_MESSAGE_INTERVAL; anything else is
MAV_RESULT_UNSUPPORTED. A parameter that is not a finite number in range is MAV_RESULT_DENIED.
"""

from __future__ import annotations

import math
from typing import Callable, Protocol

from cloudtrack.mavio import px4
from cloudtrack.mavio.dialect import mavlink as ml
from sitl.modes import CommandRefused, Mode
from sitl.routing import Link

class CommandTarget(Protocol):
    """What the command handlers act on (the vehicle endpoint)."""

    def arm(self, armed: bool) -> None: ...
    def set_mode(self, mode: Mode, t_us: int) -> None: ...
    def request_message(self, msg_id: int, link: Link) -> bool: ...
    def set_message_interval(self, msg_id: int, interval_us: int, link: Link,
                             t_us: int) -> bool: ...


def _integer(x: float, lo: int, hi: int) -> int | None:
    if not math.isfinite(x) or x != int(x) or not lo <= x <= hi:
        return None
    return int(x)


def _arm_disarm(v: CommandTarget, p: tuple[float, ...], link: Link, t_us: int) -> int:
    arm = _integer(p[0], 0, 1)
    if arm is None:
        return ml.MAV_RESULT_DENIED
    v.arm(bool(arm))
    return ml.MAV_RESULT_ACCEPTED


_MODES = {px4.OFFBOARD: Mode.OFFBOARD, px4.AUTO_LOITER: Mode.HOLD}


def _set_mode(v: CommandTarget, p: tuple[float, ...], link: Link, t_us: int) -> int:
    base, main, sub = _integer(p[0], 0, 255), _integer(p[1], 0, 255), _integer(p[2], 0, 255)
    if base is None or main is None or sub is None:
        return ml.MAV_RESULT_DENIED
    if not base & ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return ml.MAV_RESULT_DENIED
    mode = _MODES.get(px4.custom_mode(main, sub))
    if mode is None:
        return ml.MAV_RESULT_DENIED
    try:
        v.set_mode(mode, t_us)
    except CommandRefused as exc:
        return exc.result
    return ml.MAV_RESULT_ACCEPTED


def _request_message(v: CommandTarget, p: tuple[float, ...], link: Link, t_us: int) -> int:
    msg_id = _integer(p[0], 0, 0xFFFFFF)
    if msg_id is None or not v.request_message(msg_id, link):
        return ml.MAV_RESULT_DENIED
    return ml.MAV_RESULT_ACCEPTED


def _set_message_interval(v: CommandTarget, p: tuple[float, ...], link: Link, t_us: int) -> int:
    msg_id = _integer(p[0], 0, 0xFFFFFF)
    interval = _integer(p[1], -1, 2**31 - 1)
    if msg_id is None or interval is None:
        return ml.MAV_RESULT_DENIED
    if not v.set_message_interval(msg_id, interval, link, t_us):
        return ml.MAV_RESULT_DENIED
    return ml.MAV_RESULT_ACCEPTED


HANDLERS: dict[int, Callable[[CommandTarget, tuple[float, ...], Link, int], int]] = {
    ml.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    ml.MAV_CMD_DO_SET_MODE: _set_mode,
    ml.MAV_CMD_REQUEST_MESSAGE: _request_message,
    ml.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
}


def params_of(msg) -> tuple[float, ...]:
    """param1..param7 of a COMMAND_LONG, or of a COMMAND_INT (x, y as given, z as param7)."""
    if msg.get_msgId() == ml.MAVLINK_MSG_ID_COMMAND_INT:
        return (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
    return (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)


def execute(v: CommandTarget, msg, link: Link, t_us: int) -> int:
    """Run a COMMAND_LONG / COMMAND_INT and return the MAV_RESULT to acknowledge."""
    handler = HANDLERS.get(msg.command)
    if handler is None:
        return ml.MAV_RESULT_UNSUPPORTED
    return handler(v, params_of(msg), link, t_us)
