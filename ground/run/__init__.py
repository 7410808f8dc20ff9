"""Mission runs over real MAVLink: processes, the recording ground station, the command (ground layer)."""
