"""The particle sensor: the true density at the vehicle, read through the scenario's noise model
(cloudtrack.sensor: Gaussian, or the Poisson counts of an optical particle counter).

Each vehicle draws from a generator of its own, seeded by (scenario seed, system id), so that a
vehicle's readings depend only on the seed and on when it is read, not on how many other
vehicles share the process (`sitl --uav K` reads what vehicle K reads in the full run).
"""

from __future__ import annotations

import numpy as np

from cloudtrack.sensor import SensorNoise


class DensitySensor:
    def __init__(self, seed: int, system_id: int, noise: SensorNoise | None = None):
        self._rng = np.random.default_rng([int(seed), int(system_id)])
        self._noise = SensorNoise("gaussian", 0.0) if noise is None else noise

    def read(self, true_density: float, noise_std: float) -> float:
        """One reading; noise_std is read on every call so that CT_SENS_NOISE acts at once."""
        self._noise = self._noise.with_noise_std(noise_std)
        return float(self._noise.read(np.asarray(true_density), self._rng))
