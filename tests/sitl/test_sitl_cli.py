"""`sitl` on the command line: every option explained, ports as PX4's multi-vehicle SITL,
bad input refused with the option's name."""

from __future__ import annotations

import pytest
from conftest import PAPER, SCENARIO

from cloudtrack.scenario import load_scenario

from pymavlink.dialects.v20 import common as ml

from sitl.cli import build_parser, main, options_from_args
from sitl.guard import CONTROL_MESSAGES


def test_help_explains_every_option(capsys):
    parser = build_parser()
    for action in parser._actions:
        assert action.help, f"{action.option_strings} has no help"
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    for action in parser._actions:
        for flag in action.option_strings:
            assert flag in out


@pytest.mark.parametrize("scenario", [SCENARIO, PAPER])
def test_defaults_follow_the_scenario_and_px4_ports(scenario):
    run = load_scenario(scenario).run
    opts = options_from_args(build_parser().parse_args(["--scenario", str(scenario), "--uav", "2"]),
                             now_s=1_700_000_000.0)
    assert opts.system_ids == (2,) and opts.clock == run.clock
    assert opts.duration_s == run.duration_s and opts.telemetry_hz == run.rate_hz
    p = opts.ports[2]
    assert (p.listen, p.companion, p.gcs_local, p.gcs) == (
        14581, ("127.0.0.1", 14541), 18571, ("127.0.0.1", 14550))
    assert opts.tick_us == round(1e6 / run.rate_hz) and opts.dt_us == 10_000
    assert opts.epoch_unix_us == 1_700_000_000_000_000


@pytest.mark.parametrize("argv, message", [
    (["--uav", "9"], "--uav"),
    (["--telemetry-hz", "30"], "--telemetry-hz"),
    (["--rate", "NOT_A_MESSAGE=5"], "--rate"),
    (["--rate", "ATTITUDE"], "--rate"),
    (["--home", "95,8,400"], "--home"),
    (["--signing-key", "abcd"], "--signing-key"),
    (["--speedup", "0"], "--speedup"),
    (["--resend-ticks", "0"], "--resend-ticks"),
    (["--signing-state", "/tmp/x.json"], "--signing-state"),  # without a key
])
def test_an_option_the_sitl_cannot_run_is_refused_by_name(argv, message, capsys):
    assert main(["--scenario", str(SCENARIO), *argv]) == 2
    assert message in capsys.readouterr().err


def test_a_bad_scenario_is_refused_with_its_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.read_text().replace("rate_hz = 50.0", "rate_hz = -1.0"))
    assert main(["--scenario", str(bad)]) == 2
    assert "run.rate_hz" in capsys.readouterr().err


def test_allow_unsigned_never_lets_unsigned_setpoints_commands_or_param_set_in(tmp_path):
    key = "ab" * 32
    args = build_parser().parse_args(["--scenario", str(SCENARIO), "--signing-key", key,
                                      "--allow-unsigned"])
    signing = options_from_args(args, 1_700_000_000.0).signing
    assert ml.MAVLINK_MSG_ID_HEARTBEAT in signing.allow_unsigned
    assert not CONTROL_MESSAGES & signing.allow_unsigned
    assert signing.initial_timestamp == (1_700_000_000 - 1_420_070_400) * 100_000


def test_a_signing_state_file_that_is_not_one_is_refused_by_name(tmp_path, capsys):
    state = tmp_path / "state.json"
    state.write_text("not json")
    assert main(["--scenario", str(SCENARIO), "--signing-key", "ab" * 32,
                 "--signing-state", str(state)]) == 2
    assert "--signing-state" in capsys.readouterr().err


def test_the_event_loop_is_the_daemons_choice_and_a_missing_uvloop_is_refused_by_name(
        monkeypatch, capsys):
    from cloudtrack import loop_choice
    assert loop_choice.default_event_loop() == "uvloop"  # scripts/_venv.sh installs it
    real_find_spec = loop_choice.importlib.util.find_spec
    monkeypatch.setattr(loop_choice.importlib.util, "find_spec",
                        lambda name, *a: None if name == "uvloop" else real_find_spec(name, *a))
    assert main(["--scenario", str(SCENARIO), "--event-loop", "uvloop"]) == 2
    assert "sitl: --event-loop: uvloop is not installed" in capsys.readouterr().err
