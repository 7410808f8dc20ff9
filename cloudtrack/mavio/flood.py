"""Flood control for datagram input, on the caller's time (pure: no clock, no socket)."""

from __future__ import annotations


class TokenBucket:
    """`rate_per_s` tokens a second up to `burst`; `take(now_s)` spends one if there is one."""

    def __init__(self, rate_per_s: float, burst: float):
        if rate_per_s <= 0 or burst < 1:
            raise ValueError(f"token bucket needs rate > 0 and burst >= 1, "
                             f"got {rate_per_s}, {burst}")
        self.rate_per_s = float(rate_per_s)
        self.burst = float(burst)
        self._tokens = float(burst)
        self._t_s: float | None = None

    def take(self, now_s: float) -> bool:
        if self._t_s is not None:
            self._tokens = min(self.burst, self._tokens + (now_s - self._t_s) * self.rate_per_s)
        self._t_s = now_s
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False
