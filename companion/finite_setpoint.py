"""A setpoint with a non-finite value never goes out (companion.core): the last good one does
while it is younger than the vehicle's setpoint timeout, else the neutral one (level, the speed
held)."""

from __future__ import annotations

import math
from typing import Callable

Rates = tuple[float, float, float]


class FiniteSetpoints:
    def __init__(self, timeout_ms: float):
        """`timeout_ms`: the vehicle's setpoint timeout, its time_boot_ms."""
        self.timeout_ms = timeout_ms
        self.last_good: tuple[int, Rates, float] | None = None
        """The last finite setpoint: (its time_boot_ms, rates, throttle)."""

    def choose(self, stamp_ms: int, rates, throttle: float,
               neutral_throttle: Callable[[], float]) -> tuple[Rates, float, str | None]:
        """(rates rad/s, throttle, what went out instead: None when the laws' own did) for the
        tick stamped stamp_ms."""
        p, q, r = rates
        p, q, r, throttle = float(p), float(q), float(r), float(throttle)
        if math.isfinite(p) and math.isfinite(q) and math.isfinite(r) and math.isfinite(throttle):
            self.last_good = (stamp_ms, (p, q, r), throttle)
            return (p, q, r), throttle, None
        good = self.last_good
        if good is not None and stamp_ms - good[0] <= self.timeout_ms:
            return good[1], good[2], "the last good one"
        return (0.0, 0.0, 0.0), neutral_throttle(), "the neutral one"
