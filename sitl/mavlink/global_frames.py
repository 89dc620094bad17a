"""Global positions from MAVLink into the swarm's LOCAL_NED frame, as the autopilot flies them.

ArduPilot's geodesy (a sphere, `quadswarm.geodesy.ARDUPILOT`) about the swarm origin, so a
setpoint lands where the vehicle itself thinks it is.
"""
from __future__ import annotations

from quadswarm.geodesy import ARDUPILOT, Geodetic

from ..autopilot.mission_items import AMSL_FRAMES, RELATIVE_ALT_FRAMES


def global_to_local(st, lat: float, lon: float, alt: float, frame: int):
    """(n, e, d) in the swarm frame, m; alt is AMSL or above home as the frame says.
    d is None for a frame that is not a global one. st: the VehicleState snapshot (origin, home)."""
    n, e, d = ARDUPILOT.to_ned(Geodetic(lat, lon, alt), st.origin)
    if frame in RELATIVE_ALT_FRAMES:
        d = st.home_ned[2] - alt
    elif frame not in AMSL_FRAMES:
        return n, e, None
    return n, e, d
