"""HEARTBEAT out (the ArduCopter identity) and in (which senders count as our ground station)."""
from __future__ import annotations

from quadswarm.dialect import mavlink as M

ARMED_FLAGS = M.MAV_MODE_FLAG_SAFETY_ARMED


def send_heartbeat(mav, armed: bool, custom_mode: int, failsafe: bool) -> None:
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | \
        M.MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    if failsafe:
        status = M.MAV_STATE_CRITICAL
    else:
        status = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
    mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, custom_mode, status)


def is_gcs_heartbeat(msg, my_gcs_sysid: int) -> bool:
    """A HEARTBEAT from a ground station: MAV_TYPE_GCS, or from the SYSID_MYGCS system."""
    return msg.type == M.MAV_TYPE_GCS or msg.get_srcSystem() == my_gcs_sysid
