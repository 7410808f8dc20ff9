"""The safety layer: a filter between Eq. (40)'s nominal acceleration and the allocation
(Eq. 34) that keeps every pair at least d_s apart, changing the command as little as it can.

Why not a plain distance barrier. Eq. (40)'s repulsion, and a control barrier function on the
distance alone, act on how close a pair is now; a fixed-wing can neither stop nor turn inside
its turn radius V / omega_max, so by the time the distance says "too close" no command may be
left that helps (two UAVs closing head-on at 2 x 16 m/s cover 2 turn radii in 1.4 s). The
barrier here is on the *closest approach over a horizon* of the pair's predicted paths, each a
constant turn:

- every path (own candidates and neighbours alike) is the motion under a constant
  acceleration *in the velocity frame*: along-track dV/dt (the speed held in [v_min, v_max]:
  no stopping, the speed floor; with an airframe's speed lag, the allocation's floor law
  dV/dt >= (v_min - V) / tau, allocation.speed_floor_mps2) and a constant turn rate omega = |a_perp| / V in the plane of v
  and a_perp (a neighbour's a is the acceleration it reports, the one its limited command
  produces; a circling holder is predicted on its circle, a straight flyer on its line);
- h_j(a) = min over t in [0, T] of |p(t) - p_j(t)| - reach_j - d_s, where the paths are
  sampled every `step_s` and the minimum over each chord is taken exactly;
  reach_j is the radius of neighbour j's worst-case reachable set beyond its extrapolation
  (a stale neighbour: v_max x the time it was not extrapolated over; 0 for a fresh one);
- the horizon T = pi / (2 omega_max) is the time of a quarter turn at the rate limit: whatever
  the geometry, a quarter turn takes a fixed-wing off any track it was on (the escape from a
  head-on or a crossing is a heading change of at most 90 deg); a longer horizon only
  constrains on less certain predictions. Measured: with a half-turn horizon every UAV of a
  group predicted its right turn bringing it back across its own formation behind it, so it
  turned left into the other group's right turn (two groups meeting at 135 deg at v_min
  closed to 0.1 m); with the quarter turn 10.4 m;
- the acceptance margin is 2 v_max dt (one control period of the worst closing speed: the
  neighbours' states are a tick old and the command is held for a tick), and the sampling
  step keeps the chord error of both arcs (sagitta V step^2 omega / 8 each) below half of it.

The filter (per follower, vectorised over followers, candidates, neighbours and samples), a
backup ("gatekeeper") safety filter rather than a one-step barrier condition:

1. Gate: if no valid neighbour is within d_s + reach + margin + 2 v_max T (the farthest two
   UAVs can close over the horizon) and no ring is within reach, the nominal command is
   returned, the very array.
   Then the cheap bound (one.screen): a pair whose straight relative line, less
   what the two accelerations can bend the sampled paths by over dt + T ((A_i + A_j) t^2 / 2),
   stays outside its threshold cannot fail step 2's first check and is not predicted; when
   every pair is cleared (and no ring is near) the nominal command is returned as it is.
2. Accept: the nominal command (as Eq. 34's limits make of it) flown for one control period,
   then a backup manoeuvre from where it leads: first the nominal command held on, else any
   candidate turning right of it or straight on. When one keeps every threshold (d_s + margin;
   a pair already closer than that may not close further) the nominal command is returned
   unchanged, bit for bit: Eq. (40) stays the law while an escape exists.
3. Otherwise the command is chosen from candidates within the limits: turn rates across
   [-omega_max, omega_max] times vertical accelerations {the nominal's, as far as the rate
   limit leaves room; all of that room in the vertical rule's sense} times along-track
   accelerations {nominal, full brake, full thrust} (the airframe's own: drag V^2 with the
   throttle closed, thrust - drag V^2 at full throttle; the speed floor v_min holds in the
   prediction: a fixed-wing cannot stop). Tiers in order: every threshold (rings included),
   the pairs' thresholds, d_s on every pair; within a tier right turns (relative to the
   nominal) before left ones, then the one nearest the nominal acceleration, refined towards
   the nominal on the segment between them. This is the QP "min |a - a_nom|^2 subject to
   h_j(a) >= 0", solved by enumeration because h_j is not affine in a for a turning vehicle.
   The right-turn rule is the rule of the air: two UAVs resolving one conflict at once, each
   predicting the other on its present path, would otherwise mirror each other's last choice
   tick after tick (measured: a 135 deg crossing at 16 m/s closed to 0.04 m; with the rule
   11.5 m). The vertical rule (candidates.vertical_sense, against the neighbour closest under
   the nominal command) is its third dimension: of a pair the one with the larger velocity
   along a fixed horizontal axis may climb, the other descend. It is what two formations
   need that meet in the same plane: the paper's triangle flies its three tracks 20 m = 2 d_s
   apart, so two of them head-on can interleave their tracks at d_s at best, and only if
   every UAV shifts by exactly d_s / 2 (measured without it: 9.51 m head-on at v_min, 9.74 m
   and 9.97 m crossing at 135 deg, every tick from the first conflict flagged unsafe; with
   it 10.96 m, 11.51 m, 11.02 m).
4. When no candidate keeps every pair at d_s, the least-bad one (the largest smallest
   predicted separation, ties to the nearest the nominal) is returned and the follower is
   flagged `unsafe` (the caller counts, logs and reports it).

Deconfliction by rule: a holder's circle (centre, r_d, drifting with the wind) is known to
everyone (`Rings`). Before the filter, `roundabout` routes a searcher whose way enters the disc
r_d + 2 (d_s + margin) around it, clockwise as every holder flies; in the filter the circle is a
wall for those outside it (d_s + margin from the circle, the torus distance: above or below the
circle's altitude it may be crossed). The group that released the holder starts on the circle
and is not bound by it (control.tick.holding_rings); the rings are a plan, so they never make a
command `unsafe`: when only the pair constraints can be met, the wall gives way.

Modules: `params` (the constants, derived from the airframe; the rings; the result),
`prediction` (the predicted paths and the closest approach, vectorised), `one` (steps 1-2 for
one follower in plain floats: the gate, the cheap bound, the nominal command held; at a
daemon's size numpy's per-call overhead is the cost), `candidates` (the commands tried and the
rule that ranks them), `filter` (the filter itself), `roundabout` (the rule that routes a
searcher around a holder's circle before the filter).

Numpy and plain floats, no I/O, no clock.
"""

from companion.control.safety.filter import filter_acceleration
from companion.control.safety.params import Rings, SafetyParams, SafetyResult

__all__ = ["Rings", "SafetyParams", "SafetyResult", "filter_acceleration"]
