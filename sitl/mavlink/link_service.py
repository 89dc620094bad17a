"""`LinkService`: the base every MAVLink micro-service of the agent derives from (`template.py` starts a new one).

A service is built with the Host (host.py: the snapshot, the autopilot's requests, the encoder),
registers its message and command handlers with the Registry (registry.py), and may do work:

    tick()     every wake-up, after the physics step and the snapshot refresh (streams, retries)
    settle()   after every handled message, once the snapshot's status is current (announcements)

The agent calls only the hooks a service overrides.
"""
from __future__ import annotations


class LinkService:
    def __init__(self, host):
        self.host = host

    def register(self, reg) -> None:
        pass

    def tick(self) -> None:
        pass

    def settle(self) -> None:
        pass


def overrides(service: LinkService, hook: str) -> bool:
    return getattr(type(service), hook) is not getattr(LinkService, hook)
