"""The particle sensor's noise model, once for everyone who draws a reading or weighs one.

The SITL's sensor (sitl.sensor) and the offline simulation's sampling (ground.offline) draw
readings with `SensorNoise.read`; the gradient estimator (companion.control.estimation) weighs
each reading by `SensorNoise.variance`. Two models ([sensor] model in a scenario):

- "gaussian": reading = density + noise_std * n, n ~ N(0, 1): an instrument whose noise does
  not depend on what it reads (variance noise_std^2).
- "counts": an optical particle counter. The density is particles per unit volume (the
  scenario's density unit, e.g. per cm^3); each reading counts the particles in the air it
  sampled, N ~ Poisson(density * sample_volume), and reports N / sample_volume, plus the
  instrument's Gaussian noise_std (0 for a pure counter). Variance density / sample_volume +
  noise_std^2: the noise grows with the square root of what is read, largest at the peak.

DEFAULT_SAMPLE_VOLUME: a counter drawing 8 cm^3/s (0.5 L/min, a small OPC's flow) and read at
25 Hz samples 0.32 cm^3 per reading; a cloud of peak 50 /cm^3 then reads with a relative noise
of sqrt(50 * 0.32) / (50 * 0.32) = 25 % at its peak, beyond any gradient estimate over a 1 s
window. The default is the volume of the same counter integrated over 2.5 s, 20 (cm^3): 3.2 %
of a 50 /cm^3 peak, within the 5 % of the peak the estimator is built for. The sample volume is
the product of the counter's flow and its integration time; state yours.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

SENSOR_MODELS = ("gaussian", "counts")
SENSOR_SOURCES = ("vehicle", "synthetic")
"""Where a daemon's density comes from ([sensor] source, --sensor): the vehicle's
NAMED_VALUE_FLOAT "PDENS" (the built-in SITL), or the scenario's cloud sampled at the vehicle
inside the daemon through this noise model (PX4/ArduPilot SITL, HITL, a virtual cloud)."""
SENSOR_DEVICES = ("sps30",)
"""Particle sensors on the companion computer, "NAME:PORT" (companion.sensor.devices)."""


def split_source(source: str) -> tuple[str, str]:
    """("vehicle" | "synthetic" | a device name, its port or "")."""
    name, _, arg = source.partition(":")
    return name, arg
DEFAULT_SAMPLE_VOLUME = 20.0
"""Volume of air per reading in the density's volume unit (module docstring)."""


@dataclass(frozen=True)
class SensorNoise:
    model: str
    """"gaussian" or "counts" (module docstring)."""
    noise_std: float
    """Additive Gaussian noise, density units (the whole noise of "gaussian")."""
    sample_volume: float = DEFAULT_SAMPLE_VOLUME
    """"counts": volume of air counted per reading, in the density's volume unit."""

    def __post_init__(self) -> None:
        if self.model not in SENSOR_MODELS:
            raise ValueError(f"sensor model must be one of {', '.join(SENSOR_MODELS)}, got {self.model!r}")
        if not (self.noise_std >= 0.0 and self.sample_volume > 0.0):
            raise ValueError(f"need noise_std >= 0 and sample_volume > 0, got {self.noise_std!r}, "
                             f"{self.sample_volume!r}")

    @classmethod
    def from_config(cls, cfg: Any) -> "SensorNoise":
        """From cloudtrack.scenario.SensorConfig (or anything with its field names)."""
        return cls(str(getattr(cfg, "model", "gaussian")), float(cfg.noise_std),
                   float(getattr(cfg, "sample_volume", DEFAULT_SAMPLE_VOLUME)))

    def with_noise_std(self, noise_std: float) -> "SensorNoise":
        return self if noise_std == self.noise_std else replace(self, noise_std=float(noise_std))

    def read(self, true_density: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Readings of the true densities (any shape): the model's draw."""
        p = np.asarray(true_density, dtype=float)
        if self.model == "counts":
            counts = rng.poisson(np.maximum(p, 0.0) * self.sample_volume)
            p = counts / self.sample_volume
        if self.noise_std > 0.0:
            p = p + self.noise_std * rng.standard_normal(p.shape)
        return p

    def variance(self, density: np.ndarray) -> np.ndarray:
        """Variance of a reading where the density is `density` (any shape). For "counts" a
        reading's own value may stand in for the density; it is floored at one count's
        worth, so that a reading of 0 (the cloud's edge) still carries a finite weight."""
        p = np.asarray(density, dtype=float)
        var = np.full(p.shape, self.noise_std**2)
        if self.model == "counts":
            var = var + np.maximum(p, 1.0 / self.sample_volume) / self.sample_volume
        return var

    def peak_std(self, peak_density: float) -> float:
        """Standard deviation of a reading at `peak_density`: the noise the estimator must beat."""
        return float(np.sqrt(self.variance(np.asarray(peak_density))))
