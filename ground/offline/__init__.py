"""The offline simulation: companion.control's laws closed around sitl's vehicle model, no sockets (ground layer)."""
