"""`python -m ground.sweep SPEC.toml --out DIR`."""

import sys

from ground.sweep.cli import main

if __name__ == "__main__":
    sys.exit(main())
