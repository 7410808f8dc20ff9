"""Middle layer (companion): the paper's laws, pure numpy; may import numpy and cloudtrack's types,
no I/O, no clock.
"""
