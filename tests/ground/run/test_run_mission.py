"""The mission over real MAVLink: run_mission.py starts the SITL and three daemons as processes;
a hand-off command from handoff.py picks the holder; the run is judged from its ground-station
tlog alone (LOCAL_POSITION_NED, STATUSTEXT), not from summary.json."""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from cloudtrack.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]
PAPER = ROOT / "scripts" / "scenarios" / "paper.toml"
PORT_OFFSET = 4100
"""Away from the default ports, so that a demo may run beside the suite."""
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
"""The scripts run this checkout's code, whatever the venv's editable install points at."""
SIM_S = 140.0
"""Long enough for the first hand-off (~85 s) and two orbits of the holder after it."""


def read_tlog(path: Path):
    positions: dict[int, list[tuple[float, float, float, float]]] = {}
    texts: list[tuple[int, int, str]] = []
    log = mavutil.mavlink_connection(str(path))
    while (msg := log.recv_match(type=["LOCAL_POSITION_NED", "STATUSTEXT"])) is not None:
        if msg.get_type() == "LOCAL_POSITION_NED" and msg.get_srcComponent() == 1:
            positions.setdefault(msg.get_srcSystem(), []).append(
                (msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z))
        elif msg.get_type() == "STATUSTEXT":
            texts.append((msg.get_srcSystem(), msg.get_srcComponent(), msg.text))
    return {k: np.array(v) for k, v in positions.items()}, texts


def handoff(uav: int, deadline_s: float) -> subprocess.CompletedProcess:
    """handoff.py until the daemons fly the laws (they refuse before) or the deadline."""
    while True:
        done = subprocess.run([sys.executable, str(ROOT / "scripts" / "handoff.py"), str(uav),
                               "--port-offset", str(PORT_OFFSET), "--timeout", "2"],
                              capture_output=True, text=True, env=ENV)
        if done.returncode == 0 or time.monotonic() > deadline_s:
            return done
        time.sleep(0.5)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper-run")
    mission = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "run_mission.py"), str(PAPER), "--out", str(out),
         "--duration", str(SIM_S), "--port-offset", str(PORT_OFFSET), "-q"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV)
    ack = handoff(2, time.monotonic() + 30.0)
    try:
        output, _ = mission.communicate(timeout=240)
    finally:  # SIGTERM: run_mission stops its processes (which also die with it if it dies)
        mission.terminate()
        mission.wait(10)
    assert mission.returncode == 0, output
    return out, ack, output


@pytest.mark.e2e
def test_run_leaves_tlog_summary_and_plots(run):
    out, _, output = run
    for name in ("telemetry.tlog", "summary.json", "trajectories.png", "separation.png"):
        assert (out / name).stat().st_size > 0, output


@pytest.mark.e2e
def test_handoff_command_is_acknowledged_and_obeyed(run):
    out, ack, _ = run
    assert ack.returncode == 0, ack.stderr
    positions, texts = read_tlog(out / "telemetry.tlog")
    holds = [t for sysid, comp, t in texts if comp == 191 and t.startswith("ct:hold")]
    assert {h.split()[1] for h in holds} == {"2"}, texts  # UAV 2 holds (its copies against loss), not the policy's UAV 3
    # UAV 2 circles the first maximum (0, -200) at r_d in the wind frame, from the tlog alone
    sc = load_scenario(PAPER)
    t, xyz = positions[2][:, 0], positions[2][:, 1:]
    pos_w = xyz - t[:, None] * sc.wind.velocity_ned_mps
    last = t > SIM_S - 25.0
    radius = np.hypot(*(pos_w[last, :2] - [0.0, -200.0]).T)
    r_d = sc.guidance.holding_radius_m
    assert last.sum() > 100
    assert abs(radius.mean() - r_d) < 0.05 * r_d and radius.std() < 0.05 * r_d, radius


@pytest.mark.e2e
def test_no_pair_closer_than_10_m(run):
    out, _, _ = run
    positions, _ = read_tlog(out / "telemetry.tlog")
    assert sorted(positions) == [1, 2, 3]
    t0 = max(p[0, 0] for p in positions.values())
    t1 = min(p[-1, 0] for p in positions.values())
    grid = np.arange(t0, t1, 0.1)
    p = np.stack([np.stack([np.interp(grid, v[:, 0], v[:, i]) for i in (1, 2, 3)], -1)
                  for v in positions.values()])
    d = [np.linalg.norm(p[i] - p[j], axis=-1).min() for i in range(3) for j in range(i + 1, 3)]
    assert min(d) >= 10.0, d
    assert t1 >= SIM_S - 1.0
