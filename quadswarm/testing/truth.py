"""Ground truth from the agents themselves: their Zenoh state keys, recorded and compared pairwise.

One Zenoh client session on the swarm's router subscribes to ``quadswarm/<swarm>/agents/*/state``
(design.md's observer contract: JSON with ``t`` in the agent's sim seconds and ``pos_ned``,
``vel_ned`` in the swarm frame, published at ZN_RATE sim Hz). This is what the vehicles did,
not what MAVLink says they did, so a test can hold a ground station's beliefs against it.

Closest approach: samples of different agents arrive at different instants, so each new one is
compared with every other agent's latest brought to the same wall instant along its velocity
(sim s = wall s x speedup), for at most one publish period; an older sample (a paused agent) is
taken where it stands. A killed agent is forgotten (`forget`) until it runs again (`expect`).
Every sample goes to a CSV.
"""
from __future__ import annotations

import json
import math
import threading
import time

import zenoh

from quadswarm.sitl.neighbours import all_states
from quadswarm.sitl.zenoh_session import session_config

CSV_HEADER = "wall_s,sysid,t,n,e,d,vn,ve,vd,yaw,armed,mode\n"


class Truth:
    def __init__(self, endpoint: str, swarm: str, speedup: float, csv_path: str, publish_period_s: float):
        self.speedup = speedup
        self.max_extrapolation_s = publish_period_s
        self.latest: dict[int, tuple[float, dict]] = {}     # sysid -> (wall, state JSON)
        self.samples: dict[int, int] = {}
        self.forgotten: set[int] = set()                      # killed: a sample still in flight is dropped
        self.closest = math.inf
        self.closest_pair: tuple[int, int] | None = None
        self.cond = threading.Condition()
        self._wall0 = time.monotonic()
        self._csv = open(csv_path, "w", encoding="utf-8", buffering=1 << 16)
        self._csv.write(CSV_HEADER)
        self.session = zenoh.open(session_config((endpoint,), None))   # a client, as the agents are
        self.sub = self.session.declare_subscriber(all_states(swarm), self._on)

    def _on(self, sample) -> None:
        wall = time.monotonic()
        try:
            doc = json.loads(sample.payload.to_bytes())
            sysid, pos, v = int(doc["sysid"]), [float(x) for x in doc["pos_ned"]], [float(x) for x in doc["vel_ned"]]
            row = (f"{sysid},{float(doc['t'])},{pos[0]},{pos[1]},{pos[2]},{v[0]},{v[1]},{v[2]},{float(doc['yaw'])},"
                   f"{int(bool(doc['armed']))},{doc['mode']}\n")
        except (ValueError, KeyError, TypeError):
            return                    # not the observer contract's JSON: nothing to compare or record
        with self.cond:
            if self._csv.closed or sysid in self.forgotten:
                return
            for other, (w, d) in self.latest.items():
                if other == sysid:
                    continue
                dt = min((wall - w) * self.speedup, self.max_extrapolation_s) if math.isfinite(self.speedup) else 0.0
                p = [d["pos_ned"][i] + d["vel_ned"][i] * dt for i in range(3)]
                r = math.dist(p, pos)
                if r < self.closest:
                    self.closest, self.closest_pair = r, tuple(sorted((sysid, other)))
            self.latest[sysid] = (wall, doc)
            self.samples[sysid] = self.samples.get(sysid, 0) + 1
            self._csv.write(f"{wall - self._wall0:.4f},{row}")
            self.cond.notify_all()

    def forget(self, sysid: int) -> None:
        with self.cond:
            self.forgotten.add(sysid)
            self.latest.pop(sysid, None)

    def expect(self, sysid: int) -> None:
        """sysid runs again (restarted): hear it again."""
        with self.cond:
            self.forgotten.discard(sysid)

    def flush(self) -> None:
        with self.cond:
            if not self._csv.closed:
                self._csv.flush()

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()
        with self.cond:
            self._csv.close()
