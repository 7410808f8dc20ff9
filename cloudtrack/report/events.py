"""Mission events as STATUSTEXT lines: the daemons send them, a tlog reader reads them back.

Two lines, each well inside STATUSTEXT's 50 characters:

- `ct:hold K N E D T`: UAV K (its system id) holds the maximum estimated at (N, E, D), wind-frame
  axes x^w, y^w, z^w in metres with one decimal, found at sim time T seconds (one decimal);
- `ct:formed T`: the formation first converged at sim time T seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STATUSTEXT_MAX_CHARS = 50
"""The text field of MAVLink's STATUSTEXT."""
HOLD_TAG = "ct:hold"
FORMED_TAG = "ct:formed"


class EventTextError(ValueError):
    """An event that does not fit a STATUSTEXT line."""


@dataclass(frozen=True)
class HoldEvent:
    uav: int
    """System id of the holder."""
    center_w_m: np.ndarray
    """Estimated maximum, wind frame, shape (3,)."""
    t_s: float
    """Sim time of the hand-off."""


def _fit(text: str) -> str:
    if len(text) > STATUSTEXT_MAX_CHARS:
        raise EventTextError(f"{text!r} is {len(text)} characters, STATUSTEXT takes {STATUSTEXT_MAX_CHARS}")
    return text


def _finite(*values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise EventTextError(f"event values must be finite, got {values}")


def format_hold(uav: int, center_w_m: np.ndarray, t_s: float) -> str:
    """`ct:hold K N E D T`; raises EventTextError if it would not fit 50 characters."""
    n, e, d = (float(x) for x in np.asarray(center_w_m, dtype=float).reshape(3))
    _finite(n, e, d, float(t_s))
    return _fit(f"{HOLD_TAG} {int(uav)} {n:.1f} {e:.1f} {d:.1f} {float(t_s):.1f}")


def parse_hold(text: str) -> HoldEvent | None:
    """The hold event of a STATUSTEXT line, None if the line is not one (or is malformed)."""
    parts = text.rstrip("\x00").split()
    if len(parts) != 6 or parts[0] != HOLD_TAG:
        return None
    try:
        uav = int(parts[1])
        n, e, d, t = (float(p) for p in parts[2:])
    except ValueError:
        return None
    center = np.array([n, e, d])
    center.setflags(write=False)
    return HoldEvent(uav, center, t)


def format_formed(t_s: float) -> str:
    """`ct:formed T`."""
    _finite(float(t_s))
    return _fit(f"{FORMED_TAG} {float(t_s):.1f}")


def parse_formed(text: str) -> float | None:
    """The sim time of a `ct:formed` line, None if the line is not one."""
    parts = text.rstrip("\x00").split()
    if len(parts) != 2 or parts[0] != FORMED_TAG:
        return None
    try:
        return float(parts[1])
    except ValueError:
        return None
