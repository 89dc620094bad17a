"""The base every ground-side micro-service derives from (`template.py` starts a new one), and the
registry that hands each message to the clients that registered for it.

A client is built with its VehicleLink (gcs.vehicle_link: the vehicle's sysid and compid, the encoder
`mav`, the fleet table's row, the other clients) and registers its handlers:

    reg.on_message("PARAM_VALUE", self.on_param_value)     # handler(message, wall s it arrived)

Messages reach a link already routed by the vehicle's sysid (gcs.hub), so no handler checks the
sender. A client that waits for replies says so in `busy`, and `tick(wall)` resends what is overdue;
the hub calls it after every poll that brought messages. Retries run on wall time: acks come back at
once whatever the swarm's speedup.
"""
from __future__ import annotations

from collections.abc import Callable


class Registry:
    """Which handlers each MAVLink message type goes to, in the order they registered."""

    def __init__(self):
        self._handlers: dict[str, list[Callable]] = {}

    def on_message(self, msg_type: str, handler: Callable) -> None:
        self._handlers.setdefault(msg_type, []).append(handler)

    def dispatch(self, msg, wall: float) -> bool:
        """Run the handlers of this message's type (wall: monotonic s it arrived); True if any ran."""
        handlers = self._handlers.get(msg.get_type())
        if handlers is None:
            return False
        for handler in handlers:
            handler(msg, wall)
        return True


class LinkClient:
    """One micro-service of a vehicle's link, seen from the ground."""

    def __init__(self, link):
        self.link = link

    def register(self, reg: Registry) -> None:
        pass

    @property
    def busy(self) -> bool:
        """Waiting for a reply that `tick` may have to ask for again."""
        return False

    def tick(self, wall: float) -> None:
        """Resend what has waited too long (wall: monotonic s)."""


def overrides(client: LinkClient, hook: str) -> bool:
    return getattr(type(client), hook) is not getattr(LinkClient, hook)
