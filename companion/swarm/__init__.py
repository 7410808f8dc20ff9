"""The swarm bus: wire format, socket, inbox, neighbour table, group leadership."""
