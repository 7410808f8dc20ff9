#!/usr/bin/env python3
"""Tell a running swarm which UAV stays at the maximum its group converges on next.

    scripts/handoff.py 2            # UAV 2 stays (sent through UAV 2's vehicle)
"""

import sys

from ground.run.handoff import main

if __name__ == "__main__":
    sys.exit(main())
