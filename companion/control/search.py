"""Expanding-square search: what the leader flies while the gradient carries no direction.

Far from every maximum a sum of Gaussians (Eq. 23) has a gradient of order exp(-d^2 / sigma^2);
with sensor noise it points nowhere beyond a few sigma (DESIGN.md, "Known slips"). The paper
assumes the gradient is always usable; this module supplies the behaviour for when it is not.

The pattern lives in the wind frame (the cloud's frame, so that it sweeps the cloud and not the
ground). Legs have lengths L, L, 2L, 2L, 3L, 3L, ... and after each leg the heading turns by
+90 deg: clockwise seen from above in NED (chi grows from x^w = north towards y^w = east), so
from a first leg flown north the pattern goes north, east, south, west, north, ...

Each leg is flown as a heading; it ends once the leader has made good the leg's length along
the leg's direction, measured from where the leg began, and the next leg begins where the leader
is then. The pattern therefore follows the path the leader really flew (its turns have a finite
radius) instead of corners it cannot reach.

A lone searcher may *weave*: chi_d = leg heading + weave cos(2 pi s / wavelength), s the
distance made good along the leg, which swings it weave wavelength / 2 pi to either side of the
leg's line (the cosine centres the swing on the line; that is the path of a heading flown
exactly: the leader's heading loop passes less of it, and mission_params.lone_weave commands for
that). One UAV flying straight samples the cloud along a line only, which leaves the cross-track
gradient unknown (companion.control.estimation), so it could never become significant; weaving
spreads the samples across the track. Pure functions; time and position are arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cloudtrack.geometry import wrap_pi

TURN_RAD = math.pi / 2.0
"""Heading change at the end of each leg: +90 deg, clockwise seen from above in NED."""


@dataclass(frozen=True)
class SearchState:
    origin_w_m: np.ndarray
    """Where the search started, wind frame, shape (3,)."""
    heading0_rad: float
    """Heading of the first leg, wind frame (x^w towards y^w positive)."""
    leg_index: int
    """0 for the first leg; leg k has length leg_length_m * (k // 2 + 1)."""
    leg_start_w_m: np.ndarray
    """Where the current leg began, wind frame, shape (3,)."""
    leg_length_m: float
    """L: the first leg's length, and the growth of the legs every two turns."""
    t_start_s: float
    """Sim time at which the search started."""
    weave_rad: float = 0.0
    """Amplitude of the heading weave about the leg heading (0: straight legs)."""
    weave_wavelength_m: float = 1.0
    """Distance along the leg of one weave period."""

    @property
    def heading_rad(self) -> float:
        """Heading of the current leg, wrapped to (-pi, pi]."""
        return wrap_pi(self.heading0_rad + self.leg_index * TURN_RAD)

    @property
    def current_leg_m(self) -> float:
        """Length of the current leg: L, L, 2L, 2L, 3L, ..."""
        return self.leg_length_m * (self.leg_index // 2 + 1)


def start_search(pos_w: np.ndarray, heading_rad: float, leg_m: float, t_s: float,
                 weave_rad: float = 0.0, weave_wavelength_m: float = 1.0) -> SearchState:
    """A search whose first leg starts at `pos_w` (wind frame) and flies `heading_rad`,
    weaving by `weave_rad` every `weave_wavelength_m` along the leg."""
    if not leg_m > 0.0:
        raise ValueError(f"search leg length must be > 0 m, got {leg_m!r}")
    if not (0.0 <= weave_rad < math.pi / 2 and weave_wavelength_m > 0.0):
        raise ValueError(f"weave must be in [0, pi/2) rad over a wavelength > 0 m, got "
                         f"{weave_rad!r} rad over {weave_wavelength_m!r} m")
    p = np.array(pos_w, dtype=float).reshape(3)
    p.setflags(write=False)
    return SearchState(
        origin_w_m=p,
        heading0_rad=wrap_pi(float(heading_rad)),
        leg_index=0,
        leg_start_w_m=p,
        leg_length_m=float(leg_m),
        t_start_s=float(t_s),
        weave_rad=float(weave_rad),
        weave_wavelength_m=float(weave_wavelength_m),
    )


def ring_search(centre_w: np.ndarray, pos_w: np.ndarray, leg_m: float, t_s: float,
                weave_rad: float = 0.0, weave_wavelength_m: float = 1.0) -> SearchState:
    """The expanding square about `centre_w`, joined at the ring through `pos_w` (wind frame).

    Flown from the start, the square's leg 4k + 1 ends at (k + 1) L (e0 + e1) from its origin
    (e0 the first leg's direction, e1 a quarter turn on), a corner of ring k + 1, which the
    next four legs (2 (k + 1) L, 2 (k + 1) L, (2k + 3) L, (2k + 3) L) fly round the origin and
    one track further out. So a leader at distance r from the centre is put on such a corner:
    e0 at 45 deg short of its bearing from the centre, so that it lies at a (e0 + e1) with
    a = r / sqrt(2); ring n = max(1, round(a / L)), leg 4n - 2 beginning where it is. That
    ring's sides lie a and 2 n L - a from the centre, within L of the leader's a and at least
    L / 2 clear of the centre, and the rings after grow a track at a time: the rings stay the
    centre's, where a new square begun at the leader rings the leader and reaches the far side
    of the centre only once its rings are as wide as the leader was far out. (The next ring
    out, n = ceil(a / L), never comes nearer the centre than the leader, but it leaves up to a
    track unflown inside: seed 3's world 2 held 2 of its 3 maxima with it, 3 of 3 with this.)"""
    state = start_search(centre_w, 0.0, leg_m, t_s, weave_rad, weave_wavelength_m)
    p = np.array(pos_w, dtype=float).reshape(3)
    p.setflags(write=False)
    d = p[:2] - state.origin_w_m[:2]
    n = max(1, round(math.hypot(d[0], d[1]) / (math.sqrt(2.0) * leg_m)))
    return replace(state, heading0_rad=wrap_pi(math.atan2(d[1], d[0]) - math.pi / 4),
                   leg_index=4 * n - 2, leg_start_w_m=p)


def leg_progress_m(state: SearchState, pos_w: np.ndarray) -> float:
    """Distance made good along the current leg's direction since the leg began."""
    chi = state.heading_rad
    d = np.asarray(pos_w, dtype=float)[:2] - state.leg_start_w_m[:2]
    return float(d[0] * math.cos(chi) + d[1] * math.sin(chi))


def heading_at(state: SearchState, pos_w: np.ndarray) -> float:
    """chi_d at `pos_w` on the current leg: the leg heading plus the weave, wrapped."""
    if state.weave_rad == 0.0:
        return state.heading_rad
    phase = 2.0 * math.pi * leg_progress_m(state, pos_w) / state.weave_wavelength_m
    return wrap_pi(state.heading_rad + state.weave_rad * math.cos(phase))


def search_heading(state: SearchState, pos_w: np.ndarray) -> tuple[SearchState, float]:
    """Advance the pattern to the leader's position `pos_w` (wind frame); the heading to fly.

    Returns the (possibly next-leg) state and chi_d in rad, wind frame. At most one turn per
    call: a leg always begins where the leader is when the previous one ended.
    """
    if leg_progress_m(state, pos_w) >= state.current_leg_m:
        p = np.array(pos_w, dtype=float).reshape(3)
        p.setflags(write=False)
        state = replace(state, leg_index=state.leg_index + 1, leg_start_w_m=p)
    return state, heading_at(state, pos_w)
