"""The mission run's ground station: listens where the SITL sends its ground-station link,
records every message into telemetry.tlog and keeps what the progress line shows."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.dialect import mavlink
from cloudtrack.mavio.tlog import TlogWriter
from cloudtrack.mavio.udp import MavUdpEndpoint
from cloudtrack.wire import GCS_COMPONENT_ID, GCS_SYSTEM_ID, parse_formed, parse_hold

log = logging.getLogger("ground.run")



@dataclass
class GroundStation:
    """What the run has seen so far; fed by `open_ground_station`."""

    tlog: TlogWriter
    sim_time_s: float = 0.0
    last_advance_wall_s: float = field(default_factory=time.monotonic)
    holders: dict[int, str] = field(default_factory=dict)
    """UAV id -> the hold line it sent."""
    formed_t_s: float | None = None
    notices: list[str] = field(default_factory=list)
    """STATUSTEXT lines not yet shown, 'UAV k: text'; each once (the daemons repeat their
    mission events against loss)."""
    _seen: set[str] = field(default_factory=set)
    messages: int = 0
    heard: set[int] = field(default_factory=set)
    """System ids whose autopilot (component 1) sent a HEARTBEAT."""
    vehicle_addr: dict[int, tuple] = field(default_factory=dict)
    """System id -> the address its autopilot's HEARTBEAT came from."""

    def on_messages(self, msgs: list, addr) -> None:
        now_us = int(time.time() * 1e6)
        for msg in msgs:
            self.tlog.write_message(msg, now_us)
            self.messages += 1
            kind = msg.get_type()
            if kind == "LOCAL_POSITION_NED":
                t = msg.time_boot_ms / 1000.0
                if t > self.sim_time_s:
                    self.sim_time_s = t
                    self.last_advance_wall_s = time.monotonic()
            elif kind == "STATUSTEXT":
                self._statustext(msg)
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.heard.add(msg.get_srcSystem())
                self.vehicle_addr[msg.get_srcSystem()] = addr

    def _statustext(self, msg) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        text = text.rstrip("\x00")
        sysid = msg.get_srcSystem()
        hold = parse_hold(text)
        if hold is not None:
            self.holders.setdefault(hold.uav, text)
        formed = parse_formed(text)
        if formed is not None and self.formed_t_s is None:
            self.formed_t_s = formed
        notice = f"UAV {sysid}: {text}"
        if notice not in self._seen:
            self._seen.add(notice)
            self.notices.append(notice)


async def open_ground_station(host: str, port: int, tlog_path: Path) -> tuple[GroundStation, MavUdpEndpoint]:
    """Bind the ground-station port; the SITL sends its ground-station link there."""
    station = GroundStation(TlogWriter(tlog_path))
    codec = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID)
    endpoint = await MavUdpEndpoint.open(codec, station.on_messages, local=(host, port))
    return station, endpoint
