"""Origin discovery: where the vehicle's LOCAL_NED frame is on the Earth, the fix the swarm frame needs.

Best first: GPS_GLOBAL_ORIGIN says it outright; HOME_POSITION carries home in both frames, so the
origin is home minus its local position; the last resort is the global fix (GLOBAL_POSITION_INT)
minus the local position of the same instant. Each new origin is told to the hub, which places the
vehicle in the swarm frame (gcs.hub.Hub.on_origin). Conversions use the vehicle's own geodesy
(quadswarm.geodesy.for_autopilot).
"""
from __future__ import annotations

import enum

import numpy as np

from quadswarm.geodesy import Geodetic

from .client import LinkClient

# the global fix is used only after this many wall s of the link (an origin or home may be on its way) ...
FIX_AFTER_S = 3.0
# ... and with a local position whose time_boot is this near the fix's (s)
FIX_SAME_INSTANT_S = 0.06


class OriginSource(enum.StrEnum):
    """Which message the origin was found from (the values are the messages' names)."""
    GPS_GLOBAL_ORIGIN = "GPS_GLOBAL_ORIGIN"
    HOME_POSITION = "HOME_POSITION"
    GLOBAL_POSITION_INT = "GLOBAL_POSITION_INT"


class OriginFinder(LinkClient):
    """origin : the LOCAL_NED origin (None until found);  source : the OriginSource it came from
    home : HOME_POSITION's home;  home_local : home in the vehicle's LOCAL_NED, m (3,) (None before one)
    global_pos : the last GLOBAL_POSITION_INT fix (None before one)"""

    def __init__(self, link):
        super().__init__(link)
        self.origin: Geodetic | None = None
        self.source: OriginSource | None = None
        self.home: Geodetic | None = None
        self.home_local = None
        self.global_pos: Geodetic | None = None

    def register(self, reg) -> None:
        reg.on_message("GPS_GLOBAL_ORIGIN", self.on_origin)
        reg.on_message("HOME_POSITION", self.on_home)
        reg.on_message("GLOBAL_POSITION_INT", self.on_global_position)

    def _found(self, origin: Geodetic, source: OriginSource) -> None:
        self.origin, self.source = origin, source
        self.link.hub.on_origin(self.link)

    def on_origin(self, m, wall: float) -> None:
        o = Geodetic.from_mavlink(m.latitude, m.longitude, m.altitude)
        if o != self.origin:
            self._found(o, OriginSource.GPS_GLOBAL_ORIGIN)

    def on_home(self, m, wall: float) -> None:
        self.home = Geodetic.from_mavlink(m.latitude, m.longitude, m.altitude)
        self.home_local = np.array((m.x, m.y, m.z))
        if self.source in (None, OriginSource.GLOBAL_POSITION_INT):
            self._found(self.link.geodesy.to_geodetic(-self.home_local, self.home), OriginSource.HOME_POSITION)

    def on_global_position(self, m, wall: float) -> None:
        self.global_pos = Geodetic.from_mavlink(m.lat, m.lon, m.alt)
        tm = self.link.telemetry
        if (self.source is None and tm.pos_local is not None and wall - self.link.first_seen > FIX_AFTER_S
                and abs(m.time_boot_ms * 1e-3 - tm.t_boot) < FIX_SAME_INSTANT_S):
            self._found(self.link.geodesy.to_geodetic(-tm.pos_local, self.global_pos), OriginSource.GLOBAL_POSITION_INT)
