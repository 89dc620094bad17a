"""Geodetic <-> swarm-NED conversions for the formation service.

Model: every vehicle's LOCAL_NED frame is the local tangent plane (north, east, down)
at its own origin (GPS_GLOBAL_ORIGIN) on the WGS-84 ellipsoid. The swarm frame is the
tangent plane at one chosen swarm origin (by default the leader's origin). Conversions
go through Earth-centred Earth-fixed (ECEF) coordinates and are exact for that model, so
a vehicle's frame maps into the swarm frame as a rigid transform

    p_swarm = C @ p_local + t          (C: 3x3 rotation, t: origin offset, metres)

with C = R_swarm @ R_vehicle^T (R: ECEF->NED rotation at each origin) and
t = R_swarm @ (ecef(vehicle origin) - ecef(swarm origin)). For origins a few km apart C
differs from the identity by about 1e-4 rad. Velocities transform with C alone.

Units: latitude/longitude in degrees at the user's edge and in these functions'
arguments (MAVLink carries degE7), altitude in metres above mean sea level (MAVLink mm);
everything else metres in NED.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    """WGS-84 geodetic (deg, deg, m) to ECEF (m), shape (3,)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    s, c = np.sin(lat), np.cos(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s * s)
    return np.array([(n + alt_m) * c * np.cos(lon),
                     (n + alt_m) * c * np.sin(lon),
                     (n * (1.0 - WGS84_E2) + alt_m) * s])


def ecef_to_geodetic(ecef) -> tuple[float, float, float]:
    """ECEF (m) to WGS-84 geodetic (lat deg, lon deg, alt m); Bowring start + 4 Newton-style passes."""
    x, y, z = (float(v) for v in ecef)
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - WGS84_E2))
    alt = 0.0
    for _ in range(6):
        s = np.sin(lat)
        n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s * s)
        alt = p / np.cos(lat) - n if abs(lat) < np.radians(89.0) else z / s - n * (1.0 - WGS84_E2)
        lat = np.arctan2(z, p * (1.0 - WGS84_E2 * n / (n + alt)))
    return float(np.degrees(lat)), float(np.degrees(lon)), float(alt)


def ecef_to_ned_rotation(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rotation taking ECEF vectors to NED vectors at (lat, lon), shape (3, 3)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    return np.array([[-sl * co, -sl * so, cl],
                     [-so, co, 0.0],
                     [-cl * co, -cl * so, -sl]])


@dataclass(frozen=True)
class Geodetic:
    """A geodetic point: latitude and longitude in degrees, altitude in metres AMSL."""

    lat: float
    lon: float
    alt: float

    @classmethod
    def from_mavlink(cls, lat_e7: int, lon_e7: int, alt_mm: int) -> "Geodetic":
        return cls(lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3)

    @classmethod
    def parse(cls, text: str) -> "Geodetic":
        """'LAT,LON,ALT' (degrees, degrees, metres); raises ValueError."""
        parts = [p for p in text.replace(" ", "").split(",") if p]
        if len(parts) != 3:
            raise ValueError(f"expected LAT,LON,ALT, got {text!r}")
        lat, lon, alt = (float(p) for p in parts)
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and np.isfinite(alt)):
            raise ValueError(f"geodetic point out of range: {text!r}")
        return cls(lat, lon, alt)

    def ecef(self) -> np.ndarray:
        return geodetic_to_ecef(self.lat, self.lon, self.alt)


def geodetic_to_ned(point: Geodetic, origin: Geodetic) -> np.ndarray:
    """NED (m) of `point` in the tangent plane at `origin`, shape (3,)."""
    return ecef_to_ned_rotation(origin.lat, origin.lon) @ (point.ecef() - origin.ecef())


def ned_to_geodetic(ned, origin: Geodetic) -> Geodetic:
    """Inverse of geodetic_to_ned."""
    r = ecef_to_ned_rotation(origin.lat, origin.lon)
    lat, lon, alt = ecef_to_geodetic(origin.ecef() + r.T @ np.asarray(ned, dtype=float))
    return Geodetic(lat, lon, alt)


class FrameMap:
    """Rigid map between one vehicle's LOCAL_NED and the swarm NED frame.

    FrameMap.identity() is used when the vehicle's origin is the swarm origin (or unknown
    and assumed shared); FrameMap.between(vehicle_origin, swarm_origin) otherwise.
    """

    __slots__ = ("rot", "offset", "is_identity")

    def __init__(self, rot=None, offset=None):
        self.rot = np.eye(3) if rot is None else np.asarray(rot, dtype=float)
        self.offset = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)
        self.is_identity = bool(np.array_equal(self.rot, np.eye(3)) and not self.offset.any())

    @classmethod
    def identity(cls) -> "FrameMap":
        return cls()

    @classmethod
    def between(cls, vehicle_origin: Geodetic, swarm_origin: Geodetic) -> "FrameMap":
        if vehicle_origin == swarm_origin:
            return cls()
        rs = ecef_to_ned_rotation(swarm_origin.lat, swarm_origin.lon)
        rv = ecef_to_ned_rotation(vehicle_origin.lat, vehicle_origin.lon)
        return cls(rs @ rv.T, rs @ (vehicle_origin.ecef() - swarm_origin.ecef()))

    def to_swarm(self, pos_local):
        if self.is_identity:
            return np.asarray(pos_local, dtype=float)
        return self.rot @ np.asarray(pos_local, dtype=float) + self.offset

    def to_local(self, pos_swarm):
        if self.is_identity:
            return np.asarray(pos_swarm, dtype=float)
        return self.rot.T @ (np.asarray(pos_swarm, dtype=float) - self.offset)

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


def wrap_pi(a: float) -> float:
    return float((a + np.pi) % (2.0 * np.pi) - np.pi)
