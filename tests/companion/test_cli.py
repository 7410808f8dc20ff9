"""`companion` as a user runs it: help, and clear one-line errors with distinct exit codes."""

import socket
import subprocess
import sys
import time

import pytest

from companion.cli import EXIT_CONFIG, EXIT_LINK, EXIT_NO_VEHICLE, main, parser
from tests.companion.peers import free_udp_port

SCENARIO = "tests/companion/scenarios/single.toml"


def test_help_explains_every_option():
    text = parser().format_help()
    for action in parser()._actions:
        if action.option_strings and action.dest != "help":
            assert action.help, f"{action.option_strings} has no help"
    for form in ("udpin://", "udpout://", "tcp://", "serial://"):
        assert form in text


@pytest.mark.parametrize("vehicle, why", [
    ("udpin:/0.0.0.0", "expected HOST:PORT"),
    ("http://localhost:80", "unknown scheme 'http'"),
    ("udpin://0.0.0.0:99999", "port must be a whole number in 1..65535"),
])
def test_a_bad_connection_string_is_a_one_line_error_and_exit_2(vehicle, why, capsys):
    assert main(["--scenario", SCENARIO, "--uav", "1", "--vehicle", vehicle]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.startswith("companion: error: --vehicle: bad connection string") and why in err
    assert "Traceback" not in err and err.count("\n") == 1


def test_a_bad_scenario_names_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(open(SCENARIO).read().replace("holding_radius = 80.0", "holding_radius = -1.0"))
    assert main(["--scenario", str(bad), "--uav", "1"]) == EXIT_CONFIG
    assert "companion: error: guidance.holding_radius: must be > 0" in capsys.readouterr().err


def test_the_event_loop_is_uvloop_where_installed_and_asking_for_a_missing_one_is_a_clear_error(
        monkeypatch, capsys):
    from cloudtrack import loop_choice
    from companion.config import build_config
    options = {"scenario": SCENARIO, "uav": 1}
    assert build_config(dict(options)).event_loop == "uvloop"  # scripts/_venv.sh installs it
    real_find_spec = loop_choice.importlib.util.find_spec
    monkeypatch.setattr(loop_choice.importlib.util, "find_spec",
                        lambda name, *a: None if name == "uvloop" else real_find_spec(name, *a))
    assert build_config(dict(options)).event_loop == "asyncio"
    assert main(["--scenario", SCENARIO, "--uav", "1", "--event-loop", "uvloop"]) == EXIT_CONFIG
    assert "--event-loop: uvloop is not installed" in capsys.readouterr().err


def test_options_come_from_a_config_file_and_the_command_line_overrides_it(tmp_path, capsys):
    cfg = tmp_path / "uav.toml"
    cfg.write_text(f'scenario = "{SCENARIO}"\nuav = 1\nvehicle = "serial://"\n')
    assert main(["--config", str(cfg)]) == EXIT_CONFIG
    assert "serial needs a device" in capsys.readouterr().err
    assert main(["--config", str(cfg), "--uav", "4"]) == EXIT_CONFIG
    assert "--uav: must be a UAV of the scenario, 1..1; got 4" in capsys.readouterr().err
    cfg.write_text("uav = 1\nspeed = 3\n")
    assert main(["--config", str(cfg)]) == EXIT_CONFIG
    assert "companion: error: speed: unknown option" in capsys.readouterr().err


def run(*args, timeout_s=20.0):
    return subprocess.run([sys.executable, "-m", "companion.cli", "--scenario", SCENARIO,
                           "--uav", "1", "--bus-bind", f"127.0.0.1:{free_udp_port()}", *args],
                          capture_output=True, text=True, timeout=timeout_s)


def test_an_unreachable_vehicle_ends_with_a_clear_message_and_exit_3():
    t0 = time.monotonic()
    r = run("--vehicle", f"udpout://127.0.0.1:{free_udp_port()}", "--vehicle-wait", "0.5")
    assert r.returncode == EXIT_NO_VEHICLE
    assert r.stderr.strip().splitlines()[-1].startswith("companion: error: no heartbeat from vehicle 1")
    assert "Traceback" not in r.stderr
    assert time.monotonic() - t0 < 10


def test_a_link_that_cannot_be_opened_ends_with_exit_4():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        r = run("--vehicle", f"udpin://127.0.0.1:{taken.getsockname()[1]}")
    assert r.returncode == EXIT_LINK
    assert "companion: error: cannot open udpin://127.0.0.1:" in r.stderr
    assert "Traceback" not in r.stderr
    r = run("--vehicle", "serial:///dev/no-such-port:57600")
    assert r.returncode == EXIT_LINK and "cannot open serial:///dev/no-such-port" in r.stderr
