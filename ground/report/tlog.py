"""A RunRecord from a MAVLink run's telemetry log (telemetry.tlog, read with pymavlink).

- Positions: LOCAL_POSITION_NED of each vehicle (component 1; system id k is UAV k), stamped
  with its time_boot_ms, the sim time. The vehicles' samples are put on one time base (the
  union of their stamps) by linear interpolation, never across a gap of more than MAX_GAP_S
  or beyond a vehicle's first or last sample (NaN there).
  A run of real autopilots (`epoch_unix_s` given and the scenario has an [origin]): each
  keeps its own local frame and boot clock, so positions are its GLOBAL_POSITION_INT about the
  origin (cloudtrack.mavio.units' geodesy, as companion.vehicle.geo_frame) and times its time_boot_ms put on the
  mission epoch by its SYSTEM_TIME (the boot's Unix time, from the first that carries one);
  PX4 streams none on its ground-station link, so without one the boot's Unix time is the
  earliest of the tlog's receipt stamps minus time_boot_ms (a datagram is received after it
  is sent: the least latency of the run, milliseconds on one host). A vehicle that sends
  HOME_POSITION has no position before its first one: ArduPlane streams GLOBAL_POSITION_INT
  about lat = lon = 0 until its EKF has an origin (read as positions, every plane of a run
  stood within metres of one point and the closest pair was 0.0 m apart at t = 3.3 s).
- Hand-offs, convergence and safety: STATUSTEXT from the daemons (component 191) in the formats
  of cloudtrack.wire; each holder counted once, the earliest `ct:formed` wins, each distinct
  `ct:unsafe` line (UAV, neighbour, time) is one unsafe event.
- Wall time: from the tlog's own Unix timestamps, last minus first.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from cloudtrack.mavio.units import GeoPoint, geo_to_ned
from cloudtrack.wire import (COMPANION_COMPONENT, VEHICLE_COMPONENT, parse_formed, parse_hold,
                             parse_unsafe)
from ground.report.record import HolderRecord, RunRecord

log = logging.getLogger(__name__)

MAX_GAP_S = 1.0
"""Positions are not interpolated across a gap in a vehicle's telemetry longer than this."""


class TlogError(ValueError):
    """A tlog that holds no run to report on."""


