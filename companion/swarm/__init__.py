"""Middle layer (companion): the swarm bus; may import cloudtrack and companion.control. Wire
format, socket, inbox, neighbour table, group leadership.
"""
