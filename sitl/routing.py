"""MAVLink routing of one vehicle between its two links, as an autopilot routes.

The vehicle (component 1 of system k) sits between its companion link (the daemon, component
191 of system k) and its ground-station link (ground stations and mission scripts, system 255,
and whatever else is out there). A message is processed here when it is for this vehicle
(broadcast, or addressed to system k, component 0 or 1) and forwarded to the other link when
someone there may want it (broadcast; component 0 or 191 of system k from the ground station;
any other system from the companion). Never forwarded back where it came from, so two links
cannot make a loop inside the vehicle; a message that claims to come from the vehicle itself,
or from its own companion but arrives from the ground-station side, is a reflection or an
outside loop and is dropped (`echo`). Addressed to a component or system nobody on the far side
can be: `mis_targeted`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from cloudtrack.mavio.codec import DropReason
from cloudtrack.mavio.dialect import mavlink
from cloudtrack.wire import COMPANION_COMPONENT, VEHICLE_COMPONENT



class Link(StrEnum):
    """A str enum: hashed in C, it keys the per-link tables of the hot path cheaply."""

    COMPANION = "companion"
    GCS = "gcs"

    @property
    def other(self) -> "Link":
        return Link.GCS if self is Link.COMPANION else Link.COMPANION


@dataclass(frozen=True)
class Route:
    process: bool
    forward: Link | None = None
    drop: DropReason | None = None


_DROP_ECHO = Route(False, drop=DropReason.ECHO)
_DROP_MIS = Route(False, drop=DropReason.MIS_TARGETED)


def route(link: Link, system_id: int, source: tuple[int, int],
          target: tuple[int, int] | None) -> Route:
    """Where a message from `source` (system, component) with `target` (None: no target
    fields) arriving on `link` goes, for the vehicle of `system_id`."""
    src_sys, src_comp = source
    if src_sys == system_id and (src_comp == VEHICLE_COMPONENT
                                 or (link is Link.GCS and src_comp == COMPANION_COMPONENT)):
        return _DROP_ECHO
    if target is None or target[0] == 0:
        return Route(True, forward=link.other)
    tgt_sys, tgt_comp = target
    if tgt_sys != system_id:
        return Route(False, forward=Link.GCS) if link is Link.COMPANION else _DROP_MIS
    if tgt_comp == 0:
        return Route(True, forward=link.other)
    if tgt_comp == VEHICLE_COMPONENT:
        return Route(True)
    if tgt_comp == COMPANION_COMPONENT and link is Link.GCS:
        return Route(False, forward=Link.COMPANION)
    return _DROP_MIS
