"""When the mission follows a gradient (companion/control/gradient_gate.py)."""

from types import SimpleNamespace

import numpy as np
import pytest

from companion.control.estimation import GradientEstimate
from companion.control.gradient_gate import usable

PARAMS = SimpleNamespace(significance=4.0, holding_radius_m=80.0)
HELD = SimpleNamespace(center_w_m=np.array([0.0, 0.0, -100.0]))


def estimate(direction, stderr=0.001):
    return GradientEstimate(np.asarray(direction, dtype=float) * 0.1, np.full(3, stderr), 50, False)


def test_an_insignificant_gradient_is_not_followed():
    assert not usable(estimate([1, 0, 0], stderr=1.0), np.zeros(3), (), PARAMS)


@pytest.mark.parametrize("leader, direction, followed", [
    ((-100.0, 0.0), (1, 0), False),    # straight back at the held patch, 100 m ahead
    ((-100.0, 60.0), (1, 0), False),   # its circle is within r_d of the line
    ((-100.0, 0.0), (0, 1), True),     # across, away from it
    ((-100.0, 0.0), (-1, 0), True),    # away from it
    ((-400.0, 0.0), (1, 0), True),     # the held patch lies 400 m on: another maximum first
])
def test_a_gradient_that_leads_back_to_a_held_patch_is_not_followed(leader, direction, followed):
    pos = np.array([*leader, -100.0])
    assert usable(estimate([*direction, 0]), pos, (HELD,), PARAMS) is followed
    assert usable(estimate([*direction, 0]), pos, (), PARAMS)  # nothing held: followed
