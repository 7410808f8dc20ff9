"""scripts/random_starts.py: a scenario from random starts, each UAV within the radius of its own
start and at least 2 r_o from the others, every start a scenario file of its own, and a row of
the sweep's result columns (the closest pair at the physics rate among them) per run."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np

from cloudtrack.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scripts" / "scenarios" / "paper.toml"


def test_starts_lie_within_the_radius_and_every_run_reports_its_closest_pair(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "random_starts.py"), str(PAPER),
                          "--out", str(tmp_path), "--count", "2", "--duration", "2", "--radius", "100"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    base = load_scenario(PAPER)
    home = np.array([u.start_position_ned_m for u in base.uavs])
    rows = list(csv.DictReader(open(tmp_path / "runs.csv")))
    assert sorted(Path(r["scenario"]).name for r in rows) == ["start-00.toml", "start-01.toml"]
    for r in rows:
        world = load_scenario(Path(r["scenario"]))
        starts = np.array([u.start_position_ned_m for u in world.uavs])
        assert world.run.duration_s == 2.0
        assert (np.linalg.norm(starts - home, axis=1) <= 100.0 + 0.01).all()
        apart = np.linalg.norm(starts[:, None] - starts[None], axis=-1)[np.triu_indices(len(starts), 1)]
        assert apart.min() >= 2.0 * base.avoidance.r_o - 0.02
        assert float(r["min_separation_physics_m"]) <= apart.min() + 1e-9
        assert r["min_separation_physics_pair"].count("-") == 1 and r["error"] == ""
    assert "closest pair over 2 starts" in out.stdout
