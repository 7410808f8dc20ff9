"""Middle layer (companion): the particle sensor; may import cloudtrack and companion.control.
`sources` (pure: the vehicle's, synthetic or a device's readings, their freshness), `devices`
(blocking I/O in the shell: the SPS30 over its UART, read in a thread).
"""
