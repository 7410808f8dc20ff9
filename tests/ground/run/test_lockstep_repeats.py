"""A lockstep mission over real MAVLink repeats bit for bit: the SITL and the daemons step on
the vehicle's clock, and what a daemon asks its vehicle for (parameters, telemetry rates,
arming, OFFBOARD) goes out on the vehicle's ticks, so neither the machine's speed nor the order
and the wall time in which the daemons start changes a single position of the ground-station
tlog."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[3]
PAPER = ROOT / "scripts" / "scenarios" / "paper.toml"
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
SIM_S = 15.0
"""Forming up: the daemons take their vehicles and the formation closes (~1.5 s in, the
wall-clock requests of before made two runs differ)."""


def positions(tlog: Path) -> dict[tuple[int, int], tuple[float, float, float]]:
    """Every vehicle's LOCAL_POSITION_NED by (system id, time_boot_ms)."""
    log = mavutil.mavlink_connection(str(tlog))
    out = {}
    while (m := log.recv_match(type="LOCAL_POSITION_NED")) is not None:
        if m.get_srcComponent() == 1:
            out[(m.get_srcSystem(), m.time_boot_ms)] = (m.x, m.y, m.z)
    return out


def fly(out: Path, port_offset: int, *extra: str) -> dict:
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "run_mission.py"), str(PAPER), "--out", str(out),
         "--duration", str(SIM_S), "--port-offset", str(port_offset), "-q", *extra],
        capture_output=True, text=True, env=ENV, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    return positions(out / "telemetry.tlog")


@pytest.mark.e2e
def test_two_lockstep_runs_started_differently_fly_the_same_positions(tmp_path):
    a = fly(tmp_path / "a", 4500)
    b = fly(tmp_path / "b", 4600, "--start-order", "3,2,1", "--start-gap", "0.5")
    assert {k for k, _ in a} == {1, 2, 3}
    assert max(t for _, t in a) >= 1000.0 * (SIM_S - 1.0)
    assert a.keys() == b.keys()
    differ = sorted(k for k in a if a[k] != b[k])
    assert not differ, f"{len(differ)} of {len(a)} differ, first at {differ[:3]}"
