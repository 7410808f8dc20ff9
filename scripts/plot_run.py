#!/usr/bin/env python3
"""The report of a mission run again, from its folder or from a tlog alone.

    scripts/plot_run.py runs/paper                       # reads runs/paper/telemetry.tlog
    scripts/plot_run.py flight.tlog --scenario scripts/scenarios/paper.toml --out plots/
"""

import sys

from ground.run.plot import main

if __name__ == "__main__":
    sys.exit(main())
