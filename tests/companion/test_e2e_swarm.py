"""Three companion daemons and the SITL: the formation forms, survives losing a daemon (its
vehicle fails safe, the others fly on, a member takes over as leader node), takes the daemon
back when it restarts, and obeys a mission script's hand-off command."""

import signal
from pathlib import Path

import pytest

from cloudtrack.mavio import px4
from cloudtrack.wire import HANDOFF_COMMAND
from tests.companion.processes import BusListener, LISTENING, GroundStation, Ports, companion, sitl

TRIO = Path("tests/companion/scenarios/trio.toml")
# The hold must come after the killed daemon is back in its slot, and the SITL runs free while a
# companion is absent: how much sim time a restart costs depends on the machine (about 20 s here,
# more on a loaded CI runner). 40 s of convergence before the hold leaves room for that.
CONVERGE_TIME_S = 40.0


def trio_scenario(tmp_path: Path) -> str:
    text = TRIO.read_text()
    assert "converge_time = 10.0" in text
    path = tmp_path / "trio.toml"
    path.write_text(text.replace("converge_time = 10.0", f"converge_time = {CONVERGE_TIME_S}"))
    return str(path)


@pytest.mark.e2e
def test_formation_forms_survives_a_dead_daemon_takes_it_back_and_obeys_a_handoff(tmp_path):
    scenario = trio_scenario(tmp_path)
    ports = Ports(3)
    gcs = GroundStation(ports.gcs)
    bus = BusListener(ports.bus_listener)
    daemons = {k: companion(scenario, ports, k, tmp_path / f"companion{k}.log") for k in (1, 2, 3)}
    for d in daemons.values():
        d.wait_for_log(LISTENING)
    vehicle = sitl(scenario, ports, tmp_path / "sitl.log", 200.0)

    def wait(condition, timeout_s, what):
        def check():
            bus.poll()
            return condition()
        return gcs.wait_for(check, timeout_s, what)

    try:
        wait(lambda: all(gcs.mode(k) == px4.MainMode.OFFBOARD for k in (1, 2, 3)), 20, "offboard")
        wait(lambda: gcs.text_starting("ct:formed"), 20, "the formation formed")

        leader = wait(lambda: next((k for k, m in bus.members.items() if m.leader_node), None),
                      5, "a leader node")
        others = [k for k in (1, 2, 3) if k != leader]
        holder = 2 if leader != 2 else 1  # not the policy's UAV 3: the command decides
        gcs.command_companion(others[0], HANDOFF_COMMAND, float(holder))
        ack = wait(lambda: next((a for a in gcs.acks if a.command == HANDOFF_COMMAND), None), 5, "ack")
        assert ack.result == 0 and ack.target_system == 255  # MAV_RESULT_ACCEPTED, to us

        daemons[leader].signal(signal.SIGKILL)  # the leader node dies
        t_kill = gcs.t_s
        wait(lambda: gcs.mode(leader) == px4.MainMode.AUTO, 10, "its vehicle in the failsafe loiter")
        wait(lambda: all(bus.members[k].time_boot_ms > 1000 * (t_kill + 3.0) for k in others), 10,
             "the others flying on")
        assert all(gcs.mode(k) == px4.MainMode.OFFBOARD for k in others)
        assert [k for k in others if bus.members[k].leader_node] == [others[0]], \
            "the lowest member alive took over"

        daemons[leader] = companion(scenario, ports, leader, tmp_path / "restarted.log")
        wait(lambda: gcs.mode(leader) == px4.MainMode.OFFBOARD, 20, "the vehicle back in offboard")
        wait(lambda: gcs.text_starting("ct:hold ") or (
                 bus.members[leader].time_boot_ms > 1000 * (t_kill + 3.0)
                 and bus.members[leader].group_id == 0 and bus.members[leader].formation_error_m < 5.0),
             30, "the restarted UAV back in its formation slot")
        assert not gcs.text_starting("ct:hold "), \
            f"the group held before the restarted UAV was back (sim time {gcs.t_s:.1f} s): " \
            "the restart took longer than CONVERGE_TIME_S leaves room for"
        assert bus.members[others[0]].leader_node and not bus.members[leader].leader_node

        hold = wait(lambda: gcs.text_starting("ct:hold "), 40, "the hand-off")
        assert hold.startswith(f"ct:hold {holder} "), hold
    finally:
        for d in daemons.values():
            d.stop()
        vehicle.stop()
        gcs.close()
    assert f"taking over group 0: node {leader} silent" in daemons[others[0]].log()
    assert f"neighbour {leader}: stale" in daemons[others[1]].log()
