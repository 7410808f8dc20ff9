"""The mission as a pure state machine over groups: search -> track -> hold / hand-off -> search.

A *group* is a set of UAVs flying one formation around one virtual leader. At the start every
UAV is in group 0. Each group is in one `Phase`:

- SEARCH: the gradient carries no usable direction (Section 3.1 assumes it always does; with
  sensor noise it does not beyond a few sigma): the leader flies an expanding square
  (companion.control.search). The group goes to TRACK as soon as the gradient is significant
  (`GradientEstimate.significant(z)`) where the field it follows is positive (`_may_hold_a_maximum`),
  except during the forced leg after a release (below).
- TRACK: the leader follows the gradient into the holding circle (Eq. 11-26). If the gradient
  stays insignificant for `lost_time_s` the group returns to SEARCH. The group has *converged*
  when its maximum estimates p_m = p_l + r_d grad / |grad| (Section 3.1) have stayed within
  `converge_tol_m` of their mean for `converge_time_s`, and every follower within
  `converge_tol_m` of its desired position all that time. Then one UAV stays (the *holder*) and
  the others are released (the *hand-off*); a group of one goes to HOLD itself.
- HOLD: a single UAV circling its found maximum for good.

Hand-off. The holder is the last UAV of the group in formation order (`holder_policy = "last"`,
Section 6: F3 stays at the first maximum, F2 at the second) or the first, unless a mission
script asked for a UAV of the group (`handoff_request`), which overrides the policy. The found
patch is centred at the mean of the recent p_m estimates, its amplitude and sigma the mean of
`guidance.patch_estimate` on the circle (Eq. 23-24). The holder gets a group of its own, phase
HOLD, whose id is the holder's UAV id (unique: a UAV holds once and for good, UAV ids start at 1
and the first group is 0; a group of one that converges keeps its id and holds itself). The
orchestration (companion.control.orchestration) gives it a leader of its own from the holder's
vehicle state, and formation offset 0 (DESIGN.md). The rest keep the group id, subtract `cancel_scale` times the patch from the field
they follow (Section 3.1's repulsive field; cancelling exactly the estimate leaves a residual
that can trap them, 1.2x does not) and leave on a forced leg.

Release policy: which maximum comes next. Two maxima can be equally near the one just found (the
paper's (200, 100) and (-200, 100) are both 360 m from (0, -200)); which one the searchers'
gradient leads to would then depend on the phase at which they leave the circle. So after every
release the searchers first fly a straight forced leg, ignoring the gradient, until they are
`leave_margin_m` (default r_d + 1 sigma of the found patch) past the found centre along that leg.
The leg's heading is `search_heading_deg[k]` for the k-th release (k = 0, 1, ...; wind frame)
when the list has one, else the heading of approach: the bearing from where the group acquired
the gradient to the found centre, so the searchers carry on in the direction they came. The next
maximum is then the one whose basin the leg ends in (or the nearest one the gradient and the
expanding-square search lead to: a square about the found patch, its tracks 2 sigma + W apart
for the narrowest sigma the scenario expects, MissionParams.search_leg_for), independent of the
release phase.
`search_heading_deg` thus decides the order of the maxima; without it the searchers keep going.

Everything here is pure: no I/O, no clock (time is `obs.t_s`), immutable states in and out.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import numpy as np

from companion.control.convergence import ConvergenceWindow, add_estimate
from companion.control.estimation import GradientEstimate
from companion.control.gradient_gate import usable
from companion.control.guidance import maximum_estimate, patch_estimate
from companion.control.leader import LeaderState
from companion.control.mission_params import MissionParams, MissionParamsError  # mission.MissionParams
from cloudtrack.geometry import wrap_pi
from companion.control.search import (
    SearchState,
    heading_at,
    leg_progress_m,
    ring_search,
    search_heading,
    start_search,
)

FIRST_GROUP_ID = 0
"""The group of every UAV at the start; a holder's group takes the holder's UAV id (>= 1)."""


class Phase(enum.Enum):
    SEARCH = "search"
    TRACK = "track"
    HOLD = "hold"


@dataclass(frozen=True)
class FoundPatch:
    center_w_m: np.ndarray
    """Estimated maximum p_m, wind frame, shape (3,)."""
    amplitude: float
    """A of Eq. (23) (density units); in `GroupState.cancelled` already times cancel_scale."""
    sigma_m: float
    """sigma of Eq. (23)."""
    holder: int
    """UAV id of the UAV that stays at this maximum."""
    t_found_s: float
    """Sim time of the hand-off."""
    altitude_se_m: float = math.inf
    """Standard error of center_w_m[2]: inf where the group's fit did not observe g_z (a flat
    formation, whose maximum estimates lie at its leader's altitude; `altitude_se_m`)."""


