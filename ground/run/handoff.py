"""Tell a running swarm which UAV stays at the maximum its group converges on next.

A COMMAND_LONG (MAV_CMD_USER_1, param1 = the UAV that stays) from the ground station's system
id 255 to a daemon (component 191), sent through that UAV's vehicle as on a real aircraft: the
vehicle routes it to its companion and the COMMAND_ACK back (DESIGN.md, "The wire").
Retransmitted as the MAVLink command protocol does (confirmation counts up) until the ACK.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from dataclasses import dataclass

from cloudtrack.mavio.codec import MavCodec, SigningConfig, signing_timestamp
from cloudtrack.mavio.dialect import mavlink
from cloudtrack.mavio.udp import MavUdpEndpoint
from cloudtrack.wire import (COMPANION_COMPONENT, GCS_COMPONENT_ID, GCS_SYSTEM_ID, HANDOFF_COMMAND,
                            VEHICLE_GCS_PORT_BASE, HandoffDeny)



class HandoffError(RuntimeError):
    """The hand-off was refused (`answered` True) or not answered."""

    def __init__(self, message: str, answered: bool):
        super().__init__(message)
        self.answered = answered


@dataclass(frozen=True)
class HandoffResult:
    uav: int
    via: int
    attempts: int


async def request_handoff(uav: int, via: int, host: str, port: int, *, timeout_s: float = 5.0,
                          retry_s: float = 1.0, signing: SigningConfig | None = None) -> HandoffResult:
    """Send the hand-off for `uav` to the daemon of UAV `via` at host:port; raises HandoffError."""
    codec = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, signing=signing)
    answer: asyncio.Future = asyncio.get_running_loop().create_future()
    texts: list[str] = []

    def on_messages(msgs, _addr) -> None:
        for msg in msgs:
            if msg.get_srcSystem() != via or msg.get_srcComponent() != COMPANION_COMPONENT:
                continue
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace"))
            elif msg.get_type() == "COMMAND_ACK" and msg.command == HANDOFF_COMMAND and not answer.done():
                answer.set_result(msg)

    endpoint = await MavUdpEndpoint.open(codec, on_messages, local=("0.0.0.0", 0), remote=(host, port))
    attempts = 0
    try:
        async with asyncio.timeout(timeout_s):
            while True:
                endpoint.send(mavlink.MAVLink_command_long_message(
                    via, COMPANION_COMPONENT, HANDOFF_COMMAND, attempts, float(uav), 0, 0, 0, 0, 0, 0))
                attempts += 1
                done, _ = await asyncio.wait({answer}, timeout=retry_s)
                if not done:
                    continue
                ack = answer.result()
                if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    answer = asyncio.get_running_loop().create_future()
                    continue
                break
    except TimeoutError:
        raise HandoffError(f"no COMMAND_ACK from UAV {via}'s daemon at {host}:{port} within "
                           f"{timeout_s:g} s ({attempts} attempts): is the swarm running?", answered=False) from None
    finally:
        endpoint.close()
    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        result = mavlink.enums["MAV_RESULT"][ack.result].name if ack.result in mavlink.enums["MAV_RESULT"] else ack.result
        why = HandoffDeny(ack.result_param2).reason if ack.result_param2 in HandoffDeny._value2member_map_ else ""
        said = f'; it said "{texts[-1].strip()}"' if texts else ""
        raise HandoffError(f"UAV {via}'s daemon answered {result}" + (f": {why}" if why else "") + said,
                           answered=True)
    return HandoffResult(uav, via, attempts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="handoff.py",
        description="Tell a running swarm which UAV stays at the maximum its group converges on "
        "next (it overrides the scenario's holder policy). Sends MAV_CMD_USER_1 (param1 = UAV) to "
        "a daemon through its vehicle's ground-station link and waits for the COMMAND_ACK. Exit "
        "status: 0 accepted, 1 refused, 2 no answer.",
    )
    ap.add_argument("uav", type=int, help="system id of the UAV that is to stay (1..N)")
    ap.add_argument("--via", type=int, metavar="K",
                    help="send through UAV K's vehicle to K's daemon (default: the UAV itself)")
    ap.add_argument("--host", default="127.0.0.1", help="the vehicle's address (default %(default)s)")
    ap.add_argument("--port", type=int, metavar="P",
                    help=f"the vehicle's ground-station port (default: the SITL's {VEHICLE_GCS_PORT_BASE}+K-1 "
                    "plus --port-offset)")
    ap.add_argument("--port-offset", type=int, default=0, metavar="N",
                    help="the --port-offset the swarm was started with (run_mission.py)")
    ap.add_argument("--timeout", type=float, default=5.0, metavar="S",
                    help="give up after S seconds without an answer (default %(default)g)")
    ap.add_argument("--signing-key", metavar="HEX",
                    help="MAVLink 2 signing key, 64 hex digits, when the swarm signs")
    args = ap.parse_args(argv)
    if not 1 <= args.uav <= 255:
        ap.error(f"uav must be a system id 1..255, got {args.uav}")
    via = args.via if args.via is not None else args.uav
    port = args.port if args.port is not None else VEHICLE_GCS_PORT_BASE + via - 1 + args.port_offset
    if not 0 < port < 65536:
        ap.error(f"port {port} is out of range")
    if not args.timeout > 0:
        ap.error("--timeout must be > 0")
    signing = None
    if args.signing_key is not None:
        try:
            key = bytes.fromhex(args.signing_key)
            if len(key) != 32:
                raise ValueError
        except ValueError:
            ap.error("--signing-key must be 64 hex digits (32 bytes)")
        # the MAVLink spec's timestamp: from the wall clock, or the swarm refuses it as a
        # stream more than a minute old
        signing = SigningConfig(key, initial_timestamp=signing_timestamp(time.time()),
                                clock_unix_s=time.time)
    try:
        result = asyncio.run(request_handoff(args.uav, via, args.host, port, timeout_s=args.timeout,
                                             signing=signing))
    except HandoffError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1 if exc.answered else 2
    print(f"accepted: UAV {result.uav} stays at the next maximum its group converges on "
          f"(via UAV {result.via}'s daemon, {result.attempts} attempt(s))")
    return 0
