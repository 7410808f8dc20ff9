"""Commands a mission script sends to the daemon (COMMAND_LONG / COMMAND_INT to component 191).

MAV_CMD_USER_1 (31010) is the hand-off: param1 is the system id of the UAV that stays at the
maximum its group converges on next (it overrides the scenario's holder policy). It is answered
with COMMAND_ACK: DENIED at once when that UAV does not fly in this UAV's group or the group
cannot hand off any more, with `result_param2` saying why (cloudtrack.wire.HandoffDeny) and a STATUSTEXT with
the reason in words; otherwise the request travels to the group's leader node on the swarm bus
and is ACCEPTED once the group's broadcast state carries it (the next tick or two), so that an
accepted hand-off survives the loss of any one daemon; DENIED (HandoffDeny.UNCONFIRMED) if it does not
get there in time. Any other command is UNSUPPORTED. With a signing key, unsigned commands
never get here (the codec refuses them).
"""

from __future__ import annotations

import logging
import math
from typing import Any

from cloudtrack.wire import HANDOFF_COMMAND, MAX_SYSTEM_ID, HandoffDeny

logger = logging.getLogger(__name__)



class CommandHandler:
    def __init__(self, mavlink: Any):
        self._m = mavlink
        self._waiting: dict[int, list[Any]] = {}
        """Hand-off commands waiting for the group to confirm them, by UAV."""

    def handle(self, cmd: Any, node: Any, t_s: float) -> list:
        """The replies to one command (COMMAND_ACK, plus a STATUSTEXT when refused)."""
        m = self._m
        if cmd.command != HANDOFF_COMMAND:
            return [self._ack(cmd, m.MAV_RESULT_UNSUPPORTED)]
        value = cmd.param1
        if not (math.isfinite(value) and value == int(value) and 1 <= value <= MAX_SYSTEM_ID):
            return self._deny(cmd, HandoffDeny.BAD_UAV, f"hand-off refused: {value!r} is not a UAV id")
        uav = int(value)
        if node is None:
            return self._deny(cmd, HandoffDeny.NOT_FLYING, "hand-off refused: not flying the laws yet")
        why = node.request_handoff(uav, t_s)
        if why is not None:
            return self._deny(cmd, HandoffDeny.REFUSED, f"hand-off refused: {why}")
        logger.info("hand-off command for UAV %d taken up; relaying it to the group", uav)
        self._waiting.setdefault(uav, []).append(cmd)
        return []

    def settle(self, handoff: tuple[int, bool] | None) -> list:
        """The answers to the commands a tick's settled hand-off request (TickOutput.handoff)
        was waiting on."""
        if handoff is None:
            return []
        uav, confirmed = handoff
        waiting = self._waiting.pop(uav, [])
        if confirmed:
            logger.info("hand-off command accepted: UAV %d is to stay at the next maximum", uav)
            return [self._ack(cmd, self._m.MAV_RESULT_ACCEPTED) for cmd in waiting]
        out = []
        for cmd in waiting:
            out += self._deny(cmd, HandoffDeny.UNCONFIRMED, f"hand-off for UAV {uav} not confirmed in time")
        return out

    def _deny(self, cmd: Any, code: HandoffDeny, text: str) -> list:
        logger.warning("%s", text)
        m = self._m
        return [self._ack(cmd, m.MAV_RESULT_DENIED, int(code)),
                m.MAVLink_statustext_message(m.MAV_SEVERITY_WARNING, text.encode()[:50])]

    def _ack(self, cmd: Any, result: int, param2: int = 0) -> Any:
        return self._m.MAVLink_command_ack_message(cmd.command, result, 0, param2,
                                                   cmd.get_srcSystem(), cmd.get_srcComponent())
