"""The offline simulation and the daemons' nodes run one mission orchestration
(companion.control.orchestration): flown on the same scenario, in one process each, they make
the same decisions in the same order (who holds, which group splits, formed before converged).
The nodes start a second later (their leader node listens for a running mission first) and fly
on the bus's one-tick-old states, so the times differ, not the decisions."""

import re

import pytest

from cloudtrack.scenario import load_scenario
from ground.offline.simulation import simulate
from tests.companion.harness import Swarm

TRIO = load_scenario("tests/companion/scenarios/trio.toml").with_duration(50.0)
"""Three UAVs converge on one patch and hand off (UAV 3 stays) by 50 s."""
EVENT = re.compile(r"^t=([0-9.]+) s (.*)$")
"""A mission event in a node's log."""


def decision(text: str) -> str:
    """A mission event's text without where and how precisely: "group 0 converged on a
    maximum", "hand-off: UAV 3 stays", "UAV 3 holds the maximum"."""
    return re.sub(r" at \(.*| \(.*", "", text)


@pytest.mark.slow
def test_nodes_and_offline_make_the_same_mission_decisions():
    offline = simulate(TRIO)
    swarm = Swarm(TRIO)
    swarm.run_until(TRIO.run.duration_s)
    leader_log = [l for o in swarm.outputs[1] for l in o.log]
    node_events = [EVENT.match(l).group(2) for l in leader_log if EVENT.match(l)]
    # the same events, naming the same groups and UAVs (positions, headings and times aside)
    assert [decision(t) for t in node_events] == [decision(e.text) for e in offline.events]
    assert [e.kind for e in offline.events] == ["gradient_acquired", "converged", "handoff", "hold"]
    assert [h.uav for h in offline.record.holders] == [3]
    assert swarm.nodes[3].group.members == (3,) and swarm.nodes[1].group.members == (1, 2)
    # formed, by the one rule, before the mission converged, on both sides
    formed_node = next(float(l.split("= ")[1].split()[0]) for l in leader_log if l.startswith("formation formed"))
    converged_node = next(float(EVENT.match(l).group(1)) for l in leader_log if "converged" in l)
    converged_offline = next(e.t_s for e in offline.events if e.kind == "converged")
    assert formed_node < converged_node and offline.record.converged_t_s < converged_offline
