"""The particle cloud of Section 3.1: a sum of Gaussian patches, static in the wind frame.

Each patch is P_i = A_i / 2 exp(-|p - p_i|^2 / sigma_i^2) (Eq. 23) with gradient Eq. (24).
Amplitudes may be negative: at a hand-off the searchers subtract the found patch (Section 3.1).
Positions are wind-frame metres, evaluated for any number of points (..., 3) at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Iterable

import numpy as np

from cloudtrack.scenario import Maximum
from companion.control.frames import WindFrame


@dataclass(frozen=True)
class GaussianField:
    centers_w_m: np.ndarray
    """p_{m,i}^w, (M, 3): patch centres in the wind frame, m."""
    amplitudes: np.ndarray
    """A_i, (M,): the peak density of patch i is A_i / 2 (density units); may be negative."""
    sigmas_m: np.ndarray
    """sigma_i, (M,): patch widths, m (> 0)."""

    def __post_init__(self) -> None:
        c = np.asarray(self.centers_w_m, dtype=float).reshape(-1, 3)
        a = np.asarray(self.amplitudes, dtype=float).reshape(-1)
        s = np.asarray(self.sigmas_m, dtype=float).reshape(-1)
        if not (c.shape[0] == a.shape[0] == s.shape[0]):
            raise ValueError(
                f"GaussianField needs one amplitude and sigma per centre: "
                f"{c.shape[0]} centres, {a.shape[0]} amplitudes, {s.shape[0]} sigmas"
            )
        if np.any(s <= 0):
            raise ValueError(f"GaussianField sigmas must be > 0, got {s}")
        for name, arr in (("centers_w_m", c), ("amplitudes", a), ("sigmas_m", s)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def empty(cls) -> "GaussianField":
        """A field without patches (density 0 everywhere); one shared instance (it is frozen
        and its arrays read-only)."""
        return _EMPTY

    @classmethod
    def from_maxima(cls, maxima: Iterable[Maximum], wind_frame: WindFrame) -> "GaussianField":
        """The scenario's maxima (positions NED at t = 0); the wind-frame centre is R_n^w p
        at t = 0."""
        maxima = list(maxima)
        if not maxima:
            return cls.empty()
        pos_ned = np.array([m.position_ned_m for m in maxima], dtype=float)
        return cls(
            wind_frame.pos_from_ned(pos_ned, 0.0),
            np.array([m.amplitude for m in maxima], dtype=float),
            np.array([m.sigma_m for m in maxima], dtype=float),
        )

    @property
    def n_patches(self) -> int:
        return self.centers_w_m.shape[0]

    def with_patches(self, centers_w_m: np.ndarray, amplitudes: np.ndarray,
                     sigmas_m: np.ndarray) -> "GaussianField":
        """This field plus the given patches (e.g. negative ones cancelling a found maximum)."""
        return GaussianField(
            np.concatenate([self.centers_w_m, np.asarray(centers_w_m, dtype=float).reshape(-1, 3)]),
            np.concatenate([self.amplitudes, np.asarray(amplitudes, dtype=float).reshape(-1)]),
            np.concatenate([self.sigmas_m, np.asarray(sigmas_m, dtype=float).reshape(-1)]),
        )

    def _terms(self, pos_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d = p - p_i, (..., M, 3), and A_i exp(-|d|^2 / sigma_i^2), (..., M)."""
        d = np.asarray(pos_w, dtype=float)[..., None, :] - self.centers_w_m
        e = self.amplitudes * np.exp(-np.einsum("...i,...i->...", d, d) / self._sigmas2)
        return d, e

    @cached_property
    def _sigmas2(self) -> np.ndarray:
        """sigma_i^2, (M,), m^2 (once per field: a tick evaluates it a few times)."""
        return self.sigmas_m**2

    def density(self, pos_w: np.ndarray) -> np.ndarray:
        """P_m = sum_i P_{m,i} (Eq. 23); (..., 3) -> (...)."""
        _, e = self._terms(pos_w)
        return self._density(e)

    def gradient(self, pos_w: np.ndarray) -> np.ndarray:
        """grad P_m = sum_i -A_i / sigma_i^2 (p - p_i) exp(...) (Eq. 24); (..., 3) -> (..., 3),
        wind axes, density units per m."""
        return self._gradient(*self._terms(pos_w))

    def density_and_gradient(self, pos_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`density` and `gradient` at once, from one evaluation of the patches' terms."""
        d, e = self._terms(pos_w)
        return self._density(e), self._gradient(d, e)

    @staticmethod
    def _density(e: np.ndarray) -> np.ndarray:
        return 0.5 * e.sum(-1)

    def _gradient(self, d: np.ndarray, e: np.ndarray) -> np.ndarray:
        return -np.einsum("...m,...mi->...i", e / self._sigmas2, d)

    def hessian(self, pos_w: np.ndarray) -> np.ndarray:
        """Derivative of Eq. (24): sum_i A_i exp(...) (2 d d^T / sigma^4 - I / sigma^2);
        (..., 3) -> (..., 3, 3)."""
        d, e = self._terms(pos_w)
        s2 = self.sigmas_m**2
        outer = np.einsum("...m,...mi,...mj->...ij", 2.0 * e / s2**2, d, d)
        return outer - (e / s2).sum(-1)[..., None, None] * np.eye(3)


_EMPTY = GaussianField(np.zeros((0, 3)), np.zeros(0), np.ones(0))
