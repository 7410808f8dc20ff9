"""`plot_run.py`: summary.json, Fig. 4 and Fig. 5 again from a run's tlog alone."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ground.report.outputs import write_report
from ground.report.tlog import TlogError, record_from_tlog
from cloudtrack.scenario import ScenarioError, load_scenario

RUN_TLOG = "telemetry.tlog"
RUN_SCENARIO = "scenario.toml"
"""run_mission.py keeps a copy of the scenario it flew in the run's folder."""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="plot_run.py",
        description="Make summary.json, trajectories.png (Fig. 4) and separation.png (Fig. 5) "
        "from a mission run's ground-station tlog: positions from LOCAL_POSITION_NED, hand-offs "
        "from the daemons' STATUSTEXT. Give a run folder (its telemetry.tlog and scenario.toml) "
        "or a tlog and --scenario.",
    )
    ap.add_argument("run", type=Path, help="a run folder of run_mission.py, or a .tlog file")
    ap.add_argument("--scenario", type=Path, help="the scenario flown (default: RUN/scenario.toml)")
    ap.add_argument("--out", type=Path, help="where to write (default: the run folder, or the tlog's folder)")
    args = ap.parse_args(argv)
    tlog = args.run / RUN_TLOG if args.run.is_dir() else args.run
    folder = args.run if args.run.is_dir() else args.run.parent
    scenario_path = args.scenario or folder / RUN_SCENARIO
    if not scenario_path.is_file():
        ap.error(f"no scenario: {scenario_path} does not exist; give --scenario FILE")
    try:
        scenario = load_scenario(scenario_path)
        record = record_from_tlog(tlog, scenario)
    except ScenarioError as exc:
        print(f"error: scenario {scenario_path}: {exc}", file=sys.stderr)
        return 2
    except TlogError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for name, path in write_report(record, args.out or folder).items():
        print(f"{name}: {path}")
    return 0
