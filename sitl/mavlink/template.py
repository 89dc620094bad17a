"""A new MAVLink micro-service starts here: copy this file and fill it in.

1. Handle a message: register it in `register` (`To` says whom it must be addressed to; the
   registry checks it, so the handler never does); reply with `self.host.mav.<msg>_send(...)`.
2. Handle a command: `reg.on_command(MAV_CMD_..., handler)`; the handler gets a `Command`
   (its `number`/`integer` read a param or refuse it) and returns an `Outcome` (the ACK's result;
   a reason goes out as a STATUSTEXT). A reply that must follow the ACK goes through `host.defer`.
3. Read the vehicle only from `self.host.state`; change it only through `self.host.autopilot`.
4. Add the class to SERVICES in `mavlink/__init__.py` and a fast test (tests/test_agent_services.py
   shows how to run a service without sockets).
"""
from __future__ import annotations

from quadswarm.dialect import mavlink as M

from ..autopilot import Outcome
from .command import Command
from .link_service import LinkService
from .registry import To


class TemplateService(LinkService):
    def register(self, reg) -> None:
        reg.on_message("NAMED_VALUE_FLOAT", self.on_named_value, to=To.ANYONE)
        reg.on_command(M.MAV_CMD_USER_1, self.user_1)

    def on_named_value(self, msg) -> None:
        st = self.host.state
        self.host.mav.named_value_float_send(st.time_boot_ms, b"echo", msg.value)

    def user_1(self, c: Command) -> Outcome:
        c.number(0, 0.0, 1.0, "param1")          # raises a refusal the ACK reports as DENIED
        return Outcome.accepted()