def record_from_tlog(path: str | Path, scenario: Any, epoch_unix_s: float | None = None) -> RunRecord:
    """Read `path` and make the run's record; UAV ids are 1..scenario.n_uav; `epoch_unix_s`:
    the mission epoch of a run of real autopilots (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise TlogError(f"{path}: no such tlog")
    geodetic = epoch_unix_s is not None and scenario.origin is not None
    samples, holders, formed, unsafe, stamps = _read(path, scenario.n_uav, scenario.origin
                                                     if geodetic else None, epoch_unix_s)
    if not any(samples.values()):
        kind = "GLOBAL_POSITION_INT" if geodetic else "LOCAL_POSITION_NED"
        raise TlogError(f"{path}: no {kind} from any vehicle (system ids 1..{scenario.n_uav})")
    t_s, pos = _common_time_base(samples, scenario.n_uav)
    wall = (stamps[1] - stamps[0]) if stamps[0] is not None else None
    return RunRecord.for_scenario(
        scenario,
        t_s=t_s,
        pos_ned_m=pos,
        uav_ids=np.arange(1, scenario.n_uav + 1),
        holders=holders,
        converged_t_s=formed,
        wall_time_s=wall,
        unsafe_events=len(unsafe),
    )


def _read(path: Path, n_uav: int, origin: Any = None, epoch_unix_s: float | None = None):
    """Per UAV index the (t_s, x, y, z) samples; holders; first formed time; the distinct unsafe
    events; first/last stamp.
    With an `origin`: from GLOBAL_POSITION_INT and SYSTEM_TIME (module docstring)."""
    samples: dict[int, list[tuple[float, float, float, float]]] = {k: [] for k in range(n_uav)}
    fixes: dict[int, list[tuple[int, int, int, int, float]]] = {k: [] for k in range(n_uav)}
    boot_unix_s: dict[int, float] = {}
    home_ms: dict[int, int] = {}
    position = "GLOBAL_POSITION_INT" if origin is not None else "LOCAL_POSITION_NED"
    holders: dict[int, HolderRecord] = {}
    formed: float | None = None
    unsafe: set[tuple[int, int, float]] = set()
    first_stamp = last_stamp = None
    conn = mavutil.mavlink_connection(str(path))
    try:
        while True:
            msg = conn.recv_match(type=[position, "STATUSTEXT", "SYSTEM_TIME", "HOME_POSITION"])
            if msg is None:
                break
            stamp = float(msg._timestamp)
            first_stamp = stamp if first_stamp is None else first_stamp
            last_stamp = stamp
            sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
            kind = msg.get_type()
            ours = compid == VEHICLE_COMPONENT and 1 <= sysid <= n_uav
            if kind == "HOME_POSITION":
                if ours and sysid not in home_ms and msg.time_usec > 0:
                    home_ms[sysid] = msg.time_usec // 1000  # its boot time, as time_boot_ms
            elif kind == "SYSTEM_TIME":
                if ours and sysid not in boot_unix_s and msg.time_unix_usec > 10**15:
                    boot_unix_s[sysid] = msg.time_unix_usec * 1e-6 - msg.time_boot_ms * 1e-3
            elif kind == "GLOBAL_POSITION_INT":
                if ours:
                    fixes[sysid - 1].append((msg.time_boot_ms, msg.lat, msg.lon, msg.alt, stamp))
            elif kind == "LOCAL_POSITION_NED":
                if ours:
                    samples[sysid - 1].append((msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.z))
            elif compid == COMPANION_COMPONENT:
                hold = parse_hold(msg.text)
                if hold is not None and hold.uav not in holders:
                    holders[hold.uav] = HolderRecord(hold.uav, hold.center_w_m, hold.t_s)
                t_formed = parse_formed(msg.text)
                if t_formed is not None and (formed is None or t_formed < formed):
                    formed = t_formed
                event = parse_unsafe(msg.text)
                if event is not None and event.uav == sysid:
                    unsafe.add((event.uav, event.neighbour, event.t_s))
    finally:
        conn.close()
    log.debug("%s: %d position samples, %d holders", path,
              sum(len(s) for s in samples.values()), len(holders))
    ordered = tuple(sorted(holders.values(), key=lambda h: h.t_found_s))
    for k, rows in fixes.items():
        rows = [r for r in rows if r[0] >= home_ms.get(k + 1, 0)]
        if rows:
            a = np.array(rows, dtype=float)
            boot = boot_unix_s.get(k + 1, float(np.min(a[:, 4] - a[:, 0] * 1e-3)))
            n, e, d = geo_to_ned(a[:, 1] * 1e-7, a[:, 2] * 1e-7, a[:, 3] * 1e-3,
                                 GeoPoint.of_origin(origin)).T
            t = a[:, 0] * 1e-3 + boot - epoch_unix_s
            samples[k] = list(zip(t, n, e, d))
    return samples, ordered, formed, unsafe, (first_stamp, last_stamp)


def _common_time_base(samples: dict[int, list], n_uav: int) -> tuple[np.ndarray, np.ndarray]:
    """(T,) union of all stamps and (T, N, 3) positions interpolated onto it (NaN outside a
    vehicle's samples and across its gaps longer than MAX_GAP_S)."""
    per_uav = {}
    for k, rows in samples.items():
        if rows:
            a = np.array(rows, dtype=float)
            _, first = np.unique(a[:, 0], return_index=True)  # a repeated stamp counts once
            per_uav[k] = a[first]
    t_s = np.unique(np.concatenate([a[:, 0] for a in per_uav.values()]))
    pos = np.full((t_s.size, n_uav, 3), np.nan)
    for k, a in per_uav.items():
        ts = a[:, 0]
        inside = (t_s >= ts[0]) & (t_s <= ts[-1])
        j = np.clip(np.searchsorted(ts, t_s, side="left"), 1, max(ts.size - 1, 1))
        gap = ts[j] - ts[j - 1] if ts.size > 1 else np.zeros_like(t_s)
        exact = np.isin(t_s, ts)
        ok = inside & ((gap <= MAX_GAP_S) | exact)
        for c in range(3):
            pos[ok, k, c] = np.interp(t_s[ok], ts, a[:, 1 + c])
    return t_s, pos
