"""A swarm of the user's own ArduPlane SITL instances in place of the built-in SITL.

`run_mission.py SCENARIO --autopilot arduplane --ardupilot PATH` starts one ArduPlane per UAV
from the user's build (PATH: `build/sitl/bin/arduplane` of an ArduPilot tree; the project
never builds, vendors or downloads ArduPilot), as ArduPilot's multi-vehicle SITL does:
instance i = k - 1 (`-I i`, which moves its TCP and simulator ports by 10 i) in its own working
folder, its EEPROM wiped (`-w`: the defaults every run) and its defaults from the tree's
`Tools/autotest/models/plane.parm` (`--model plane`, ArduPilot's own SITL plane), MAV_SYSID k
(`--sysid`). SERIAL0 is the onboard link to the companion on UDP 14540+i (what `--vehicle
udpin://127.0.0.1:14540+i` listens on, as for PX4), SERIAL1 the ground-station link to 14550.
Each plane stands at its UAV's launch point (ground.run.px4.launch_points: `start_position`
(north, east) about `[origin]`, on the origin's altitude), facing its `start_heading_deg`.
ArduPlane forwards the companion's STATUSTEXT (its `ct:` lines) only to links with a route it
learnt from what came in on them (MAVLink_routing.cpp), so the ground station heartbeats to
each instance's SERIAL1 where it was heard from (ground.run.px4.gcs_heartbeats).
"""

from __future__ import annotations

import os
from pathlib import Path

from cloudtrack.errors import SettingError
from cloudtrack.scenario import Scenario
from cloudtrack.wire import COMPANION_PORT_BASE, GCS_PORT
from ground.run.processes import Child
from ground.run.px4 import launch_points

PLANE_DEFAULTS = Path("Tools/autotest/models/plane.parm")
"""ArduPilot's own defaults for its SITL plane, in its source tree."""


def ardupilot_binary(path: Path) -> Path:
    """The user's ArduPlane SITL binary, checked (its tree's plane.parm beside it); raises
    SettingError."""
    path = Path(path)
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise SettingError("--ardupilot", f"{path} is not an executable (give build/sitl/bin/arduplane "
                                          f"of your own ArduPilot build)")
    if not (plane_defaults(path)).is_file():
        raise SettingError("--ardupilot", f"{plane_defaults(path)} missing: give the binary inside "
                                          f"its ArduPilot tree (build/sitl/bin/arduplane)")
    return path


def plane_defaults(binary: Path) -> Path:
    """build/sitl/bin/arduplane -> the tree's Tools/autotest/models/plane.parm."""
    return binary.resolve().parent.parent.parent.parent / PLANE_DEFAULTS


def arduplane_children(binary: Path, sc: Scenario, out: Path) -> list[Child]:
    """One ArduPlane SITL Child per UAV (module docstring)."""
    children = []
    for k, (point, uav) in enumerate(zip(launch_points(sc), sc.uavs), start=1):
        i = k - 1
        work = out / "arduplane" / str(i)
        work.mkdir(parents=True, exist_ok=True)
        home = f"{point.lat_deg:.7f},{point.lon_deg:.7f},{point.alt_m:.2f},{uav.start_heading_deg:g}"
        argv = [str(binary), "--model", "plane", "--speedup", "1", "-w", "-I", str(i),
                "--sysid", str(k), "--defaults", str(plane_defaults(binary)), "--home", home,
                "--serial0", f"udpclient:127.0.0.1:{COMPANION_PORT_BASE + i}",
                "--serial1", f"udpclient:127.0.0.1:{GCS_PORT}"]
        children.append(Child(f"ArduPlane UAV {k}", argv, out / "logs" / f"arduplane-{k}.log",
                              cwd=work))
    return children
