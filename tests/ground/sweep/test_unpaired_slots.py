"""The robustness sweep's groups of five (issue 10: seed 1's world 17, eight stacked UAVs
after three hand-offs) fit slot (20, -20) without its mirror (20, 20) across the track. The
Gaussian's cubic terms at the holding circle are all odd across the track
(fit_settings.mirror_paired), so that slot turns the fitted gradient (noise-free: -4.6 deg
stacked, -3.7 deg flat at sigma 84 m), and Eq. (13) flies the circle wide (1.16 r_d on world
17's patch 1 with r_d 100 m). Here the group of five, its slots exact, circles a lone patch at
r_d through its own measured gradient (companion.control.group_gradient), and its gradient's
bearing stays within what Eq. (13) turns into the sweep's radius tolerance."""

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import parse_scenario
from companion.control import mission
from companion.control.field import GaussianField
from companion.control.formation import desired_states
from companion.control.group_gradient import group_gradient, sample_window
from companion.control.leader import LeaderState
from companion.control.params import ControlParams
from companion.control.sample_window import add_samples
from ground.sweep.outcome import RADIUS_TOLERANCE
from ground.sweep.spec import load_spec
from ground.sweep.worlds import WorldDrawer

ROBUSTNESS = Path(__file__).resolve().parents[3] / "scripts" / "sweeps" / "robustness.toml"
WORLD = 17
"""Seed 1's world 17: eight stacked UAVs (slots +-11.4 m), V 24 m/s, 0.84 % counting noise."""
N = 5
"""The group: its first five UAVs, those left after three hand-offs."""


@pytest.fixture(scope="module")
def drawn():
    return tomllib.loads(WorldDrawer(load_spec(ROBUSTNESS)).draw(WORLD).toml_text)


def _five(drawn: dict, shape: str, sigma_m: float, r_d: float):
    """World 17 in its own (stacked) or the flat lattice, every patch sigma_m wide (the fit's
    windows follow the narrowest) and r_d = L1 = L2 (the sweep's)."""
    doc = copy.deepcopy(drawn)
    off = np.array(doc["formation"]["offsets"], dtype=float)
    if shape == "flat":
        off[:, 2] = 0.0
    doc["formation"]["offsets"] = off.tolist()
    for m in doc["field"]["maximum"]:
        m["sigma"] = sigma_m
    doc["guidance"].update(holding_radius=r_d, L1=r_d, L2=r_d)
    sc = parse_scenario(doc)
    return sc, ControlParams.from_scenario(sc)


def _bearing_error_deg(sc, params: ControlParams) -> float:
    """The signed bearing of the group's horizontal gradient from the truth's, on the r_d
    circle about the first patch at its altitude, after a window the group's five UAVs fill
    flying their slots as Eq. (13) turns the leader (right, at V / r_d)."""
    field = GaussianField.from_maxima([sc.field.maxima[0]], params.wind)
    centre = np.asarray(field.centers_w_m[0], dtype=float)
    V, r_d = params.guidance.speed_mps, params.guidance.holding_radius_m
    omega = V / r_d

    def leader(t_s: float) -> LeaderState:
        th = omega * t_s
        pos = centre + np.array([r_d * math.cos(th), r_d * math.sin(th), 0.0])
        return LeaderState(t_s, pos, th + math.pi / 2, 0.0, omega, 0.0, speed_mps=V)

    ids = np.arange(1, N + 1)
    window = sample_window(params, N)
    t_end = 60.0
    for t in np.arange(t_end - params.fit.max_window_s, t_end + params.dt_s / 2, params.dt_s):
        pos_w = params.wind.pos_from_ned(
            desired_states(leader(t), params.offsets_l_m[:N], params.wind).pos_ned_m, t)
        window = add_samples(window, t, pos_w, field.density(pos_w), ids)
    at = leader(t_end)
    group = mission.GroupState(mission.FIRST_GROUP_ID, tuple(ids.tolist()), mission.Phase.TRACK)
    est = group_gradient(group, at, params, window)
    assert est.significant(params.mission.significance)
    g, truth = est.grad_w, field.gradient(at.pos_w_m)
    turn = math.atan2(g[1], g[0]) - math.atan2(truth[1], truth[0])
    return math.degrees((turn + math.pi) % (2 * math.pi) - math.pi)


def _tolerated_turn_deg(L1: float, r_d: float) -> float:
    """The bearing error delta whose circle, L1 / (2 sin(phi + delta)) with sin phi = L1 / 2 r_d
    (Eq. 13 on a line of sight turned by delta), stays within RADIUS_TOLERANCE of r_d on both
    sides: 1.56 deg for L1 = r_d (wide) and the sweep's 5 %."""
    phi = math.asin(L1 / (2.0 * r_d))
    wide = phi - math.asin(L1 / (2.0 * r_d * (1.0 + RADIUS_TOLERANCE)))
    narrow = math.asin(L1 / (2.0 * r_d * (1.0 - RADIUS_TOLERANCE))) - phi
    return math.degrees(min(wide, narrow))


@pytest.mark.parametrize("shape", ["flat", "stacked"])
@pytest.mark.parametrize("sigma_m, r_d", [(84.0, 100.0), (84.0, 198.0), (120.0, 150.0)])
def test_a_group_of_five_sees_its_gradients_bearing_within_the_radius_tolerance(drawn, shape,
                                                                                sigma_m, r_d):
    """Noise-free, the fit's bias alone: within _tolerated_turn_deg (1.56 deg); measured
    -0.28 to -0.57 deg flat, -0.63 to -1.28 deg stacked; with slot (20, -20) fitted (main)
    -3.5 to -4.6 deg at sigma 84 m, -3.0 (flat) and -2.7 deg (stacked) at sigma 120 m."""
    sc, params = _five(drawn, shape, sigma_m, r_d)
    err = _bearing_error_deg(sc, params)
    print(shape, sigma_m, r_d, f"{err:+.2f}", f"{_tolerated_turn_deg(params.guidance.L1_m, r_d):.2f}")
    assert abs(err) < _tolerated_turn_deg(params.guidance.L1_m, r_d), err
