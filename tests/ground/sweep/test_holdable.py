"""Which maxima the holding law can circle on their own (ground.sweep.holdable): a maximum whose
holding circle a neighbouring patch crosses is named, in the world's parameters, so that a
sweep's reader can tell a miss the law cannot fly from one the code should not make."""

import copy
import re
import tomllib
from pathlib import Path

import pytest
import tomli_w

from cloudtrack.scenario import parse_scenario
from ground.offline.__main__ import main as offline_main
from ground.sweep.holdable import RADIUS_STEP, crossed_maxima, crossed_warning
from ground.sweep.spec import load_spec
from ground.sweep.table import sweep_summary, wilson_interval
from ground.sweep.worlds import WorldDrawer

ROOT = Path(__file__).resolve().parents[3]
PAPER = tomllib.loads((ROOT / "scripts" / "scenarios" / "paper.toml").read_text())


def _pair(separation_m: float, holding_radius_m: float, sigma_m: float):
    """paper.toml with two equal patches `separation_m` apart on a north line."""
    return parse_scenario(_pair_data(separation_m, holding_radius_m, sigma_m))


def _pair_data(separation_m: float, holding_radius_m: float, sigma_m: float) -> dict:
    """`_pair`'s scenario as the TOML tables it is read from."""
    data = copy.deepcopy(PAPER)
    data["field"] = {"maximum": [
        {"position": [0.0, 0.0, -100.0], "amplitude": 100.0, "sigma": sigma_m},
        {"position": [separation_m, 0.0, -100.0], "amplitude": 100.0, "sigma": sigma_m}]}
    data["guidance"].update(holding_radius=holding_radius_m, L1=holding_radius_m,
                            L2=holding_radius_m)
    return data


@pytest.mark.parametrize("sigma_m", [90.0, 120.0])
def test_two_equal_patches_are_crossed_once_their_holding_circles_overlap(sigma_m):
    # Given two equal patches (Eq. 23) and r_d = 150 m beyond the slope's steepest point
    # (sigma / sqrt 2): their circles touching (D = 2 r_d), the gradient vanishes where they
    # touch and turns towards the other patch beyond; overlapping, the maximum estimates round
    # either circle leave its centre; a patch width clear of each other, each circle is its own
    r_d = 150.0
    assert crossed_maxima(_pair(0.97 * 2.0 * r_d, r_d, sigma_m)) == (0, 1)
    assert crossed_maxima(_pair(2.0 * r_d + sigma_m, r_d, sigma_m)) == ()


def test_a_neighbour_on_the_holding_circle_crosses_it():
    # the neighbour's centre on the circle: its pull there is tangential, never outward, yet
    # the estimates round the circle lie a third of r_d off on average
    assert crossed_maxima(_pair(150.0, 150.0, 90.0)) == (0, 1)


def test_the_paper_world_has_no_crossed_maximum():
    assert crossed_maxima(parse_scenario(copy.deepcopy(PAPER))) == ()


def test_the_sweeps_world_17_names_its_two_close_patches():
    # Given seed 1's world 17: patches 0 and 1 249 m apart (sigma 88 and 84 m) and r_d 198 m,
    # which even the exact gradient circled together for 1035 s without converging
    # (docs/measurements.md); patches 2 and 3 lie 567-1339 m from every other
    world = WorldDrawer(load_spec(ROOT / "scripts" / "sweeps" / "robustness.toml")).draw(17)
    assert world.params.maxima_crossed == "0;1"
    assert "# maxima_crossed = 0;1\n" in world.toml_text


def test_the_summary_gives_the_success_rate_of_the_holdable_worlds_beside_that_of_all():
    # Given four runs, two of them in worlds with a crossed maximum (one of those short)
    def run(world, success, crossed):
        return {"world": world, "success": success, "maxima_crossed": crossed, "error": "",
                "scenario": f"w{world}.toml", "redraws": 0, "n_maxima": 2,
                "maxima_held": 2 if success else 1, "sim_time_s": 1.0, "wall_time_s": 1.0}
    rows = [run(0, True, ""), run(1, False, "0;1"), run(2, True, "1"), run(3, False, "")]
    # When the sweep sums them up
    s = sweep_summary(rows, 4, False, 1.0, 1, "spec.toml", 1)
    # Then every world counts for the verdict, and the holdable ones are counted apart
    assert (s["runs"], s["succeeded"], s["maxima_crossed"]) == (4, 2, 3)
    assert (s["holdable_runs"], s["holdable_succeeded"], s["holdable_success_rate"]) == (2, 1, 0.5)
    assert s["holdable_success_rate_95ci"] == list(wilson_interval(1, 2))


def test_a_user_flying_a_crossed_scenario_is_told_which_maxima_and_a_radius_that_crosses_none(
        tmp_path, caplog):
    # Given two equal patches 280 m apart (sigma 90 m) held at r_d 150 m: their circles overlap
    sc = _pair(280.0, 150.0, 90.0)
    # Then the warning names both and the largest radius, 5 % steps down, that crosses neither
    text = crossed_warning(sc)
    assert "maxima 0, 1" in text
    clear = float(re.search(r"none is crossed at r_d ([0-9.]+) m", text).group(1))
    assert crossed_maxima(sc, clear) == ()
    assert crossed_maxima(sc, clear + RADIUS_STEP * 150.0) != ()  # the step before it
    assert crossed_warning(parse_scenario(copy.deepcopy(PAPER))) is None
    # And flying it offline logs it as a warning, before anything flies
    path = tmp_path / "pair.toml"
    path.write_text(tomli_w.dumps(_pair_data(280.0, 150.0, 90.0)))
    assert offline_main([str(path), "--duration", "0.1", "--out", str(tmp_path / "run"), "-q"]) == 0
    warned = [r for r in caplog.records if r.levelname == "WARNING" and r.name == "ground.offline"]
    assert len(warned) == 1 and "maxima 0, 1 (0-based" in warned[0].getMessage()