@dataclass(frozen=True)
class ForcedLeg:
    """The straight leg after a release, flown whatever the gradient says."""

    heading_rad: float
    """Wind frame."""
    center_w_m: np.ndarray
    """The found patch's centre, shape (3,)."""
    margin_m: float
    """The leg ends this far past the centre, measured along the heading."""

    def done(self, pos_w: np.ndarray) -> bool:
        d = np.asarray(pos_w, dtype=float)[:2] - self.center_w_m[:2]
        return float(d[0] * math.cos(self.heading_rad) + d[1] * math.sin(self.heading_rad)) >= self.margin_m


@dataclass(frozen=True)
class GroupState:
    group_id: int
    members: tuple[int, ...]
    """UAV ids in formation order."""
    phase: Phase
    cancelled: tuple[FoundPatch, ...] = ()
    """Patches this group subtracts from what it measures, amplitudes already scaled."""
    search: SearchState | None = None
    releases: int = 0
    """Hand-offs this group has made so far."""
    holding: FoundPatch | None = None
    """HOLD: the patch circled."""
    forced_leg: ForcedLeg | None = None
    """SEARCH right after a release: the leg flown before the gradient counts again."""
    acquired_w_m: np.ndarray | None = None
    """Leader position where the gradient was last acquired (heading of approach)."""
    lost_since_s: float | None = None
    """TRACK: since when the gradient has been insignificant."""
    estimate_w_m: np.ndarray | None = None
    """TRACK: the latest maximum estimate p_m (Section 3.1), steered for while the gradient is
    insignificant."""
    window: ConvergenceWindow | None = None
    """TRACK: convergence bookkeeping."""
    requested_holder: int | None = None
    """A mission script's accepted hand-off request: this UAV holds the next maximum."""
    pending: "PendingRelease | None" = None
    """TRACK after convergence: the hand-off waits for the leader to head the release heading."""


@dataclass(frozen=True)
class PendingRelease:
    """A converged group keeps circling until its leader heads `heading_rad` along the circle,
    then splits: the searchers leave on the tangent, with no turn that would sweep the formation
    back across the holder, and the holder leaves its slot only then."""

    patch: FoundPatch
    """The found patch (holder filled in at the split, so a late request still counts)."""
    heading_rad: float
    """Release heading, wind frame."""


@dataclass(frozen=True)
class GroupObservation:
    t_s: float
    leader: LeaderState
    grad: GradientEstimate
    """Of the field the group follows: measured minus its cancelled patches."""
    density: float
    """Estimated density at the leader, minus the cancelled patches."""
    formation_error_m: float
    """max over members of |p - p_d|."""
    present: frozenset[int] | None = None
    """The members whose states are fresh (None: all): only they can be named holder."""


@dataclass(frozen=True)
class MissionEvent:
    kind: str
    """gradient_acquired, gradient_lost, converged, handoff, hold, handoff_refused, and
    released (the forced leg after a hand-off is over: the gradient counts again)."""
    t_s: float
    group_id: int
    uav: int | None
    patch: FoundPatch | None
    text: str
    """A short human log line."""


@dataclass(frozen=True)
class MissionStep:
    groups: tuple[GroupState, ...]
    """The group's successor(s): one, or after a hand-off the remaining group, then the holder's."""
    events: tuple[MissionEvent, ...]


