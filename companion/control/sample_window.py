"""A group's recent density samples: the window every gradient estimate reads (estimation.py).

Each UAV adds the samples of its tick; the window keeps the newest `capacity` ones no older than
`max_age_s`, oldest first, as views of one growing store, so a tick's add is a write of its own
samples, not a copy of the window.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from companion.control import fit_kernels


@dataclass(frozen=True)
class SampleWindow:
    """The recent density samples of a group, oldest first (times non-decreasing)."""

    t_s: np.ndarray
    """(K,) sim time of each sample, s."""
    pos_w_m: np.ndarray
    """(K, 3) where it was taken, wind frame, m."""
    value: np.ndarray
    """(K,) measured density (sensor units)."""
    uav_id: np.ndarray
    """(K,) which UAV took it."""
    max_age_s: float
    """Samples older than this (relative to the newest time given) are dropped."""
    capacity: int
    """At most this many samples are kept (the newest)."""
    store: "_Store | None" = field(default=None, repr=False, compare=False)
    """The buffer the arrays are views of (add_samples), or None."""
    store_end: int = field(default=0, repr=False, compare=False)
    """Where in the store the arrays end."""

    @property
    def n_samples(self) -> int:
        return int(self.t_s.shape[0])

    def recent(self, t_s: float, max_age_s: float) -> slice:
        """The samples no older than max_age_s (nor the window's own max_age_s) at t_s: its last
        ones (oldest first), as a slice."""
        return slice(self.n_samples - fit_kernels.recent_count(
            self.t_s, float(t_s), min(float(max_age_s), self.max_age_s)), None)


def empty_window(max_age_s: float, capacity: int) -> SampleWindow:
    if not (max_age_s > 0.0 and capacity > 0):
        raise ValueError(f"need max_age_s > 0 and capacity > 0, got {max_age_s!r}, {capacity!r}")
    return SampleWindow(
        t_s=np.zeros(0),
        pos_w_m=np.zeros((0, 3)),
        value=np.zeros(0),
        uav_id=np.zeros(0, dtype=np.int64),
        max_age_s=float(max_age_s),
        capacity=int(capacity),
    )


def add_samples(
    window: SampleWindow,
    t_s: float,
    pos_w_m: np.ndarray,
    values: np.ndarray,
    uav_ids: np.ndarray | None = None,
) -> SampleWindow:
    """The window with n samples taken at t_s appended, trimmed by age and capacity.

    pos_w_m (n, 3) in the wind frame, values (n,); uav_ids (n,) default 0..n-1. Samples must
    arrive in time order (a sample older than the newest one is refused with ValueError).
    """
    pos = np.asarray(pos_w_m, dtype=float).reshape(-1, 3)
    val = np.asarray(values, dtype=float).reshape(-1)
    n = pos.shape[0]
    ids = np.arange(n) if uav_ids is None else np.asarray(uav_ids, dtype=np.int64).reshape(-1)
    if val.shape[0] != n or ids.shape[0] != n:
        raise ValueError(f"{n} positions, {val.shape[0]} values and {ids.shape[0]} uav ids")
    if window.n_samples and t_s < window.t_s[-1]:
        raise ValueError(f"sample time {t_s} is older than the newest sample {window.t_s[-1]}")
    store, k = window.store, window.n_samples
    if store is None or window.store_end != store.end or store.end + n > store.t.shape[0]:
        store = _Store.holding(window, 2 * (k + n) + 64)
    lo, end = store.end - k, store.end + n
    store.t[store.end:end] = float(t_s)
    store.pos[store.end:end] = pos
    store.value[store.end:end] = val
    store.uav_id[store.end:end] = ids
    store.end = end
    t = store.t[lo:end]
    first = lo + max(int(np.searchsorted(t, t_s - window.max_age_s)), t.shape[0] - window.capacity)
    return SampleWindow(
        t_s=store.t[first:end],
        pos_w_m=store.pos[first:end],
        value=store.value[first:end],
        uav_id=store.uav_id[first:end],
        max_age_s=window.max_age_s,
        capacity=window.capacity,
        store=store,
        store_end=end,
    )


class _Store:
    """The arrays successive windows are views of: a window that ends where the store's filled
    part ends gets its new samples written after it (no other window sees past that end, so none
    changes); any other window, or a full store, starts a new one holding the window's samples
    (copied once per about capacity samples, where each add copied the whole window)."""

    __slots__ = ("t", "pos", "value", "uav_id", "end")

    def __init__(self, size: int) -> None:
        self.t, self.pos = np.empty(size), np.empty((size, 3))
        self.value, self.uav_id = np.empty(size), np.empty(size, dtype=np.int64)
        self.end = 0

    @classmethod
    def holding(cls, window: SampleWindow, size: int) -> "_Store":
        store, k = cls(size), window.n_samples
        store.t[:k], store.pos[:k] = window.t_s, window.pos_w_m
        store.value[:k], store.uav_id[:k] = window.value, window.uav_id
        store.end = k
        return store
