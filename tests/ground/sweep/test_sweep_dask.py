"""A sweep on Dask: smoke.toml's four short worlds on an embedded LocalCluster of two workers,
then on a separately started `dask scheduler` + `dask worker` pair on loopback through
--scheduler; the same table from both, every world replayable from its file."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from cloudtrack.scenario import load_scenario
from ground.offline.simulation import simulate
from ground.sweep.cli import main
from ground.sweep.outcome import judge
from ground.sweep.run import SweepOptions, run_sweep
from ground.sweep.spec import load_spec
from ground.sweep.table import COLUMNS, read_table

ROOT = Path(__file__).resolve().parents[3]
SMOKE = ROOT / "scripts" / "sweeps" / "smoke.toml"
MACHINE_DEPENDENT = {"wall_time_s", "real_time_factor", "scenario"}
"""Columns that differ between two runs of the same sweep (the scenario path names the folder)."""
WORKERS_TIMEOUT_S = 120.0


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    summary = run_sweep(load_spec(SMOKE), SweepOptions(out=out, workers=2, progress=False))
    return out, summary


def _comparable(out: Path) -> list[dict[str, str]]:
    rows = read_table(out / "runs.csv")
    for r in rows:
        assert Path(r["scenario"]).parent == out / "worlds"
    return [{k: v for k, v in r.items() if k not in MACHINE_DEPENDENT} for r in rows]


@pytest.mark.slow
def test_a_local_cluster_of_two_workers_flies_every_world_into_the_table(local_sweep):
    out, summary = local_sweep
    rows = read_table(out / "runs.csv")
    assert list(rows[0]) == COLUMNS
    assert [int(r["world"]) for r in rows] == [0, 1, 2, 3]
    assert summary["workers"] == 2 and summary["runs"] == 4 and not summary["interrupted"]
    for r in rows:
        assert r["error"] == ""
        assert float(r["sim_time_s"]) == pytest.approx(float(r["duration_s"]), abs=0.05)
        assert float(r["real_time_factor"]) > 0
        assert Path(r["scenario"]).is_file()
        # forming up from starts >= 2 r_o apart: Eq. (37) keeps every pair apart
        assert float(r["min_separation_forming_m"]) > 0.0
    ok = sum(r["success"] == "True" for r in rows)
    assert summary["succeeded"] == ok and summary["fell_short"] == 4 - ok
    lo, hi = summary["success_rate_95ci"]
    assert lo <= summary["success_rate"] <= hi
    assert sorted(summary["fell_short_worlds"]) == sorted(
        r["scenario"] for r in rows if r["success"] != "True")
    assert json.loads((out / "summary.json").read_text()) == summary
    assert (out / "sweep.png").stat().st_size > 0
    if ok < 4:
        assert (out / "worst.png").stat().st_size > 0


@pytest.mark.slow
def test_a_world_that_fell_short_replays_from_its_file_to_the_same_row(local_sweep):
    out, summary = local_sweep
    row = next(r for r in read_table(out / "runs.csv") if r["success"] != "True")
    record = simulate(load_scenario(row["scenario"])).record
    again = judge(int(row["world"]), record, wall_time_s=1.0).columns()
    for key in ("maxima_held", "radius_error_per_maximum", "t_hold_s_per_maximum",
                "min_separation_forming_m", "min_separation_after_m", "converged_t_s"):
        assert str(again[key]) == row[key], key


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def dask_cluster():
    """`dask scheduler` and `dask worker` (two single-threaded processes) on loopback."""
    from dask.distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.executable).parent / "dask")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # the workers import this checkout
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        with Client(address, timeout=WORKERS_TIMEOUT_S) as client:
            client.wait_for_workers(2, timeout=WORKERS_TIMEOUT_S)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            p.wait(timeout=30)


@pytest.mark.e2e
def test_a_separate_scheduler_and_workers_give_the_same_table(local_sweep, dask_cluster, tmp_path, capsys):
    out, summary = local_sweep
    assert main([str(SMOKE), "--out", str(tmp_path), "--scheduler", dask_cluster, "-q"]) == 0
    remote = json.loads((tmp_path / "summary.json").read_text())
    assert remote["workers"] == 2
    assert _comparable(tmp_path) == _comparable(out)
    assert [p.read_text() for p in sorted((tmp_path / "worlds").iterdir())] == \
        [p.read_text() for p in sorted((out / "worlds").iterdir())]
    assert "4/4 runs" in capsys.readouterr().out



@pytest.mark.e2e
def test_ctrl_c_stops_the_sweep_and_keeps_the_runs_that_finished(tmp_path):
    import signal
    import time

    table = tmp_path / "runs.csv"
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "sweep.py"), str(SMOKE), "--out", str(tmp_path),
         "--count", "40", "--workers", "1", "-q"],
        start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + WORKERS_TIMEOUT_S
        while not (table.exists() and len(table.read_text().splitlines()) >= 2):  # one run done
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole group
        _, err = proc.communicate(timeout=WORKERS_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    rows = read_table(table)
    assert summary["interrupted"] and summary["requested"] == 40
    assert 1 <= summary["runs"] == len(rows) < 40
    assert "Traceback" not in err
