"""The vehicle-state snapshot: all that the outward-facing parts read (MAVLink services, later Zenoh).

Plain floats, ints and tuples, copied from the vehicle and the autopilot: nothing that reads
the snapshot can reach into either. The agent refreshes it in two sizes:

- `refresh(ap)` once per wake-up, after the physics step: everything;
- `refresh_status(ap)` also after every handled message: the cheap fields a command can change
  (armed, mode, home, mission, health), so a reply or a HEARTBEAT right after it is current.

Frames and units: NED in the swarm frame (m, m/s), angles rad, body rates rad/s; lat/lon deg,
altitudes m (AMSL, or above home for alt_rel); sim time s (t) and ms (time_boot_ms).
"""
from __future__ import annotations

import enum

from quadswarm.geodesy import ARDUPILOT, Geodetic


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE."""
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class VehicleState:
    __slots__ = (
        # identity, fixed at boot
        "sysid", "uid", "origin", "unix_epoch_us",
        # status: also refreshed after every handled message
        "armed", "mode", "flying", "landed_state", "failsafe", "gps_ok", "healthy",
        "home_ned", "home_lat", "home_lon", "home_alt_amsl",
        "mission_seq", "mission_count", "mission_done",
        # the transport, the loop and the Zenoh plane (the agent writes these)
        "bad_packets", "sign_refused", "sign_replays", "load_permille",
        "zn_connected", "zn_neighbours", "zn_heard", "zn_dropped",
        # motion and power: refreshed once per wake-up
        "t", "time_boot_ms", "time_unix_us", "pos_ned", "vel_ned", "euler", "rates_body",
        "lat", "lon", "alt_amsl", "alt_rel",
        "batt_volts", "batt_amps", "batt_consumed_mah", "batt_energy_hj", "batt_remaining", "throttle_pct",
    )

    def __init__(self, sysid: int, uid: int, origin: Geodetic, unix_epoch_us: int):
        self.sysid, self.uid, self.origin, self.unix_epoch_us = sysid, uid, origin, unix_epoch_us
        self.home_ned = None
        self.bad_packets = self.sign_refused = self.sign_replays = 0
        self.load_permille = 0
        self.zn_connected = False
        self.zn_neighbours = self.zn_heard = self.zn_dropped = 0

    def refresh_status(self, ap) -> None:
        self.armed = ap.armed
        self.mode = ap.mode.number
        self.flying = ap.flying
        self.landed_state = ap.landed_state
        self.failsafe = ap.failsafe
        self.gps_ok = ap.gps_ok()
        self.healthy = ap.healthy()
        home = tuple(ap.home_ned)
        if home != self.home_ned:
            g = ARDUPILOT.to_geodetic(home, self.origin)
            self.home_ned, self.home_lat, self.home_lon, self.home_alt_amsl = home, g.lat, g.lon, g.alt
        m = ap.mission
        self.mission_seq = m.current
        self.mission_count = len(m.items)
        self.mission_done = m.done

    def refresh(self, ap) -> None:
        self.refresh_status(ap)
        v, b = ap.vehicle, ap.battery
        t = v.t
        self.t = t
        self.time_boot_ms = int(t * 1000.0) & 0xFFFFFFFF
        self.time_unix_us = int(self.unix_epoch_us + t * 1e6)
        pos = v.pos_ned
        self.pos_ned = pos
        self.vel_ned = v.vel_ned
        self.euler = v.euler
        self.rates_body = v.rates_body
        g = ARDUPILOT.to_geodetic(pos, self.origin)
        self.lat, self.lon, self.alt_amsl = g.lat, g.lon, g.alt
        self.alt_rel = self.home_ned[2] - pos[2]
        self.batt_volts = b.volts
        self.batt_amps = b.amps
        self.batt_consumed_mah = b.consumed_mah
        self.batt_energy_hj = b.energy_j / 100.0
        self.batt_remaining = b.remaining
        self.throttle_pct = 0.0
        if v.armed:
            volts = v.volts
            self.throttle_pct = 100.0 * (volts[0] + volts[1] + volts[2] + volts[3]) / (4 * v.params.battery_volts)
