"""An observer of the swarm written with zenoh alone, as a third-party logger would write it against
design.md's contract (`quadswarm/<swarm>/agents/*/state`, JSON): it imports nothing of quadswarm.

    obs = StateObserver(zenoh_config, swarm, speed=10)    # speed: sim s per wall s, for extrapolation
    obs.wait(lambda o: len(o.latest) == 6, 30, "six agents")
    obs.closest                                           # closest approach of two armed agents so far
"""
from __future__ import annotations

import json
import math
import threading
import time

import zenoh


def client_config(endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


class StateObserver:
    """Every agent's latest state, a count per agent, and the closest approach of any two armed agents.

    Samples of different agents are taken at different instants: each new one is compared with the
    others brought to its instant along their velocity. With `shared_clock` (the agents on one swarm
    clock) the instant is the samples' own sim time `t`; else the wall time each arrived (sim s = wall s
    x speed), which a loaded machine's delivery jitter blurs by tens of milliseconds."""

    def __init__(self, conf: zenoh.Config, swarm: str, speed: float = 1.0, shared_clock: bool = False):
        self.speed, self.shared_clock = speed, shared_clock
        self.latest: dict[int, tuple[float, dict]] = {}
        self.counts: dict[int, int] = {}
        self.closest = math.inf
        self.closest_pair = None
        self.lock = threading.Lock()
        self.session = zenoh.open(conf)
        self.sub = self.session.declare_subscriber(f"quadswarm/{swarm}/agents/*/state", self._on)

    def _on(self, sample) -> None:
        wall = time.monotonic()
        doc = json.loads(sample.payload.to_bytes())
        with self.lock:
            sysid = doc["sysid"]
            self.counts[sysid] = self.counts.get(sysid, 0) + 1
            if doc["armed"]:
                for other, (w, d) in self.latest.items():
                    if other != sysid and d["armed"]:
                        dt = doc["t"] - d["t"] if self.shared_clock else (wall - w) * self.speed
                        p = [d["pos_ned"][i] + d["vel_ned"][i] * dt for i in range(3)]
                        r = math.dist(p, doc["pos_ned"])
                        if r < self.closest:
                            self.closest, self.closest_pair = r, (sysid, other)
            self.latest[sysid] = (wall, doc)

    def reset_closest(self) -> None:
        with self.lock:
            self.closest, self.closest_pair = math.inf, None

    def wait(self, pred, timeout: float = 60.0, what: str = "condition") -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if pred(self):
                    return
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}; seen {sorted(self.counts)}")

    def close(self) -> None:
        self.session.close()
