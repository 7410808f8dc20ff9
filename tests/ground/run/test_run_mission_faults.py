"""run_mission.py on a bad radio link, under attack and with a crash, all in one signed run: a
seeded relay in every link (each vehicle and its daemon, the bus, the ground station) loses
datagrams each way, an attacker floods every port with garbage and hostile MAVLink (forged
setpoints, mode and disarm commands among it), the daemons start in another order, one is
killed with SIGKILL mid-run; the run completes, its tlog shows the killed UAV's vehicle failing
safe while the other flies on in OFFBOARD (no forged command obeyed), and the SITL counted the
unsigned input it refused. Bad fault options are refused."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from cloudtrack.mavio import px4
from ground.run.mission import main

ROOT = Path(__file__).resolve().parents[3]
DUO = ROOT / "tests" / "companion" / "scenarios" / "duo.toml"
PORT_OFFSET = 4300
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
KEY_HEX = bytes(range(100, 132)).hex()
KILL_AT_S = 12.0
SIM_S = 20.0


def modes(tlog: Path) -> dict[int, list[tuple[float, int]]]:
    """Per vehicle, (sim time, PX4 main mode) of each of its heartbeats."""
    out: dict[int, list[tuple[float, int]]] = {}
    t_s = 0.0
    log = mavutil.mavlink_connection(str(tlog))
    while (msg := log.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED"])) is not None:
        if msg.get_srcComponent() != 1:
            continue
        if msg.get_type() == "LOCAL_POSITION_NED":
            t_s = max(t_s, msg.time_boot_ms / 1000.0)
        else:
            out.setdefault(msg.get_srcSystem(), []).append(
                (t_s, px4.split_custom_mode(msg.custom_mode)[0]))
    return out


@pytest.mark.e2e
def test_a_lossy_run_in_reverse_start_order_survives_a_killed_daemon(tmp_path):
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "run_mission.py"), str(DUO), "--out", str(tmp_path),
         "--clock", "lockstep", "--duration", str(SIM_S), "--port-offset", str(PORT_OFFSET),
         "--loss", "0.05", "--delay", "2", "--jitter", "1", "--start-order", "2,1",
         "--kill", f"2@{KILL_AT_S}", "--hostile", "100", "--signing-key", KEY_HEX],
        capture_output=True, text=True, env=ENV, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"killed UAV 2's daemon (SIGKILL) at sim time" in done.stderr
    words = next(line for line in done.stderr.splitlines() if line.startswith("links:")).split()
    lost, total = int(words[1]), int(words[3])  # "links: L of T datagrams lost (P %)"
    assert 0.03 * total < lost < 0.07 * total, "5 % of every link's datagrams were lost"
    words = next(line for line in done.stderr.splitlines() if line.startswith("hostile:")).split()
    assert int(words[1]) > 0 and words[4:6] == ["8", "ports,"] and int(words[8]) > 0
    sitl_log = (tmp_path / "logs" / "sitl.log").read_text()
    assert "unsigned=" in sitl_log and "forged" not in sitl_log.split("Dropped")[0]
    assert (tmp_path / "summary.json").exists()
    seen = modes(tmp_path / "telemetry.tlog")
    offboard = px4.MainMode.OFFBOARD
    # Both vehicles flew OFFBOARD through the lossy links; only the killed one's left it, after
    # the kill (its setpoints stopped: the autopilot's failsafe), the other's never did
    for k in (1, 2):
        assert any(m == offboard for _, m in seen[k]), f"UAV {k} never in OFFBOARD"
    first = {k: next(t for t, m in seen[k] if m == offboard) for k in (1, 2)}
    assert all(m == offboard for t, m in seen[1] if t > first[1] + 1.0)
    left = [t for t, m in seen[2] if t > first[2] and m != offboard]
    assert left and min(left) >= KILL_AT_S


@pytest.mark.parametrize("args, why", [
    (["--kill", "2"], "--kill must be K@T"),
    (["--kill", "3@10"], "cannot kill UAV 3"),
    (["--start-order", "1,1"], "not an order of the scenario's UAVs"),
    (["--start-order", "a,b"], "--start-order must be UAV ids"),
    (["--loss", "1.0"], "need 0 <= loss < 1"),
    (["--loss", "0.1", "--delay", "5", "--jitter", "9"], "jitter <= delay"),
    (["--delay", "5"], "--delay and --jitter need --loss"),
])
def test_bad_fault_options_are_refused_with_the_reason(tmp_path, capsys, args, why):
    try:
        status = main([str(DUO), "--out", str(tmp_path), *args])
    except SystemExit as exc:
        status = exc.code
    assert status == 2
    assert why in capsys.readouterr().err
    assert not (tmp_path / "telemetry.tlog").exists()
