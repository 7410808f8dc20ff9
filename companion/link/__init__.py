"""Middle layer (companion), I/O: the vehicle link; may import cloudtrack. Connection strings,
transports (UDP in/out, TCP, serial), framing.
"""
