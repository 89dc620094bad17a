"""The MAVLink dialect every part speaks, and the ArduCopter flight modes by name.

MAVLink 2 must be chosen before pymavlink is first imported (otherwise frames go out as
MAVLink 1 and signing silently signs nothing), so every module takes `mavlink` from here.
The mode numbers come from the dialect's own COPTER_MODE enum.
"""
from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

# The ArduCopter modes quadswarm flies, by name (custom_mode numbers of the HEARTBEAT).
COPTER_MODES: dict[str, int] = {
    name: getattr(mavlink, f"COPTER_MODE_{name}") for name in ("AUTO", "GUIDED", "LOITER", "RTL", "LAND", "BRAKE")
}
COPTER_MODE_NAMES: dict[int, str] = {number: name for name, number in COPTER_MODES.items()}

__all__ = ["mavlink", "COPTER_MODES", "COPTER_MODE_NAMES"]
