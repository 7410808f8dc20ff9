"""The wall-time figures of a daemon's tick (companion.core): the period and when the second
half of a tick runs."""

from __future__ import annotations

from dataclasses import dataclass

from cloudtrack.scenario import RunConfig

DEFER_FRACTION = 0.25
"""In real time, the second half of a tick runs this fraction of a period after the setpoint."""


@dataclass(frozen=True)
class Timing:
    """The tick's wall-time figures of a run."""
    wall_period_s: float
    """Wall time of one control period (the scenario's rate, sped up in real time)."""
    defer_s: float
    """Wall time from a setpoint to the rest of its tick (0: at once, in lockstep)."""
    period_ms: int
    """One period of the vehicle's time."""

    @classmethod
    def of(cls, run: RunConfig) -> "Timing":
        realtime = run.clock == "realtime"
        wall = 1.0 / (run.rate_hz * (run.speedup if realtime else 1.0))
        return cls(wall, DEFER_FRACTION * wall if realtime else 0.0, int(round(1000.0 / run.rate_hz)))
