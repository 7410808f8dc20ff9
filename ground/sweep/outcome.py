"""One world flown: the offline simulation on a Dask worker, and what the table keeps of it.

`fly_world` is the task a worker runs. It takes the scenario file's text (workers on another
machine share no files with the client), flies it with ground.offline.simulation.simulate,
summarises it with ground.report.summary.summarize and returns an `Outcome`: the table's
result columns and a Fig. 4 record thinned to about 1 Hz for the worst runs' thumbnails.

Success (issue 9): every maximum held by a distinct UAV (so M <= N) with the mean holding radius
within RADIUS_TOLERANCE of r_d.

A world's run ends MEASURED_ORBITS orbits after the hold of its M-th maximum (the mission is
done), or at its duration: the summary measures a holder's radius from one full orbit after its
hand-off, so the last holder settles for one orbit and is measured over the next. What was flown
until then is what the whole duration flies until then (ground.offline.simulation.simulate);
the separations, the filter's counts and the real-time factor are over the time flown.
"""

from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cloudtrack.scenario import parse_scenario
from ground.report.record import RunRecord
from ground.report.summary import min_separation, summarize

if TYPE_CHECKING:  # the simulation is imported on the worker only
    from ground.offline.simulation import OfflineRun

RADIUS_TOLERANCE = 0.05
"""|mean holding radius - r_d| / r_d of a held maximum for the run to succeed."""
MEASURED_ORBITS = 2
"""Orbits of the holding circle (2 pi r_d / V) flown after the last hold before a run ends: the
one the summary lets the holder settle in, and the one it measures."""
THUMBNAIL_RATE_HZ = 1.0
"""Sample rate of the record kept for the thumbnails."""


@dataclass(frozen=True)
class Outcome:
    """The result columns of one run (units in the names), and its thinned record."""

    world: int
    success: bool
    maxima_held: int
    holders_distinct: bool
    unmatched_holders: int
    """Hand-offs at a maximum already held (a patch found twice)."""
    radius_error_worst: float
    """max over maxima of |mean radius - r_d| / r_d; NaN when a maximum is not held or its
    holder has not completed the measured orbit."""
    radius_error_per_maximum: str
    """Per maximum, in the scenario's order, ';'-separated; 'nan' where not measured."""
    height_error_worst_m: float
    """max over maxima of |the holder's mean height above the maximum| on the measured orbit
    (not part of success: the issue's rule is the radius); NaN as radius_error_worst."""
    height_error_per_maximum_m: str
    """Per maximum, that height (signed: + above), ';'-separated; 'nan' where not measured."""
    t_hold_s_per_maximum: str
    """Per maximum, the hand-off time, ';'-separated; 'nan' where not held."""
    t_last_hold_s: float
    converged_t_s: float
    """First convergence of the whole formation; NaN if never."""
    min_separation_forming_m: float
    """Closest pair before the formation converged (the whole run if it never did)."""
    min_separation_after_m: float
    """Closest pair from convergence on; NaN if it never converged."""
    min_separation_physics_m: float
    """Closest pair at any physics step (the two above are at the control rate); NaN when the
    record was not flown here."""
    min_separation_physics_pair: str
    """Its UAV ids, 'i-j' ('' when not known)."""
    min_separation_physics_t_s: float
    """When it was, s."""
    safety_active_ticks: int
    """Follower ticks at which the safety filter changed Eq. (40)'s command."""
    unsafe_events: int
    """Times a follower's filter found no command keeping d_s (each onset once)."""
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float
    error: str
    """Why the run raised, '' if it did not (then everything else is NaN or 0)."""
    record: RunRecord | None = None

    def columns(self) -> dict[str, object]:
        return {k: v for k, v in self.__dict__.items() if k != "record"}


def fly_world(world: int, toml_text: str, path: str) -> Outcome:
    """Fly one world's scenario (its text; `path` only names it) and judge the run."""
    from ground.offline.simulation import simulate  # the heavy import happens on the worker

    wall0 = time.perf_counter()
    try:
        scenario = parse_scenario(tomllib.loads(toml_text), Path(path))
        g = scenario.guidance
        run = simulate(scenario, end_after_last_hold_s=MEASURED_ORBITS * 2.0 * math.pi
                       * g.holding_radius_m / g.speed_mps)
    except Exception as exc:  # a run that raises is a result of the sweep, not its end
        return failed_outcome(world, f"{type(exc).__name__}: {exc}", time.perf_counter() - wall0)
    return judge(world, run.record, time.perf_counter() - wall0, run)


