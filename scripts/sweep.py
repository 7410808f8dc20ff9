#!/usr/bin/env python3
"""Run a Monte-Carlo sweep: worlds drawn from a sweep spec, flown offline on Dask.

    scripts/sweep.py scripts/sweeps/robustness.toml --out runs/sweep --count 20
"""

import sys

from ground.sweep.cli import main

if __name__ == "__main__":
    sys.exit(main())
