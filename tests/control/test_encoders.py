"""The rate encoders (companion/control/encoders.py) serve one daemon's vehicle and the offline
simulation's N vehicles alike: vectorised, each row is what that vehicle alone would get."""

import numpy as np
import pytest

from cloudtrack.scenario import AIRFRAMES
from companion.control.encoders import ENCODER_OF_AIRFRAME, ENCODERS, encoder_for
from sitl.vehicle_model import initial_state


def banked_states():
    state = initial_state(np.zeros((3, 3)), np.radians([0.0, 90.0, 200.0]), np.array([12.0, 16.0, 22.0]))
    phi = np.radians([-20.0, 0.0, 35.0])  # roll each about its nose
    c, s, o, i = np.cos(phi), np.sin(phi), np.zeros(3), np.ones(3)
    Rx = np.stack([np.stack([i, o, o], -1), np.stack([o, c, -s], -1), np.stack([o, s, c], -1)], -2)
    return state.R_vn @ Rx, state.vel_ned_mps, state.speed_mps


@pytest.mark.parametrize("name", ENCODERS)
def test_each_vehicle_of_a_vectorised_encoder_gets_what_it_would_get_alone(name):
    R, vel, speed = banked_states()
    rates_v = np.array([[0.0, 0.05, 0.2], [0.0, -0.02, 0.0], [0.0, 0.0, -0.3]])
    together = encoder_for(name, 0.7)
    alone = [encoder_for(name, 0.7) for _ in range(3)]
    for t in (1.0, 1.04):  # twice: the coordinated turn feeds its bank's rate forward
        both = together.body_rates(t, vel, R, speed, rates_v)
        for k, enc in enumerate(alone):
            rows = slice(k, k + 1)
            np.testing.assert_allclose(both[k], enc.body_rates(t, vel[rows], R[rows], speed[rows], rates_v[rows])[0],
                                       rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(together.velocity_frame(vel, R, speed)[:, :, 0], vel / speed[:, None], atol=1e-12)


def test_every_airframe_a_scenario_may_name_has_an_encoder():
    assert set(ENCODER_OF_AIRFRAME) == set(AIRFRAMES)
    assert set(ENCODER_OF_AIRFRAME.values()) <= set(ENCODERS)
