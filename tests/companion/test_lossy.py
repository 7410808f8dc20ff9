"""The swarm over a lossy network, in one process (tests/companion/lossy): three daemons' cores
and the SITL's fleet exchange their real datagrams with 20 % of them lost and the rest delayed
50 +- 10 ms on every link (vehicle links both ways, the bus, the ground station), seeded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitl.modes import Mode
from tests.companion.lossy import LossyNet, LossySwarm, realtime

TRIO = Path("tests/companion/scenarios/trio.toml")
SEPARATION_FLOOR_M = 10.0
"""r_a of the scenario: no pair closer (the acceptance of issue 13)."""


def lossy(seed: int) -> LossyNet:
    return LossyNet(seed, loss=0.2, delay_s=0.05, jitter_s=0.01)


def test_under_20_percent_loss_the_mission_starts_and_flies_apart_with_finite_setpoints(tmp_path):
    swarm = LossySwarm(realtime(TRIO, tmp_path), lossy(1), start_s={1: 0.5, 2: 0.0, 3: 0.2})
    swarm.run_until(12.0)
    assert swarm.net.lost > 0.15 * swarm.net.sent
    assert all(c.supervisor.stage.name == "OFFBOARD" for c in swarm.cores.values())
    leaders = [k for k, c in swarm.cores.items() if c.node is not None and c.node.leading is not None]
    assert leaders == [1], "UAV 1 leads though its daemon came up last"
    # a lost telemetry datagram is a tick not answered: about 80 % of them are
    assert swarm.nonfinite_setpoints == 0 and swarm.setpoints > 0.7 * 3 * 11.5 * 25
    assert swarm.min_separation_m > SEPARATION_FLOOR_M


@pytest.mark.slow
def test_under_loss_the_ground_station_gets_the_hold_and_start_order_does_not_change_the_holder(tmp_path):
    holds = []
    for start in ({1: 0.0, 2: 0.5, 3: 0.5}, {1: 0.5, 2: 0.0, 3: 0.2}):
        swarm = LossySwarm(realtime(TRIO, tmp_path), lossy(2), start_s=start)
        swarm.run_until(55.0)
        assert swarm.nonfinite_setpoints == 0 and swarm.min_separation_m > SEPARATION_FLOOR_M
        assert swarm.formed_t_s is not None, "the ground station has the formed event"
        holds.append(sorted(swarm.holds))
    assert holds[0] == holds[1] == [3], "UAV 3 holds (policy last) whichever daemon came up first"


@pytest.mark.slow
def test_a_follower_killed_mid_mission_is_never_named_holder_and_its_loiter_is_kept_clear(tmp_path):
    swarm = LossySwarm(realtime(TRIO, tmp_path), lossy(3), kill_s={3: 20.0})
    swarm.run_until(80.0)  # converged at 45 s, split at 73.8 s (the release heading)
    vehicle = swarm.fleet.by_system_id[3]
    assert vehicle.modes.mode is not Mode.OFFBOARD, "its vehicle failed safe into its own loiter"
    assert sorted(swarm.holds) == [2], "the last member present holds, not the dead UAV 3"
    assert swarm.min_to_dead_m > SEPARATION_FLOOR_M, "its loiter is kept clear"


def test_mission_time_from_an_agreed_epoch_flies_the_built_in_sitl_bit_for_bit_as_before(tmp_path):
    """The vehicles' SYSTEM_TIME maps their boot onto the epoch the SITL and every daemon were
    given (as run_mission gives them): mission time is sim time, the run unchanged."""
    scenario = realtime(TRIO, tmp_path)
    runs = []
    for epoch in (None, 1_800_000_000.0):
        swarm = LossySwarm(scenario, LossyNet(1), mission_epoch_s=epoch)
        track = []
        for i in range(1, 251):
            swarm.run_until(0.04 * i)
            track.append(swarm.fleet.state.pos_ned_m.copy())
        assert all(c.feed.mission_clock.offset_ms == 0 for c in swarm.cores.values())
        runs.append(np.array(track))
    assert np.abs(runs[0][-1] - runs[0][0]).max() > 100.0, "they flew"
    assert np.array_equal(runs[0], runs[1])
