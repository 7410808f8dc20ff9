"""Which maxima of a world the holding law can circle at r_d: those whose holding circle no
neighbouring patch crosses.

The leader holds a maximum by Eq. (13) on the line of sight of Eq. (25): it loiters at r_d about
the point the gradient points at, and the mission takes that point, p_m = p_l + r_d grad / |grad|
(Section 3.1), for the maximum: the group converges when these estimates agree, and the found
centre is their mean. About a lone patch (Eq. 23) the gradient on the circle of radius r_d points
at its centre (Eq. 24), so every estimate is the centre. A neighbour j adds its own slope,
2 d_j P_j / sigma_j^2 towards itself at a point d_j from it; where that rivals the maximum's
own, 2 r_d P_i / sigma_i^2 on its circle, the estimates taken round the circle leave the
maximum, and the leader, turning about them, circles both patches (two equal patches: once
their holding circles overlap, D < 2 r_d, the gradient vanishes where they touch). No gradient
estimate helps, for the exact one does the same: seed 1's world 17 flown on the oracle, the
seven UAVs left circled its two patches 249 m apart (sigma 84 and 88 m, r_d 198 m) 93-385 m
from the first for the last 1035 s of the run and never converged.

`crossed_maxima` names a maximum *crossed* where those estimates, round its circle at its
altitude in the cloud itself, lie farther from it on average than the sweep's own tolerance on
the holding radius (outcome.RADIUS_TOLERANCE r_d): its holder could not be measured within it
even were the group to converge. In seed 1's worlds 0-19 the crossed maxima scatter by 37-89 %
of r_d, every other one by 1.4 % or less. `WorldParams.maxima_crossed` names them for each
world of a sweep; the sweep's verdict is the issue's all the same (every maximum held), the
column says which of its misses the holding law cannot fly.
"""

from __future__ import annotations

import math

import numpy as np

from cloudtrack.scenario import Scenario
from companion.control.field import GaussianField
from companion.control.frames import WindFrame
from ground.sweep.outcome import RADIUS_TOLERANCE

ARC_STEPS_PER_SIGMA = 10
"""The circle is sampled every sigma_min / ARC_STEPS_PER_SIGMA of arc: a neighbour turns the
gradient over an arc about its own width, so every one is seen at ten points or more."""


def crossed_maxima(scenario: Scenario, holding_radius_m: float | None = None) -> tuple[int, ...]:
    """Indices (the scenario's order) of the maxima whose holding circle, of holding_radius_m
    (default the scenario's r_d), another patch crosses (module doc)."""
    cloud = GaussianField.from_maxima(scenario.field.maxima, WindFrame.from_config(scenario.wind))
    r_d = float(scenario.guidance.holding_radius_m if holding_radius_m is None else holding_radius_m)
    n = max(8, math.ceil(2.0 * math.pi * r_d * ARC_STEPS_PER_SIGMA / float(np.min(cloud.sigmas_m))))
    theta = np.arange(n) * (2.0 * math.pi / n)
    outward = np.column_stack([np.cos(theta), np.sin(theta), np.zeros(n)])
    return tuple(i for i, centre in enumerate(cloud.centers_w_m)
                 if _estimate_scatter_m(cloud.gradient(centre + r_d * outward), outward, r_d)
                 > RADIUS_TOLERANCE * r_d)


RADIUS_STEP = 0.05
"""crossed_warning's search for an r_d that crosses nothing: down from the scenario's in steps
of this fraction of it."""


def crossed_warning(scenario: Scenario) -> str | None:
    """What a user flying `scenario` should be told when one of its maxima is crossed (None
    when none is): which, and the largest r_d, in RADIUS_STEP steps below the scenario's, at
    which none would be (the scenario's other checks, the slots' airspeed on the circle and the
    turn rate, still decide whether that radius can be flown)."""
    crossed = crossed_maxima(scenario)
    if not crossed:
        return None
    r_d = float(scenario.guidance.holding_radius_m)
    radii = r_d * (1.0 - RADIUS_STEP * np.arange(1, round(1.0 / RADIUS_STEP)))
    clear = next((float(r) for r in radii if not crossed_maxima(scenario, float(r))), None)
    one = len(crossed) == 1
    which = f"maximum {crossed[0]}" if one else f"maxima {', '.join(map(str, crossed))}"
    them = "it" if one else "them"
    return (f"the holding circle (r_d {r_d:g} m) of {which} (0-based, in the scenario's order) "
            f"is crossed by a neighbouring patch: the gradient round it points elsewhere, so the "
            f"holding law cannot circle {them} and the mission will not hold {them} "
            f"(ground/sweep/holdable.py)"
            + ("" if clear is None else f"; none is crossed at r_d {clear:.1f} m"))


def _estimate_scatter_m(grad_w: np.ndarray, outward: np.ndarray, r_d: float) -> float:
    """Mean distance from the centre of the estimates p_m = p + r_d grad / |grad| (Section 3.1)
    at the circle's points p = centre + r_d outward, horizontally; a point of zero horizontal
    gradient points at nothing and counts as r_d off."""
    g = grad_w[:, :2]
    norm = np.hypot(g[:, 0], g[:, 1])
    safe = np.where(norm > 0.0, norm, 1.0)[:, None]
    off = np.where((norm > 0.0)[:, None], outward[:, :2] + g / safe, outward[:, :2])
    return float(r_d * np.mean(np.hypot(off[:, 0], off[:, 1])))
