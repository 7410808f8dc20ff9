"""When the mission follows a gradient: significant, and not leading back to a held patch."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np


def usable(grad: Any, leader_pos_w_m: np.ndarray, cancelled: Sequence[Any], params: Any) -> bool:
    """The gradient estimate `grad` (estimation.GradientEstimate) is followed when it is
    significant (|grad| > params.significance standard errors) and does not lead to a patch the
    group has handed off already (`cancelled`, mission.FoundPatch): a cancelled patch's residue
    (the estimate is never exact) still pulls, and a searcher that follows it circles a maximum
    that is held already. "Leads to" means the found centre lies ahead within 2 r_d and within
    r_d of the gradient's line, so a found patch far beyond the maximum being circled does not
    count."""
    if not grad.significant(params.significance):
        return False
    g = np.asarray(grad.grad_w, dtype=float)[:2]
    norm = float(np.hypot(*g))
    if norm == 0.0:
        return False
    u = g / norm
    r_d = params.holding_radius_m
    for patch in cancelled:
        d = patch.center_w_m[:2] - np.asarray(leader_pos_w_m, dtype=float)[:2]
        along, cross = float(d @ u), abs(float(d[0] * u[1] - d[1] * u[0]))
        if 0.0 < along < 2.0 * r_d and cross < r_d:
            return False
    return True
