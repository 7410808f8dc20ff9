"""The runs against a real autopilot's SITL: the user's own PX4 build, named by CLOUDTRACK_PX4
(build/px4_sitl_default/bin/px4); the project never builds or downloads it, and CI has none,
so without it every test here is skipped with that sentence."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

SKIP_PX4 = ("CLOUDTRACK_PX4 names no PX4 SITL binary: set it to build/px4_sitl_default/bin/px4 "
            "of your own PX4 build to fly these against PX4's SIH airplane")


@pytest.fixture
def px4_binary() -> Path:
    path = os.environ.get("CLOUDTRACK_PX4")
    if not path:
        pytest.skip(SKIP_PX4)
    return Path(path)
