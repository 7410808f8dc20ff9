"""The daemon's status line and its check of the telemetry rates (companion.core runs them
every STATUS_PERIOD_S, off the tick)."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from companion.vehicle.telemetry import StreamRates

if TYPE_CHECKING:
    from companion.core import CompanionCore

logger = logging.getLogger(__name__)

RATE_TOLERANCE = 1.5
"""A telemetry stream whose measured interval exceeds the asked one by this factor is logged."""
TICK_STREAMS = (("ATTITUDE_QUATERNION", "attitude"), ("LOCAL_POSITION_NED", "position"))
"""The streams of a tick, by the name the status line gives them."""


def status_line(core: "CompanionCore") -> str:
    """Everything the core and its sockets counted, in one line."""
    c, n, i = core.counters, core.node, core.inbox
    link, bus = core.link_counters, core.bus_counters
    neighbours = "" if n is None else (
        f"; neighbours late {n.neighbours.late} foreign {n.neighbours.foreign} non-finite "
        f"{n.neighbours.non_finite} implausible {n.neighbours.implausible}, bad broadcasts "
        f"{n.bad_broadcasts}; safety filter ticks {n.filter_ticks} unsafe {n.unsafe_events}")
    rate_hz = core.config.scenario.run.rate_hz
    return (f"stage {core.supervisor.stage.name}, t {core.last_t_s:.1f} s, ticks {c.ticks}, "
            f"overruns {c.overruns}; vehicle link in {link.received} out {link.sent} unsent "
            f"{link.unsent} foreign source {link.foreign_source} drops [{core.codec.counters}]; "
            f"telemetry [{core.feed.assembler.counters}] foreign {c.foreign_telemetry}, asked for "
            f"again {core.supervisor.telemetry_requests}, {rates_text(core.feed.assembler.rates, rate_hz)}; "
            f"sensor [{core.sensor.counters}]{' STALE' if core.sensor.stale else ''}; non-finite "
            f"setpoints {c.nonfinite_setpoints} bus states {c.nonfinite_bus_states}, below stall "
            f"{c.below_stall}, answered again {c.answered_again}; bus in "
            f"{i.counters.datagrams_in} (own echoes {i.counters.own_echoes}) out "
            f"{bus.datagrams_out} send errors {bus.send_errors} drops [{i.codec.counters}] "
            f"incomplete {i.decoder.incomplete}" + neighbours)


def check_rates(rates: StreamRates, rate_hz: float) -> None:
    """The rates asked for (SET_MESSAGE_INTERVAL), checked against the stamps: a stream
    slower than RATE_TOLERANCE times its interval is logged (the laws then step at the
    position's own rate, the attitude bound widens with the attitude's)."""
    asked_ms = 1000.0 / rate_hz
    for kind, _ in TICK_STREAMS:
        ms = rates.interval_ms(kind)
        if ms is not None and ms > RATE_TOLERANCE * asked_ms:
            logger.warning("the vehicle streams %s at %.1f Hz, %g Hz asked for", kind,
                           1000.0 / ms, rate_hz)


def rates_text(rates: StreamRates, rate_hz: float) -> str:
    parts = []
    for kind, name in TICK_STREAMS:
        ms = rates.interval_ms(kind)
        parts.append(f"{name} {1000.0 / ms:.1f} Hz" if ms else f"{name} -")
    return "rates " + ", ".join(parts) + f" (asked {rate_hz:g} Hz)"
