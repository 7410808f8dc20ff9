#!/usr/bin/env python3
"""Fly a scenario over real MAVLink: the SITL and one companion daemon per UAV, as separate
processes; writes DIR/telemetry.tlog, DIR/summary.json, DIR/trajectories.png, DIR/separation.png.

    scripts/run_mission.py scripts/scenarios/paper.toml --out runs/paper
"""

import sys

from ground.run.mission import main

if __name__ == "__main__":
    sys.exit(main())
