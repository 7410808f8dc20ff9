"""Layer: middle, beside sitl. May import cloudtrack; never sitl or ground (they meet on the wire).

The companion daemon of one UAV (`companion --scenario FILE --uav K`).

- `control/`: the laws, pure math (numpy only); `control/tick.py` is the per-tick chain.
- `node.py`: this UAV's share of the swarm's control per tick (pure): leader node or follower.
- `swarm/`: the swarm bus: wire format, socket, inbox, neighbours and their age, who leads a group.
- `vehicle/`: the autopilot side: telemetry ticks, parameters, the setpoint encoder and mode
  commands of an autopilot flavour (PX4), the start-up / offboard / link-loss supervisor.
- `link/`: connection strings and the UDP, TCP and serial transports of the vehicle link.
- `core.py`: the daemon's decisions, pure (datagrams and explicit time in, datagrams and the
  next timer out); `daemon.py`: its asyncio shell (sockets, one timer).
- `commands.py` (hand-off command), `counters.py`, `config.py`, `cli.py`.
"""
