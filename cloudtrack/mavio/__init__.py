"""MAVLink plumbing shared by the SITL and the companion daemon (bottom layer: imports pymavlink only).

- `dialect`: the pymavlink dialect module everyone encodes with (`from cloudtrack.mavio.dialect
  import mavlink`).
- `codec`: `MavCodec` turns datagrams into pymavlink message objects and messages into bytes,
  never raising on bad input; drops are counted per reason in `DropCounters`. MAVLink 2
  signing is configured with `SigningConfig`.
- `udp`: `MavUdpEndpoint`, an asyncio datagram endpoint that decodes with a codec and hands the
  messages to a callback.
- `flood`: `TokenBucket`, the flood guard of datagram input, on the caller's time.
- `tlog`: `TlogWriter`, the standard telemetry log (8-byte big-endian microseconds + packet).
- `units`: MAVLink units at the edge (degE7, mm, cm/s, cdeg, quaternions, lat/lon from NED).
- `px4`: PX4 custom-mode constants and helpers.

Nothing here imports asyncio except `udp`, and nothing reads a clock except where a caller
passes the time in.
"""