@dataclass(frozen=True)
class TrackGradient:
    """Follow the gradient: guidance.track_gradient(leader, grad_w, ...)."""

    grad_w: np.ndarray


@dataclass(frozen=True)
class FlyHeading:
    """Fly a heading: guidance.fly_heading(leader, chi_d_rad, gamma_d_rad, ...)."""

    chi_d_rad: float
    gamma_d_rad: float = 0.0


LeaderCommand = TrackGradient | FlyHeading


def initial_groups(n_uav: int) -> tuple[GroupState, ...]:
    """One group of every UAV (ids 1..n_uav in formation order); SEARCH or TRACK is decided at
    the first step from the gradient."""
    if n_uav < 1:
        raise MissionParamsError("n_uav", f"must be >= 1, got {n_uav}")
    return (GroupState(group_id=FIRST_GROUP_ID, members=tuple(range(1, n_uav + 1)), phase=Phase.SEARCH),)


def step_group(group: GroupState, obs: GroupObservation, params: MissionParams,
               handoff_request: int | None = None) -> MissionStep:
    """One mission step of `group` given what it observes at obs.t_s.

    `handoff_request`: a UAV id a mission script wants to stay at the next maximum; refused
    (event "handoff_refused") when not in this group or when the group holds already.
    """
    events: list[MissionEvent] = []
    if handoff_request is not None:
        group = _request_holder(group, int(handoff_request), obs.t_s, events)
    if group.phase is Phase.HOLD:
        return MissionStep((group,), tuple(events))
    significant = usable(obs.grad, obs.leader.pos_w_m, group.cancelled, params)
    if group.phase is Phase.SEARCH:
        groups = (_step_search(group, obs, params, significant, events),)
    else:
        groups = _step_track(group, obs, params, significant, events)
    return MissionStep(groups, tuple(events))


def leader_command(group: GroupState, obs: GroupObservation, params: MissionParams) -> LeaderCommand:
    """What the group's leader flies at obs.t_s, for the group as step_group left it.

    TRACK and HOLD follow the gradient while it is significant. When it is not (a lone UAV flying
    straight, or circling level, cannot always tell it; estimation.py) they steer by the model:
    towards the found patch (HOLD) or the latest maximum estimate (TRACK), the direction Eq. (24)
    gives for a patch centred there; TRACK without an estimate yet holds its course. SEARCH
    flies the forced leg or the search leg, level (gamma_d = 0).
    """
    if group.phase is not Phase.SEARCH and usable(obs.grad, obs.leader.pos_w_m, group.cancelled, params):
        return TrackGradient(np.asarray(obs.grad.grad_w, dtype=float))
    if group.phase is Phase.HOLD:
        return TrackGradient(group.holding.center_w_m - obs.leader.pos_w_m)
    if group.phase is Phase.TRACK:
        if group.estimate_w_m is not None:
            return TrackGradient(group.estimate_w_m - obs.leader.pos_w_m)
        return FlyHeading(obs.leader.chi)
    if group.forced_leg is not None:
        return FlyHeading(group.forced_leg.heading_rad)
    if group.search is not None:
        return FlyHeading(heading_at(group.search, obs.leader.pos_w_m))
    return FlyHeading(obs.leader.chi)


# --------------------------------------------------------------------------- transitions


def _event(events: list[MissionEvent], kind: str, t_s: float, group_id: int, text: str,
           uav: int | None = None, patch: FoundPatch | None = None) -> None:
    events.append(MissionEvent(kind, float(t_s), group_id, uav, patch, text))


def _fmt(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.1f}" for x in p) + ")"


def _request_holder(group: GroupState, uav: int, t_s: float, events: list[MissionEvent]) -> GroupState:
    if group.phase is Phase.HOLD or uav not in group.members:
        why = (f"group {group.group_id} holds already" if group.phase is Phase.HOLD else
               f"not in group {group.group_id} (members {', '.join(map(str, group.members))})")
        _event(events, "handoff_refused", t_s, group.group_id, uav=uav,
               text=f"hand-off request for UAV {uav} refused: {why}")
        return group
    return replace(group, requested_holder=uav)


