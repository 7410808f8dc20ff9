"""Which messages a link streams, how often, and when each is next due (sim time, integer us).

Intervals follow MAV_CMD_SET_MESSAGE_INTERVAL: a positive interval in microseconds, -1 to stop
the stream, 0 to go back to the default. A stream fires at the first step at or after its due
time and is then due one interval later, on a grid of its interval from t = 0 (never in bursts
to catch up). Due messages come out in
the order of the defaults table, so that a group of streams with one interval (the lockstep
tick telemetry) always travels in the same order.
"""

from __future__ import annotations

DISABLED = -1


class MessageSchedule:
    def __init__(self, defaults_us: dict[int, int], start_us: int = 0):
        """`defaults_us`: message id -> default interval in us (DISABLED: requestable, but not
        streamed unless someone asks)."""
        self._defaults = dict(defaults_us)
        self._interval = dict(defaults_us)
        self._due = {m: start_us for m, iv in defaults_us.items() if iv > 0}
        self._next_us = min(self._due.values(), default=None)

    @property
    def next_us(self) -> int | None:
        """When the next stream is due (None: nothing streams)."""
        return self._next_us

    def set_interval(self, msg_id: int, interval_us: int, now_us: int) -> None:
        """Apply a SET_MESSAGE_INTERVAL (KeyError for a message this link cannot send). The
        stream keeps to a grid of its interval from t = 0, so that streams of one interval stay
        in phase whenever each was asked for (the lockstep tick telemetry must share one
        time_boot_ms); asking again for the interval a stream has changes nothing."""
        if msg_id not in self._defaults:
            raise KeyError(msg_id)
        interval = self._defaults[msg_id] if interval_us == 0 else int(interval_us)
        if interval == self._interval[msg_id] and (interval <= 0 or msg_id in self._due):
            return
        self._interval[msg_id] = interval
        if interval > 0:
            self._due[msg_id] = -(-now_us // interval) * interval  # first grid point >= now
        else:
            self._due.pop(msg_id, None)
        self._next_us = min(self._due.values(), default=None)

    def interval_us(self, msg_id: int) -> int:
        """The interval a message streams at now (DISABLED: not streamed)."""
        return self._interval[msg_id]

    def due(self, now_us: int) -> list[int]:
        """The message ids due at now_us, in the order of the defaults; advances them."""
        if self._next_us is None or now_us < self._next_us:
            return []
        out = []
        for msg_id in self._defaults:
            t_due = self._due.get(msg_id)
            if t_due is not None and t_due <= now_us:
                out.append(msg_id)
                interval = self._interval[msg_id]
                nxt = t_due + interval
                self._due[msg_id] = nxt if nxt > now_us else (now_us // interval + 1) * interval
        self._next_us = min(self._due.values())
        return out
