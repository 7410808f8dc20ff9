"""Where this daemon's particle density comes from, and whether it is fresh.

A `SensorSource` turns what it is given into `DensityReading`s, each stamped with its own
mission time (not the tick's):
- `VehicleDensity`: the vehicle's NAMED_VALUE_FLOAT "PDENS" (the built-in SITL), stamped with
  its own `time_boot_ms` on the mission clock;
- `SyntheticDensity`: the scenario's cloud (Eq. 23, drifting with the wind) at the vehicle's
  position at each tick, read through the scenario's noise model (cloudtrack.sensor), seeded
  by (scenario seed, UAV) as the SITL's sensor is: PX4/ArduPilot SITL, HITL, a virtual cloud;
- `DeviceDensity`: a particle sensor on the companion computer (companion.sensor.devices: the
  SPS30, next an Alphasense OPC), read by the daemon's shell on the wall clock and stamped on
  the mission clock from the newest tick's (wall time, mission time).
A source has all three hooks; each answers what it is fed and None otherwise.

`SensorFeed` keeps the newest reading and decides freshness: a reading is handed to the node
once, at the first tick at or after its stamp (the tick's bus state carries it; a tick without
a new reading carries NaN, and the estimator skips it), and the sensor is STALE when its newest
reading is older than STALE_PERIODS of its source's period (or none came since the link came
up and that long has passed). Staleness is logged at each change and counted; the daemon then
lets the group go on with the others' samples, and hands a lone UAV flying measured gradients to
its hold (companion.core). Pure: time is an argument.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cloudtrack.scenario import Scenario
from cloudtrack.sensor import SensorNoise, split_source
from companion.control.field import GaussianField
from companion.control.frames import WindFrame
from companion.vehicle.telemetry import VehicleSample

logger = logging.getLogger(__name__)

DENSITY_NAME = "PDENS"
"""NAMED_VALUE_FLOAT name of the vehicle's particle sensor reading."""
DEVICE_PERIODS_S = {"sps30": 1.0}
"""Time between two measurements of each device of cloudtrack.sensor.SENSOR_DEVICES (the
SPS30 measures once a second, datasheet section 1)."""
STALE_PERIODS = 3.0
"""A sensor whose newest reading is older than this many of its periods is stale."""


@dataclass(frozen=True, slots=True)
class DensityReading:
    t_ms: int
    """Mission time of the measurement, ms."""
    value: float
    """Particle density (the scenario's density unit)."""


class SensorSource:
    """The three hooks; a source overrides the one it answers."""

    period_s: float
    """Its nominal time between readings (mission time)."""
    asks_vehicle: bool = False
    """Whether the vehicle must stream NAMED_VALUE_FLOAT for it."""

    def on_message(self, msg: Any, offset_ms: int) -> DensityReading | None:
        """A vehicle message; `offset_ms`: vehicle time minus mission time."""
        return None

    def on_tick(self, sample: VehicleSample) -> DensityReading | None:
        """A tick of the vehicle's telemetry."""
        return None

    def on_device(self, value: float, now_s: float, tick: tuple[float, int] | None,
                  time_rate: float) -> DensityReading | None:
        """A device's reading at wall time now_s; `tick`: the newest tick's (wall time,
        mission ms); `time_rate`: mission seconds per wall second (0: lockstep, where mission
        time stands still between ticks)."""
        return None


class VehicleDensity(SensorSource):
    asks_vehicle = True

    def __init__(self, period_s: float):
        self.period_s = period_s

    def on_message(self, msg: Any, offset_ms: int) -> DensityReading | None:
        if msg.get_type() != "NAMED_VALUE_FLOAT" or msg.name != DENSITY_NAME:
            return None
        return DensityReading(int(msg.time_boot_ms) - offset_ms, float(msg.value))


