"""The ct:hold / ct:formed STATUSTEXT lines (cloudtrack/wire.py)."""

import numpy as np
import pytest

from cloudtrack.wire import (STATUSTEXT_MAX_CHARS, EventTextError, format_formed,
                                      format_hold, parse_formed, parse_hold)


def test_hold_round_trip_with_one_decimal():
    text = format_hold(3, np.array([-199.96, 100.04, -100.0]), 412.345)
    assert text == "ct:hold 3 -200.0 100.0 -100.0 412.3"
    ev = parse_hold(text + "\x00\x00")
    assert ev.uav == 3 and ev.t_s == pytest.approx(412.3)
    np.testing.assert_allclose(ev.center_w_m, [-200.0, 100.0, -100.0])


def test_the_widest_plausible_hold_fits_statustext():
    text = format_hold(255, np.array([-9999.9, -9999.9, -9999.9]), 99999.9)
    assert len(text) <= STATUSTEXT_MAX_CHARS


def test_a_hold_that_would_not_fit_is_refused():
    with pytest.raises(EventTextError, match="characters"):
        format_hold(3, np.array([-1e12, -1e12, -1e12]), 1.0)
    with pytest.raises(EventTextError, match="finite"):
        format_hold(3, np.array([np.nan, 0.0, 0.0]), 1.0)


def test_formed_round_trip_and_other_lines_are_not_events():
    assert parse_formed(format_formed(61.04)) == pytest.approx(61.0)
    for text in ["", "ct:hold 3 1 2", "ct:hold x 1 2 3 4", "ct:formed soon", "PreArm: ok"]:
        assert parse_hold(text) is None and parse_formed(text) is None


def test_unsafe_round_trip_fits_statustext_and_other_lines_are_not_events():
    from cloudtrack.wire import format_unsafe, parse_unsafe
    text = format_unsafe(255, 254, -123.45, 99999.94)
    assert len(text) <= STATUSTEXT_MAX_CHARS
    ev = parse_unsafe(text)
    assert (ev.uav, ev.neighbour, ev.closest_m, ev.t_s) == (255, 254, -123.5, 99999.9)
    assert parse_unsafe("ct:hold 3 0.0 0.0 0.0 1.0") is None
    assert parse_unsafe("ct:unsafe 3 x 1.0 2.0") is None
    with pytest.raises(EventTextError):
        format_unsafe(1, 2, float("inf"), 3.0)
