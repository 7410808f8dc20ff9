"""The sweep's small library of formations: slot offsets p_{l,f}^l (Eq. 5) for N UAVs.

Both shapes put the slots on a square lattice of pitch s / sqrt(2) turned 45 deg (every slot s
from its nearest neighbours), taking the lattice points in the order of `LATTICE`: the leader,
the paper's two slots behind it (for N = 3 and s = 28.3 m the paper's triangle, [0,0,0],
[-20,-20,0], [-20,20,0]), then the points nearest the leader, ahead of it too (the leader is
virtual), that can fly the holding circle. On the circle the rigid formation turns at V / r_d
about a centre r_d to the leader's right (cloudtrack.scenario's check), so slot (x, y) flies
V sqrt(x^2 + (r_d - y)^2) / r_d: with the robustness sweep's tightest corner (r_d = 60 m,
airspeed within [0.625, 1.5625] V, s = 28.3 m) a slot on the outer side (y = -20 m) must stay
within 49 m of the leader along the track, one on the track within 72 m, one on the inner side
within 84 m; the lattice holds nine such points within +-20 m of the track, and the tenth goes
to (-40, 40), 45 m from the centre. The former two columns reached 133 m behind the leader at
N = 10, flew 2.4 V there, and the scenario check refuses them below r_d of about 200 m.

- "flat": every slot at the leader's altitude;
- "stacked": the same plan, with vertical extent: slot k >= 1 at +-h, alternating so that four
  or more slots are not coplanar and span 2 h of altitude (NED: down positive).
"""

from __future__ import annotations

import math

import numpy as np

LATTICE = ((0, 0), (-1, -1), (-1, 1), (-2, 0), (1, -1), (1, 1), (2, 0), (-3, 1), (3, 1), (-2, 2))
"""(x, y) of the slots in units of s / sqrt(2), in the order they are taken (module doc)."""


def _plan(n_uav: int, spacing_m: float) -> np.ndarray:
    """(N, 3) the lattice plan; z = 0."""
    if not 1 <= n_uav <= len(LATTICE):
        raise ValueError(f"the sweep's formations have 1..{len(LATTICE)} slots, not {n_uav}")
    half = spacing_m / math.sqrt(2.0)
    return np.array([(x * half, y * half, 0.0) for x, y in LATTICE[:n_uav]])


def flat(n_uav: int, spacing_m: float, vertical_offset_m: float) -> np.ndarray:
    return _plan(n_uav, spacing_m)


def stacked(n_uav: int, spacing_m: float, vertical_offset_m: float) -> np.ndarray:
    slots = _plan(n_uav, spacing_m)
    for k in range(1, n_uav):
        row = (k + 1) // 2
        side = -1.0 if k % 2 else 1.0
        slots[k, 2] = side * (-1.0) ** row * vertical_offset_m
    return slots


FORMATIONS = {"flat": flat, "stacked": stacked}
"""Name -> offsets(n_uav, spacing_m, vertical_offset_m), shape (N, 3)."""
