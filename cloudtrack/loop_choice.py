"""Which asyncio event loop a process runs on, for the daemon, the SITL and the benchmarks:
uvloop where it is installed (the `fast` extra: its sockets cost less CPU per datagram, and
bench_latency's p99 is the lower), else asyncio's own. Imports neither loop (the daemon's pure
core reads its configuration); cloudtrack.event_loop runs the one chosen."""

from __future__ import annotations

import importlib.util

EVENT_LOOPS = ("asyncio", "uvloop")


class EventLoopUnavailable(ValueError):
    """uvloop was asked for where it is not installed."""

    def __init__(self) -> None:
        super().__init__("uvloop is not installed (pip install 'cloudtrack[fast]'); or use "
                         "--event-loop asyncio")


def uvloop_installed() -> bool:
    return importlib.util.find_spec("uvloop") is not None


def default_event_loop() -> str:
    return "uvloop" if uvloop_installed() else "asyncio"


def checked_event_loop(name: str | None) -> str:
    """`name` (None: the default), or EventLoopUnavailable for uvloop without uvloop."""
    name = name or default_event_loop()
    if name not in EVENT_LOOPS:
        raise ValueError(f"the event loop must be one of {', '.join(EVENT_LOOPS)}, got {name!r}")
    if name == "uvloop" and not uvloop_installed():
        raise EventLoopUnavailable()
    return name
