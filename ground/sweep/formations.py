"""The sweep's small library of formations: slot offsets p_{l,f}^l (Eq. 5) for N UAVs.

Both shapes put the leader's slot first and two columns behind it, at +- s / sqrt(2) to the
side: for N = 3 and s = 28.3 m this is the paper's triangle ([0,0,0], [-20,-20,0], [-20,20,0]).
Rows follow one another s apart along the track, so every slot is at least s from every other,
and the sideways extent stays +- s / sqrt(2) whatever N (on the holding circle a slot y to the
side flies (r_d + y) / r_d times the leader's speed).

- "flat": every slot at the leader's altitude;
- "stacked": the same plan, with vertical extent: in each row one slot h above and one h below
  the leader's altitude, the sides alternating from row to row, so that four or more slots are
  not coplanar and span 2 h of altitude (NED: down positive).
"""

from __future__ import annotations

import math

import numpy as np


def _plan(n_uav: int, spacing_m: float) -> np.ndarray:
    """(N, 3) the two-column plan; z = 0."""
    half = spacing_m / math.sqrt(2.0)
    slots = [(0.0, 0.0, 0.0)]
    for k in range(1, n_uav):
        row = (k + 1) // 2
        side = -1.0 if k % 2 else 1.0
        slots.append((-half - (row - 1) * spacing_m, side * half, 0.0))
    return np.array(slots)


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
