"""The runs against a real autopilot's SITL: the user's own PX4 build, named by CLOUDTRACK_PX4
(build/px4_sitl_default/bin/px4), and ArduPilot build, named by CLOUDTRACK_ARDUPILOT
(build/sitl/bin/arduplane); the project never builds or downloads them, and CI has neither,
so without one every test that needs it is skipped with that sentence."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

SKIP_PX4 = ("CLOUDTRACK_PX4 names no PX4 SITL binary: set it to build/px4_sitl_default/bin/px4 "
            "of your own PX4 build to fly these against PX4's SIH airplane")


def _named_binary(variable: str, skip_reason: str) -> Path:
    path = os.environ.get(variable)
    if not path:
        pytest.skip(skip_reason)
    return Path(path)


@pytest.fixture
def px4_binary() -> Path:
    return _named_binary("CLOUDTRACK_PX4", SKIP_PX4)


SKIP_ARDUPILOT = ("CLOUDTRACK_ARDUPILOT names no ArduPlane SITL binary: set it to build/sitl/bin/arduplane "
                  "of your own ArduPilot build (inside its source tree) to fly these against ArduPlane SITL")


@pytest.fixture
def arduplane_binary() -> Path:
    return _named_binary("CLOUDTRACK_ARDUPILOT", SKIP_ARDUPILOT)