def judge(world: int, record: RunRecord, wall_time_s: float,
          run: "OfflineRun | None" = None) -> Outcome:
    """The Outcome of a flown run; `run` (the simulation's own result) adds what the record at
    the control rate does not have: the closest pair at the physics rate, the filter's counts."""
    s = summarize(record)
    r_d = s["r_d_m"]
    errors, heights, t_holds, holders = [], [], [], []
    for m in s["maxima"]:
        hr = m["holding_radius_m"]
        errors.append(math.nan if hr is None else abs(hr["mean_m"] - r_d) / r_d)
        heights.append(math.nan if hr is None else hr["height_above_maximum_m"])
        t_holds.append(math.nan if m["t_found_s"] is None else m["t_found_s"])
        if m["holder"] is not None:
            holders.append(m["holder"])
    n_max = len(s["maxima"])
    distinct = len(set(holders)) == len(holders)
    worst, worst_height = _worst(errors), _worst([abs(h) for h in heights])
    success = (s["maxima_found"] == n_max and distinct and n_max <= s["n_uav"]
               and bool(np.all(np.array(errors) <= RADIUS_TOLERANCE)))
    conv = s["converged_t_s"]
    forming = min_separation(record, to_t_s=conv)
    after = s["separation_after_converged"]
    sim = s["sim_time_s"]
    return Outcome(
        world=world,
        success=bool(success),
        maxima_held=int(s["maxima_found"]),
        holders_distinct=bool(distinct),
        unmatched_holders=len(s["unmatched_holders"]),
        radius_error_worst=float(worst),
        radius_error_per_maximum=";".join(f"{e:.5f}" for e in errors),
        height_error_worst_m=float(worst_height),
        height_error_per_maximum_m=";".join(f"{h:.2f}" for h in heights),
        t_hold_s_per_maximum=";".join(f"{t:.2f}" for t in t_holds),
        t_last_hold_s=float(max(t_holds)) if t_holds else math.nan,
        converged_t_s=math.nan if conv is None else float(conv),
        min_separation_forming_m=math.nan if forming is None else forming["min_m"],
        min_separation_after_m=math.nan if after is None else after["min_m"],
        min_separation_physics_m=math.nan if run is None else float(run.min_separation_physics_m),
        min_separation_physics_pair=("" if run is None or run.min_separation_physics_pair is None
                                     else "-".join(map(str, run.min_separation_physics_pair))),
        min_separation_physics_t_s=math.nan if run is None else float(run.min_separation_physics_t_s),
        safety_active_ticks=0 if run is None else int(run.safety_active_ticks),
        unsafe_events=int(record.unsafe_events),
        sim_time_s=float(sim),
        wall_time_s=float(wall_time_s),
        real_time_factor=float(sim / wall_time_s) if wall_time_s > 0 else math.nan,
        error="",
        record=thin(record, THUMBNAIL_RATE_HZ),
    )


def _worst(values: list[float]) -> float:
    """The largest value; NaN when there is none or any is NaN (`max` alone returns whichever
    comes first against a NaN)."""
    return max(values) if values and not any(math.isnan(v) for v in values) else math.nan


def failed_outcome(world: int, error: str, wall_time_s: float) -> Outcome:
    nan = math.nan
    return Outcome(world, False, 0, False, 0, nan, "", nan, "", "", nan, nan, nan, nan, nan, "",
                   nan, 0, 0, nan, float(wall_time_s), nan, error)


def thin(record: RunRecord, rate_hz: float) -> RunRecord:
    """The record at about `rate_hz`, keeping the last sample."""
    if record.t_s.size < 3:
        return record
    dt = float(np.median(np.diff(record.t_s)))
    step = max(1, int(round(1.0 / (rate_hz * dt))))
    keep = np.unique(np.append(np.arange(0, record.t_s.size, step), record.t_s.size - 1))
    return replace(record, t_s=record.t_s[keep], pos_ned_m=record.pos_ned_m[keep])
