"""What the autopilot answers a request with: a typed result, and a reason a person can read.

Every request to the autopilot (arm, set_mode, takeoff, set_guided_target, ...) returns an
`Outcome`. Callers branch on `Outcome.result`, never on the text; the reason is written for a
STATUSTEXT (ArduPilot's wording, at most 50 characters) and it is the caller that sends it, so
the autopilot stays free of MAVLink. `Result` carries MAV_RESULT's numbers, so a COMMAND_ACK
sends `int(outcome.result)` as it is.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass


class Result(enum.IntEnum):
    """MAV_RESULT, by meaning."""
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1   # valid, but not in the vehicle's present state (a setpoint before takeoff)
    DENIED = 2                 # refused: a bad value, or not allowed (ArduCopter answers most refusals so)
    UNSUPPORTED = 3
    FAILED = 4                 # allowed, but it cannot be done (a takeoff while already flying)
    IN_PROGRESS = 5            # for long-running commands that report progress (none yet)


class Severity(enum.IntEnum):
    """MAV_SEVERITY of the autopilot's messages (STATUSTEXT)."""
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6


@dataclass(frozen=True, slots=True)
class Outcome:
    result: Result
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.result is Result.ACCEPTED

    @staticmethod
    def accepted() -> Outcome:
        return ACCEPTED

    @staticmethod
    def denied(reason: str) -> Outcome:
        return Outcome(Result.DENIED, reason)

    @staticmethod
    def rejected(reason: str) -> Outcome:
        """Temporarily rejected: ask again when the vehicle's state allows it."""
        return Outcome(Result.TEMPORARILY_REJECTED, reason)

    @staticmethod
    def failed(reason: str) -> Outcome:
        return Outcome(Result.FAILED, reason)

    @staticmethod
    def unsupported(reason: str = "") -> Outcome:
        return Outcome(Result.UNSUPPORTED, reason)


ACCEPTED = Outcome(Result.ACCEPTED)
