"""A signed daemon process with `--signing-state` refuses, after a restart, a signed command
captured before it (the MAVLink spec's "Timestamp handling"), while a fresh signed command is
answered. The vehicle is a raw pymavlink peer on real UDP that signs with the key and forwards
the ground station's frames as they are, as an autopilot routes them to its companion."""

import signal
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio.codec import signing_timestamp
from cloudtrack.wire import HANDOFF_COMMAND
from tests.companion.peers import RawPeer, heartbeat_from_vehicle
from tests.companion.processes import LISTENING, Ports, companion

SCENARIO = "tests/companion/scenarios/single.toml"
KEY_HEX = bytes(range(3, 35)).hex()
PROBE_COMMAND = mavlink.MAV_CMD_REQUEST_MESSAGE
"""A command the daemon answers UNSUPPORTED: its ACK marks where the answers so far end."""


def signer(system_id: int, component_id: int, link_id: int):
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.signing.secret_key = bytes.fromhex(KEY_HEX)
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp(time.time())
    return mav


def acks_until_probe(vehicle: RawPeer, daemon_addr, timeout_s: float = 10.0) -> list[int]:
    """Send the probe command, signed now, and collect the commands acknowledged up to its ACK."""
    vehicle.sock.sendto(mavlink.MAVLink_command_long_message(
        1, 191, PROBE_COMMAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(signer(255, 190, 4)), daemon_addr)
    acked = []
    t_end = time.monotonic() + timeout_s
    while PROBE_COMMAND not in acked:
        assert time.monotonic() < t_end, f"no ACK of the probe; acknowledged {acked}"
        vehicle.sock.sendto(heartbeat_from_vehicle().pack(vehicle.mav), daemon_addr)
        acked += [m.command for m in vehicle.poll() if m.get_type() == "COMMAND_ACK"]
        time.sleep(0.02)
    return acked


@pytest.mark.e2e
def test_a_daemon_restarted_from_its_signing_state_refuses_a_replayed_signed_command(tmp_path):
    ports = Ports(1)
    daemon_addr = ("127.0.0.1", ports.companion)
    args = ("--signing-key", KEY_HEX, "--signing-state", str(tmp_path / "signing.json"))
    vehicle = RawPeer(1, 1)
    vehicle.mav.signing.secret_key = bytes.fromhex(KEY_HEX)
    vehicle.mav.signing.sign_outgoing = True
    vehicle.mav.signing.timestamp = signing_timestamp(time.time())
    daemon = companion(SCENARIO, ports, 1, tmp_path / "first.log", *args)
    try:
        # Given a signed daemon that answered a signed hand-off, and a capture of that hand-off
        daemon.wait_for_log(LISTENING)
        capture = mavlink.MAVLink_command_long_message(
            1, 191, HANDOFF_COMMAND, 0, 1, 0, 0, 0, 0, 0, 0).pack(signer(255, 190, 3))
        vehicle.sock.sendto(heartbeat_from_vehicle().pack(vehicle.mav), daemon_addr)
        vehicle.sock.sendto(capture, daemon_addr)
        assert HANDOFF_COMMAND in acks_until_probe(vehicle, daemon_addr)
        # When the daemon is restarted (SIGTERM, then the same command line) and hears it again
        daemon.signal(signal.SIGTERM)
        assert daemon.wait(10) == 0
        daemon.stop()
        daemon = companion(SCENARIO, ports, 1, tmp_path / "second.log", *args)
        daemon.wait_for_log(LISTENING)
        vehicle.sock.sendto(heartbeat_from_vehicle().pack(vehicle.mav), daemon_addr)
        vehicle.sock.sendto(capture, daemon_addr)
        # Then the replay goes unanswered, while a fresh signed command after it is answered
        assert acks_until_probe(vehicle, daemon_addr) == [PROBE_COMMAND]
    finally:
        daemon.stop()
        vehicle.close()
