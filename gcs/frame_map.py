"""A vehicle's LOCAL_NED frame placed in the swarm NED frame.

Every vehicle reports positions in its own LOCAL_NED, about its own origin (GPS_GLOBAL_ORIGIN).
The swarm frame is the NED frame about one chosen swarm origin (by default the leader's). A
position goes from one to the other through latitude and longitude, in the vehicle's own geodesy
(`quadswarm.geodesy.for_autopilot`): exactly where the vehicle, converting its own GPS fix, thinks
it is. ArduPilot's sphere keeps north north, so the map is a translation by the origins'
`get_distance_NED` up to the cos(latitude) of each point (micrometres over a few metres between
homes, about a millimetre 100 m out from origins 150 m apart); on WGS-84 it is the rigid map
p_swarm = C @ p_local + t, C = R_swarm @ R_vehicle^T of the ECEF->NED rotations. Velocities and
headings turn by C alone.
"""
from __future__ import annotations

import numpy as np

from quadswarm.geodesy import ARDUPILOT, Geodetic


class FrameMap:
    """Map between one vehicle's LOCAL_NED and the swarm NED frame (positions m, NED).

    FrameMap.identity() is used when the vehicle's origin is the swarm origin (or unknown
    and assumed shared); FrameMap.between(vehicle_origin, swarm_origin, model) otherwise.
    """

    __slots__ = ("model", "vehicle_origin", "swarm_origin", "rot", "offset", "is_identity")

    def __init__(self, model=None, vehicle_origin: Geodetic | None = None, swarm_origin: Geodetic | None = None):
        self.model, self.vehicle_origin, self.swarm_origin = model, vehicle_origin, swarm_origin
        self.is_identity = model is None or vehicle_origin == swarm_origin
        if self.is_identity:
            self.rot, self.offset = np.eye(3), np.zeros(3)
        else:
            self.rot = model.frame_rotation(vehicle_origin, swarm_origin)
            self.offset = np.array(model.to_ned(vehicle_origin, swarm_origin))   # the vehicle's origin, swarm frame

    @classmethod
    def identity(cls) -> "FrameMap":
        return cls()

    @classmethod
    def between(cls, vehicle_origin: Geodetic, swarm_origin: Geodetic, model=ARDUPILOT) -> "FrameMap":
        """The map for a vehicle whose LOCAL_NED origin is vehicle_origin, in the vehicle's own geodesy."""
        return cls(model, vehicle_origin, swarm_origin)

    def to_swarm(self, pos_local):
        if self.is_identity:
            return np.asarray(pos_local, dtype=float)
        m = self.model
        return np.array(m.to_ned(m.to_geodetic(pos_local, self.vehicle_origin), self.swarm_origin))

    def to_local(self, pos_swarm):
        if self.is_identity:
            return np.asarray(pos_swarm, dtype=float)
        m = self.model
        return np.array(m.to_ned(m.to_geodetic(pos_swarm, self.swarm_origin), self.vehicle_origin))

    def vec_to_swarm(self, v_local):
        return np.asarray(v_local, dtype=float) if self.is_identity else self.rot @ np.asarray(v_local, dtype=float)

    def vec_to_local(self, v_swarm):
        return np.asarray(v_swarm, dtype=float) if self.is_identity else self.rot.T @ np.asarray(v_swarm, dtype=float)

    def yaw_to_local(self, yaw_swarm: float) -> float:
        """A heading in the swarm frame expressed in the vehicle's frame (north differs by C's z-rotation)."""
        if self.is_identity:
            return float(yaw_swarm)
        return float(yaw_swarm - np.arctan2(self.rot[1, 0], self.rot[0, 0]))

    def yaw_to_swarm(self, yaw_local: float) -> float:
        if self.is_identity:
            return float(yaw_local)
        return float(yaw_local + np.arctan2(self.rot[1, 0], self.rot[0, 0]))

