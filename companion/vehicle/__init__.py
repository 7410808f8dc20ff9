"""The autopilot side: telemetry ticks, parameters, autopilot flavour, supervisor."""
