"""The counters the pure core (companion.core) and its shell's sockets share: the core counts
what came in, the link or socket that sends counts what went out; the core's status line
reports both."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class LinkCounters:
    received: int = 0
    """Messages of the vehicle link addressed to this daemon (counted by the core)."""
    sent: int = 0
    unsent: int = 0
    """Messages that found the link down (nothing to send to) and were not sent."""
    foreign_source: int = 0
    """udpin: datagrams claiming to be the vehicle from another address than the one bound at
    link-up (counted by the transport, dropped)."""


@dataclass
class BusSendCounters:
    datagrams_out: int = 0
    send_errors: int = 0


@dataclass
class CoreCounters:
    """What the core decided about the ticks (its status line reports them)."""
    ticks: int = 0
    overruns: int = 0
    """Ticks whose second half began more than one wall period after their telemetry arrived:
    its timer fired late or the next tick came first (the process fell behind). In lockstep
    the second half runs in the setpoint's own event; there the SITL's answer timeout is what
    notices a slow daemon."""
    foreign_telemetry: int = 0
    """Telemetry messages from another system or component than the vehicle's autopilot."""
    nonfinite_setpoints: int = 0
    """Setpoints the laws gave with a NaN or infinite value: the last good one, or the neutral
    one, went out instead."""
    below_stall: int = 0
    """Ticks slower than half v_min (the stall floor): the neutral setpoint, the laws not run."""
    answered_again: int = 0
    """Repeated ticks (a lockstep SITL resends a tick whose answer it lost) answered with the
    setpoint already sent for them, the laws not run again."""
    nonfinite_bus_states: int = 0
    """This UAV's bus states or group broadcasts with a non-finite value: not sent."""
