#!/usr/bin/env python3
"""Run a Monte-Carlo sweep: worlds drawn from a sweep spec, flown offline on Dask.

    scripts/sweep.py scripts/sweeps/robustness.toml --out runs/sweep --count 20
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages

from ground.sweep.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