def _step_search(group: GroupState, obs: GroupObservation, params: MissionParams,
                 significant: bool, events: list[MissionEvent]) -> GroupState:
    pos, t = obs.leader.pos_w_m, obs.t_s
    if group.forced_leg is not None:
        leg = group.forced_leg
        if not leg.done(pos):
            return group
        group = replace(group, forced_leg=None,
                        search=_start_search(group, obs, params, leg.center_w_m, leg.heading_rad))
        _event(events, "released", t, group.group_id,
               text=f"group {group.group_id} past the found maximum at {_fmt(pos)}: searching")
    if significant and _may_hold_a_maximum(obs):
        _event(events, "gradient_acquired", t, group.group_id,
               text=f"group {group.group_id} acquired the gradient at {_fmt(pos)}")
        return replace(group, phase=Phase.TRACK, search=None, acquired_w_m=_frozen(pos),
                       lost_since_s=None, window=None, estimate_w_m=None)
    search, _ = search_heading(group.search or _start_search(group, obs, params), pos)
    return replace(group, search=search)


def _step_track(group: GroupState, obs: GroupObservation, params: MissionParams,
                significant: bool, events: list[MissionEvent]) -> tuple[GroupState, ...]:
    pos, t = obs.leader.pos_w_m, obs.t_s
    if group.pending is not None:
        off = abs(wrap_pi(obs.leader.chi - group.pending.heading_rad))
        return _split(group, obs, params, events) if off <= params.release_heading_tol_rad else (group,)
    if not significant:  # no estimate this step; the window neither grows nor restarts
        lost_since = t if group.lost_since_s is None else group.lost_since_s
        if t - lost_since < params.lost_time_s:
            return (replace(group, lost_since_s=lost_since),)
        _event(events, "gradient_lost", t, group.group_id,
               text=f"group {group.group_id} lost the gradient at {_fmt(pos)}: searching")
        return (replace(group, phase=Phase.SEARCH, search=_search_after_loss(group, obs, params),
                        lost_since_s=None, window=None, estimate_w_m=None),)
    r_d, grad_w = params.holding_radius_m, np.asarray(obs.grad.grad_w, dtype=float)
    group = replace(group, lost_since_s=None, estimate_w_m=_frozen(maximum_estimate(pos, grad_w, r_d)))
    if obs.formation_error_m >= params.converge_tol_m or not _may_hold_a_maximum(obs):
        # formation not in place, or no maximum here
        return (replace(group, window=None),)
    with np.errstate(over="ignore"):
        amplitude, sigma = patch_estimate(obs.density, grad_w, r_d)  # Eq. (23)-(24)
    if not (np.isfinite(amplitude) and np.isfinite(sigma)):  # no Gaussian patch fits here
        return (replace(group, window=None),)
    window = add_estimate(group.window, t, group.estimate_w_m, amplitude, sigma,
                          estimate_tolerance_m(obs.grad, params), params.converge_time_s)
    group = replace(group, window=window)
    if window.stable_for_s() < params.converge_time_s:
        return (group,)
    return _converged(group, obs, params, events)


def estimate_tolerance_m(grad: GradientEstimate, params: MissionParams) -> float:
    """How far the maximum estimates p_m = p_l + r_d grad / |grad| may scatter and still
    agree: converge_tol, or two standard errors of one estimate where that is wider. A
    gradient `snr` standard errors clear of zero points within about 1 / snr rad, so p_m
    scatters by r_d / snr: 20 m for a 117 m circle read at snr 6 (3 % noise), where bins held
    to 5 m never agreed for 40 s and the group circled till the end. The oracle (snr
    infinite) and a clear measured gradient keep converge_tol."""
    snr = grad.snr
    spread = params.holding_radius_m / snr if snr > 0.0 else math.inf
    return max(params.converge_tol_m, ESTIMATE_AGREEMENT_SE * spread)


