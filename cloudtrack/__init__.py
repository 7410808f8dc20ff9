"""Layer: bottom. Imports nothing of the project; companion, sitl and ground all build on it.

- `errors`: the one error shape for settings (`SettingError`);
- `scenario`, `scenario_reader`: the scenario schema and its TOML reader;
- `wire`: the wire contract (ports, ids, the hand-off command, the `ct:` status texts);
- `mavio/`: MAVLink plumbing (codec, UDP endpoint, tlog, units, PX4 modes).
"""
