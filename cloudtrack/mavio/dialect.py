"""The MAVLink dialect of the project: pymavlink's generated MAVLink 2 `common` module.

Everyone imports the module from here (`from cloudtrack.mavio.dialect import mavlink`) so that
a custom dialect, if one is ever needed, is swapped in at one place; `MavCodec` also takes the
module as an argument.
"""

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["mavlink"]