def altitude_se_m(grad: GradientEstimate, r_d_m: float) -> float:
    """Standard error of the altitude of one maximum estimate p_m = p_l + r_d grad / |grad|
    (Section 3.1): r_d se(g_z) / |grad| (the error of g_z / |grad| to first order, the
    horizontal components' share being second order on the circle, where g_z is small); inf
    where the fit does not observe g_z (its p_m then lies at the leader's altitude, which says
    nothing of the maximum's). The found centre is the mean of many such estimates, so this
    overstates its error: a holder weighs that altitude no more than one estimate
    (companion.control.weave.with_vertical)."""
    g = float(np.linalg.norm(grad.grad_w))
    se = float(grad.stderr_w[2])
    if not (grad.vertical_observable and math.isfinite(se) and g > 0.0):
        return math.inf
    return r_d_m * se / g


ESTIMATE_AGREEMENT_SE = 2.0
"""Estimates within this many of their standard errors of each other are not told apart."""


def _converged(group: GroupState, obs: GroupObservation, params: MissionParams,
               events: list[MissionEvent]) -> tuple[GroupState, ...]:
    t, w = obs.t_s, group.window
    patch = FoundPatch(_frozen(w.center_w_m()), float(w.amplitude.mean()),
                       float(w.sigma_m.mean()), _holder(group, obs, params), float(t),
                       altitude_se_m(obs.grad, params.holding_radius_m))
    _event(events, "converged", t, group.group_id, patch=patch,
           text=f"group {group.group_id} converged on a maximum at {_fmt(patch.center_w_m)} "
                f"(A {patch.amplitude:.1f}, sigma {patch.sigma_m:.1f} m)")
    if len(group.members) == 1:
        alone = replace(group, phase=Phase.HOLD, holding=patch, window=None, requested_holder=None)
        _event(events, "hold", t, alone.group_id, uav=patch.holder, patch=patch,
               text=f"UAV {patch.holder} holds the maximum at {_fmt(patch.center_w_m)}")
        return (alone,)
    heading = _release_heading(group, patch, obs, params)
    return (replace(group, window=None, pending=PendingRelease(patch, heading)),)


def _split(group: GroupState, obs: GroupObservation, params: MissionParams,
           events: list[MissionEvent]) -> tuple[GroupState, GroupState]:
    """The hand-off: the holder gets a group of its own, the rest leave on the forced leg."""
    t, heading = obs.t_s, group.pending.heading_rad
    holder = _holder(group, obs, params)
    patch = replace(group.pending.patch, holder=holder, t_found_s=float(t))
    hold = GroupState(group_id=holder, members=(holder,), phase=Phase.HOLD,
                      cancelled=group.cancelled, holding=patch)
    margin = params.leave_margin_for(patch.sigma_m)
    remaining = replace(
        group,
        members=tuple(m for m in group.members if m != holder),
        phase=Phase.SEARCH,
        cancelled=group.cancelled + (replace(patch, amplitude=patch.amplitude * params.cancel_scale),),
        search=None,
        releases=group.releases + 1,
        forced_leg=ForcedLeg(heading, patch.center_w_m, float(margin)),
        acquired_w_m=None,
        lost_since_s=None,
        estimate_w_m=None,
        window=None,
        requested_holder=None,
        pending=None,
    )
    why = "requested" if group.requested_holder == holder else f"policy {params.holder_policy}"
    _event(events, "handoff", t, group.group_id, uav=holder, patch=patch,
           text=f"hand-off: UAV {holder} stays ({why}); UAVs {', '.join(map(str, remaining.members))} "
                f"leave heading {math.degrees(heading):.0f} deg")
    _event(events, "hold", t, hold.group_id, uav=holder, patch=patch,
           text=f"UAV {holder} holds the maximum at {_fmt(patch.center_w_m)}")
    return remaining, hold