class SyntheticDensity(SensorSource):
    def __init__(self, scenario: Scenario, uav: int, period_s: float):
        self.period_s = period_s
        self._wind = WindFrame.from_config(scenario.wind)
        self._field = GaussianField.from_maxima(scenario.field.maxima, self._wind)
        self._noise = SensorNoise.from_config(scenario.sensor)
        self._rng = np.random.default_rng([int(scenario.run.seed), int(uav)])

    def on_tick(self, sample: VehicleSample) -> DensityReading | None:
        pos_w = self._wind.pos_from_ned(sample.pos_ned_m, sample.t_s)
        true = float(self._field.density(pos_w[None])[0])
        return DensityReading(sample.t_ms, float(self._noise.read(np.asarray(true), self._rng)))


class DeviceDensity(SensorSource):
    def __init__(self, period_s: float):
        self.period_s = period_s

    def on_device(self, value: float, now_s: float, tick: tuple[float, int] | None,
                  time_rate: float) -> DensityReading | None:
        if tick is None:
            return None  # no mission time yet
        wall_s, t_ms = tick
        return DensityReading(t_ms + int(round(1000.0 * max(0.0, now_s - wall_s) * time_rate)),
                              float(value))


def source_for(source: str, scenario: Scenario, uav: int) -> SensorSource:
    """The source a `[sensor] source` / --sensor names (cloudtrack.sensor.SENSOR_SOURCES)."""
    name, _ = split_source(source)
    tick_s = 1.0 / scenario.run.rate_hz
    if name == "vehicle":
        return VehicleDensity(tick_s)
    if name == "synthetic":
        return SyntheticDensity(scenario, uav, tick_s)
    # a device measures on the wall clock: its period in mission time is that times the speed-up
    return DeviceDensity(DEVICE_PERIODS_S[name] * scenario.run.speedup)


@dataclass
class SensorCounters:
    readings: int = 0
    non_finite: int = 0
    """Readings with a NaN or infinite value: dropped."""
    out_of_order: int = 0
    """Readings stamped at or before the newest one: dropped."""
    stale_ticks: int = 0
    """Ticks flown while the sensor was stale."""
    stale_onsets: int = 0

    def __str__(self) -> str:
        return (f"readings {self.readings} non-finite {self.non_finite} out of order "
                f"{self.out_of_order} stale ticks {self.stale_ticks} (onsets {self.stale_onsets})")


class SensorFeed:
    def __init__(self, source: SensorSource):
        self.source = source
        self.counters = SensorCounters()
        self.stale = False
        self._newest: DensityReading | None = None
        self._given_ms = -math.inf
        """The stamp of the newest reading handed to the node."""
        self._since_ms: int | None = None
        """Mission time since when a reading is expected (the first tick after a reset)."""

    @property
    def stale_after_ms(self) -> float:
        return 1000.0 * STALE_PERIODS * self.source.period_s

    def reset(self) -> None:
        """The link came up afresh: readings are expected from the next tick on."""
        self._newest, self._given_ms, self._since_ms = None, -math.inf, None

    def add(self, reading: DensityReading | None) -> None:
        if reading is None:
            return
        c = self.counters
        if not math.isfinite(reading.value):
            c.non_finite += 1
            return
        if self._newest is not None and reading.t_ms <= self._newest.t_ms:
            c.out_of_order += 1
            return
        c.readings += 1
        self._newest = reading

    def for_tick(self, t_ms: int) -> float:
        """The reading this tick carries (NaN: none new, or the newest is stale), and the
        stale state updated (logged at each change)."""
        if self._since_ms is None:
            self._since_ms = t_ms
        r = self._newest
        newest_ms = self._since_ms if r is None else max(r.t_ms, self._since_ms)
        stale = t_ms - newest_ms > self.stale_after_ms
        if stale != self.stale:
            self.stale = stale
            if stale:
                self.counters.stale_onsets += 1
                logger.warning("particle sensor stale: no reading for %.1f s (t = %.1f s)",
                               (t_ms - newest_ms) / 1000.0, t_ms / 1000.0)
            else:
                logger.info("particle sensor reads again (t = %.1f s)", t_ms / 1000.0)
        if stale:
            self.counters.stale_ticks += 1
            return math.nan
        if r is None or r.t_ms <= self._given_ms or r.t_ms > t_ms:
            return math.nan
        self._given_ms = r.t_ms
        return r.value
