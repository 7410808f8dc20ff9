"""Middle layer (companion), pure: the autopilot side; may import cloudtrack and companion.control.
Telemetry ticks, parameters, autopilot flavour, supervisor.
"""