def _start_search(group: GroupState, obs: GroupObservation, params: MissionParams,
                  origin_w_m: np.ndarray | None = None,
                  heading_rad: float | None = None) -> SearchState:
    """An expanding square about `origin_w_m` (default the leader), its first leg on
    `heading_rad` (default the leader's), its tracks spaced for the narrowest patch width
    the scenario expects and the group's own width (MissionParams.search_leg_for); a group
    of one weaves.

    After a release the square is centred on the found patch, not on where the forced leg
    ends: the next patch lies some sigma from the found one in a direction nobody knows, and
    the square's rings about the found centre (S, 2S, ... out) reach every direction alike,
    where rings about the leg's end (r_d + sigma past the centre) reach the far side of the
    found patch one ring later. Where the leader is still on the first leg (its progress is
    measured from the origin), it flies on, so nothing turns back to the centre first; where
    it has already made that leg good (a forced leg r_d + sigma longer than S, a lead lost
    far out), it joins the square about the origin at the ring it has reached
    (search.ring_search): a new square begun there would ring the leader, not the patch."""
    weave = math.radians(params.lone_weave_deg) if len(group.members) == 1 else 0.0
    leg = params.search_leg_for(group.members)
    origin = obs.leader.pos_w_m if origin_w_m is None else origin_w_m
    heading = obs.leader.chi if heading_rad is None else heading_rad
    search = start_search(origin, heading, leg, obs.t_s, weave, params.weave_wavelength_m)
    if leg_progress_m(search, obs.leader.pos_w_m) < leg:
        return search
    return ring_search(origin, obs.leader.pos_w_m, leg, obs.t_s, weave, params.weave_wavelength_m)


def _may_hold_a_maximum(obs: GroupObservation) -> bool:
    """Whether the field the group follows (measured minus its cancelled patches) can have a
    maximum at the leader: only where it is positive. Where it is not, a held patch is
    cancelled by more than it holds (its amplitude over-estimated, or times cancel_scale), and
    that hole's gradient points away from the held centre, never to a maximum: a searcher that
    took it as the next patch's would track outwards until the hole's slope fades, lose it,
    start its square about the held patch again and be pushed out again, for good."""
    return obs.density > 0.0


def _search_after_loss(group: GroupState, obs: GroupObservation, params: MissionParams) -> SearchState:
    """The search a tracking group goes back to when its gradient is lost: before any release
    an expanding square from the leader; after one, the square about the last found patch
    (`_start_search`), its first leg along the bearing from that patch to the leader, joined
    at the ring the leader has reached where that is past the first leg. Robustness seed 1's
    world 9: a stacked pair tracked a lead round its third patch 720 m out and lost it four
    times, and each time a square begun at the leader ringed that spot; in 2 600 s its rings
    never reached the two patches 1.3-2 km on the far side of the third."""
    if not group.cancelled:
        return _start_search(group, obs, params)
    centre = group.cancelled[-1].center_w_m
    d = obs.leader.pos_w_m[:2] - centre[:2]
    return _start_search(group, obs, params, centre, math.atan2(d[1], d[0]))


def _holder(group: GroupState, obs: GroupObservation, params: MissionParams) -> int:
    """The requested holder, else the policy's, of the members present (a UAV whose state is
    stale, e.g. whose daemon died, is never named; the leader node itself is always present)."""
    present = obs.present
    members = [m for m in group.members if present is None or m in present] or list(group.members)
    if group.requested_holder in members:
        return group.requested_holder
    return params.policy_holder(tuple(members))


def _release_heading(group: GroupState, patch: FoundPatch, obs: GroupObservation,
                     params: MissionParams) -> float:
    """search_heading_deg[k] for the k-th release, else the bearing of approach (module doc)."""
    if group.releases < len(params.search_heading_deg):
        return math.radians(params.search_heading_deg[group.releases])
    if group.acquired_w_m is not None:
        d = patch.center_w_m[:2] - group.acquired_w_m[:2]
        if np.hypot(*d) > params.converge_tol_m:
            return math.atan2(d[1], d[0])
    return obs.leader.chi


def _frozen(p: np.ndarray) -> np.ndarray:
    a = np.array(p, dtype=float).reshape(3)
    a.setflags(write=False)
    return a
