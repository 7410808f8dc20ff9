"""PX4 custom modes as they travel in HEARTBEAT.custom_mode and MAV_CMD_DO_SET_MODE.

PX4 packs its main mode into bits 16-23 of the 32-bit custom mode and the sub mode (used by the
AUTO modes) into bits 24-31 (PX4 `px4_custom_mode.h`). MAV_CMD_DO_SET_MODE carries the base
mode in param1 (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1), the main mode in param2 and the sub mode
in param3.
"""

from __future__ import annotations

from enum import IntEnum


class MainMode(IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class AutoSubMode(IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


def custom_mode(main: int, sub: int = 0) -> int:
    """The 32-bit custom_mode of a PX4 main mode and sub mode."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def split_custom_mode(mode: int) -> tuple[int, int]:
    """(main mode, sub mode) of a 32-bit PX4 custom_mode."""
    return (int(mode) >> 16) & 0xFF, (int(mode) >> 24) & 0xFF


OFFBOARD = custom_mode(MainMode.OFFBOARD)
"""custom_mode of OFFBOARD (6 << 16)."""
AUTO_LOITER = custom_mode(MainMode.AUTO, AutoSubMode.LOITER)
"""custom_mode of AUTO.LOITER, the fixed-wing hold (MAVSDK calls it HOLD)."""
