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
