"""`scripts/handoff.py --signing-key` against a signed swarm (a daemon and the SITL, both with
the key): the signed hand-off is answered ACCEPTED, an unsigned one is refused unanswered (the
vehicle and the daemon drop it as `unsigned`), as on an aircraft with signing required."""

import asyncio

import pytest

from cloudtrack.mavio import px4
from ground.run.handoff import HandoffError, main, request_handoff
from tests.companion.processes import (LISTENING, GroundStation, Ports, companion, free_port_block,
                                       sitl)

SCENARIO = "tests/companion/scenarios/single.toml"
KEY_HEX = bytes(range(7, 39)).hex()


@pytest.mark.e2e
def test_a_signed_handoff_is_accepted_by_a_signed_swarm_and_an_unsigned_one_refused(tmp_path, capsys):
    ports = Ports(1)
    gcs_local = free_port_block(1)
    gcs = GroundStation(ports.gcs)
    daemon = companion(SCENARIO, ports, 1, tmp_path / "companion.log", "--signing-key", KEY_HEX)
    daemon.wait_for_log(LISTENING)
    vehicle = sitl(SCENARIO, ports, tmp_path / "sitl.log", 70.0, "--signing-key", KEY_HEX,
                   "--gcs-local-port-base", str(gcs_local))
    try:
        # Given a signed swarm flying (the ground station reads its signed telemetry)
        gcs.mav.signing.secret_key = bytes.fromhex(KEY_HEX)
        gcs.wait_for(lambda: gcs.mode(1) == px4.MainMode.OFFBOARD, 20, "offboard")
        # When a hand-off is signed by scripts/handoff.py (at once: before the lone UAV holds
        # and a hand-off can no longer be taken), it is accepted
        status = main(["1", "--port", str(gcs_local), "--signing-key", KEY_HEX, "--timeout", "10"])
        assert status == 0, capsys.readouterr().err
        assert "accepted: UAV 1 stays" in capsys.readouterr().out
        # And one that goes out unsigned is never answered
        with pytest.raises(HandoffError, match="no COMMAND_ACK") as unsigned:
            asyncio.run(request_handoff(1, 1, "127.0.0.1", gcs_local, timeout_s=2.0, retry_s=0.5))
        assert not unsigned.value.answered
    finally:
        daemon.stop()
        vehicle.stop()
        gcs.close()
