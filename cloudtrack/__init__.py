"""Layer: bottom. Imports nothing of the project; companion, sitl and ground all build on it.

- `errors`: the one error shape for settings (`SettingError`);
- `scenario`, `schema`: the scenario schema (declared once, per key) and its TOML reader;
- `geometry`: small geometry both middle packages need, and the one gravity constant;
- `wire`: the wire contract (ports, ids, the hand-off command, the `ct:` status texts);
- `mavio/`: MAVLink plumbing (codec, UDP endpoint, tlog, units, PX4 modes).
"""
