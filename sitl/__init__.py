"""Layer: middle, beside companion. May import cloudtrack; never companion or ground (they meet on the wire).

The SITL: MAVLink 2 vehicles that stand in for a PX4 fixed-wing autopilot and its airframe.

Pure parts (no sockets, no clock): `vehicle_model` (Eq. 27-33), `hold` (the autopilot's level
loiter), `cloud` and `sensor`, `params`, `modes`, `streams`, `routing`, `commands`,
`telemetry`, `vehicle_endpoint` (one vehicle's MAVLink behaviour: bytes and a sim time in,
datagrams out), `fleet` (all vehicles and their physics), `clock` (lockstep bookkeeping).
The shell: `server` (asyncio, two UDP links per vehicle) and `cli` (`sitl --scenario FILE`).
"""
