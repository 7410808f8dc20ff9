"""Run a coroutine on the event loop cloudtrack.loop_choice names (asyncio's or uvloop's)."""

from __future__ import annotations

import asyncio
from typing import Any, Callable, Coroutine

from cloudtrack.loop_choice import checked_event_loop


def runner(name: str | None) -> Callable[[Coroutine[Any, Any, Any]], Any]:
    """asyncio.run or uvloop.run for `name` (None: loop_choice's default; its
    EventLoopUnavailable for uvloop without it)."""
    if checked_event_loop(name) == "uvloop":
        import uvloop

        return uvloop.run
    return asyncio.run
