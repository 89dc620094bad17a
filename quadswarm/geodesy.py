"""Lat/lon <-> local NED, as the autopilot on the other end computes it.

A setpoint lands where a vehicle thinks it is only if both sides convert alike, so there are
two models, chosen per vehicle by its HEARTBEAT autopilot (`for_autopilot`):

- `ARDUPILOT` (MAV_AUTOPILOT_ARDUPILOTMEGA, and our own agents): ArduPilot's `Location`
  arithmetic. A sphere, `LATLON_TO_M` metres per 1e-7 degree of latitude; east is scaled by
  cos(latitude) taken halfway between the two points (`Location::get_distance_NE`,
  `Location::offset`). North stays north everywhere, so two such frames differ by a translation.
- `WGS84` (MAV_AUTOPILOT_PX4 and anything else): the tangent plane at the origin on the WGS-84
  ellipsoid, exact through Earth-centred Earth-fixed coordinates; frames at different origins
  differ by a small rotation as well (about 1e-4 rad for origins a few km apart).

At latitude 35 deg the two disagree by about +0.34 % north and -0.11 % east: millimetres over
the few metres between the homes of one swarm, which is why the choice matters.

Units: latitude and longitude in degrees, altitude in metres above mean sea level, NED in
metres (down positive). MAVLink's degE7 / mm appear only in `Geodetic.from_mavlink`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LATLON_TO_M = 0.011131884502145034   # ArduPilot's LOCATION_SCALING_FACTOR: m per 1e-7 deg
DEG_TO_M = LATLON_TO_M * 1e7

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

MAV_AUTOPILOT_PX4 = 12


@dataclass(frozen=True)
class Geodetic:
    """A point: latitude and longitude in degrees, altitude in metres AMSL."""

    lat: float
    lon: float
    alt: float

    @classmethod
    def from_mavlink(cls, lat_e7: int, lon_e7: int, alt_mm: int) -> "Geodetic":
        return cls(lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3)

    @classmethod
    def parse(cls, text: str) -> "Geodetic":
        """'LAT,LON,ALT' (degrees, degrees, metres); raises ValueError with a one-line reason."""
        parts = [p for p in text.replace(" ", "").split(",") if p]
        if len(parts) != 3:
            raise ValueError(f"expected LAT,LON,ALT, got {text!r}")
        try:
            lat, lon, alt = (float(p) for p in parts)
        except ValueError:
            raise ValueError(f"expected LAT,LON,ALT numbers, got {text!r}") from None
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt) and abs(alt) < 1e5):
            raise ValueError(f"LAT,LON,ALT out of range: {text!r}")
        return cls(lat, lon, alt)


# The swarm's home unless a flag says otherwise (PX4's and ArduPilot's SITL default near Zurich).
DEFAULT_ORIGIN = Geodetic(47.397742, 8.545594, 488.0)


def _wrap_deg(d: float) -> float:
    """A longitude difference in (-180, 180]."""
    return d - 360.0 * math.floor((d + 180.0) / 360.0)


class ArduPilotSphere:
    """ArduPilot's `Location` arithmetic (see the module docstring)."""

    name = "ardupilot"

    @staticmethod
    def _lon_scale(lat_deg: float) -> float:
        return max(math.cos(math.radians(lat_deg)), 0.01)

    def to_ned(self, point: Geodetic, origin: Geodetic) -> tuple[float, float, float]:
        """NED (m) of `point` from `origin`."""
        scale = self._lon_scale(0.5 * (point.lat + origin.lat))
        return ((point.lat - origin.lat) * DEG_TO_M,
                _wrap_deg(point.lon - origin.lon) * DEG_TO_M * scale,
                origin.alt - point.alt)

    def to_geodetic(self, ned, origin: Geodetic) -> Geodetic:
        """The point at NED offset `ned` (m) from `origin`; the inverse of `to_ned`."""
        n, e, d = (float(v) for v in ned)
        dlat = n / DEG_TO_M
        lon = origin.lon + e / (DEG_TO_M * self._lon_scale(origin.lat + 0.5 * dlat))
        return Geodetic(origin.lat + dlat, _wrap_deg(lon), origin.alt - d)

    def frame_rotation(self, frame_origin: Geodetic, swarm_origin: Geodetic) -> np.ndarray:
        """Rotation from a frame at frame_origin to one at swarm_origin: none, north is north."""
        return np.eye(3)


class Wgs84Plane:
    """The WGS-84 tangent plane at the origin, exact through ECEF (see the module docstring)."""

    name = "wgs84"

    def to_ned(self, point: Geodetic, origin: Geodetic) -> tuple[float, float, float]:
        v = ecef_to_ned_rotation(origin.lat, origin.lon) @ (geodetic_to_ecef(point) - geodetic_to_ecef(origin))
        return float(v[0]), float(v[1]), float(v[2])

    def to_geodetic(self, ned, origin: Geodetic) -> Geodetic:
        r = ecef_to_ned_rotation(origin.lat, origin.lon)
        return ecef_to_geodetic(geodetic_to_ecef(origin) + r.T @ np.asarray(ned, dtype=float))

    def frame_rotation(self, frame_origin: Geodetic, swarm_origin: Geodetic) -> np.ndarray:
        """Rotation taking NED vectors at frame_origin to NED vectors at swarm_origin."""
        rs = ecef_to_ned_rotation(swarm_origin.lat, swarm_origin.lon)
        rv = ecef_to_ned_rotation(frame_origin.lat, frame_origin.lon)
        return rs @ rv.T


ARDUPILOT = ArduPilotSphere()
WGS84 = Wgs84Plane()


def for_autopilot(mav_autopilot: int | None):
    """The model a vehicle of this HEARTBEAT autopilot uses: WGS-84 for PX4, ArduPilot's otherwise."""
    return WGS84 if mav_autopilot == MAV_AUTOPILOT_PX4 else ARDUPILOT


# ---- WGS-84 through ECEF ----------------------------------------------------------------
def geodetic_to_ecef(p: Geodetic) -> np.ndarray:
    """WGS-84 geodetic to ECEF (m), shape (3,)."""
    lat, lon = math.radians(p.lat), math.radians(p.lon)
    s, c = math.sin(lat), math.cos(lat)
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * s * s)
    return np.array([(n + p.alt) * c * math.cos(lon), (n + p.alt) * c * math.sin(lon),
                     (n * (1.0 - WGS84_E2) + p.alt) * s])


def ecef_to_geodetic(ecef) -> Geodetic:
    """ECEF (m) to WGS-84 geodetic; a fixed-point iteration on latitude, converged to 1e-12 rad."""
    x, y, z = (float(v) for v in ecef)
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - WGS84_E2))
    alt = 0.0
    for _ in range(6):
        s = math.sin(lat)
        n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * s * s)
        alt = p / math.cos(lat) - n if abs(lat) < math.radians(89.0) else z / s - n * (1.0 - WGS84_E2)
        lat = math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + alt)))
    return Geodetic(math.degrees(lat), math.degrees(lon), alt)


def ecef_to_ned_rotation(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rotation taking ECEF vectors to NED vectors at (lat, lon), shape (3, 3)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    return np.array([[-sl * co, -sl * so, cl],
                     [-so, co, 0.0],
                     [-cl * co, -cl * so, -sl]])
