"""HEARTBEAT in: which senders count as our ground station (the GCS failsafe listens to them).

HEARTBEAT out is a telemetry message (telemetry.heartbeat): streamed at 1 Hz and sent at once
when the mode or arming changes (streams.py).
"""
from __future__ import annotations

from quadswarm.dialect import mavlink as M

from .link_service import LinkService
from .registry import To


class HeartbeatService(LinkService):
    def register(self, reg) -> None:
        reg.on_message("HEARTBEAT", self.on_heartbeat, to=To.ANYONE)

    def on_heartbeat(self, msg) -> None:
        """A ground station: MAV_TYPE_GCS, or the SYSID_MYGCS system."""
        if msg.type == M.MAV_TYPE_GCS or msg.get_srcSystem() == int(self.host.params["SYSID_MYGCS"]):
            self.host.autopilot.gcs_heartbeat()
