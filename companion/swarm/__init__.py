"""The swarm bus: wire format, socket, neighbour table, group leadership."""
