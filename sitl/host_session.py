"""A host's one Zenoh session: the board carried to other hosts and to observers.

A spawn's agents open no Zenoh session: they meet at the board (`quadswarm.board`), and this one
session, in a process that spawn forks and restarts if it dies, joins the board to the rest of the
swarm. Every `tick` it reads the local slots (numpy, all at once) and:

- declares the liveliness token `quadswarm/S/agents/K` of each local vehicle that runs, and withdraws
  it when spawn reaps the agent (its slot STOPPED: within one tick) or the agent stalls (no write for
  STALL_S wall s: within a second); a stalled agent that writes again is declared again;
- publishes each live vehicle's observer state (`quadswarm/S/agents/K/state`, design.md's JSON) at its
  ZN_RATE of sim time, stamped with the sim time of the slot it read;
- publishes one batch per occupied cell per period, holding every local vehicle in that cell, so
  other hosts receive a sample per cell, not one per vehicle (`sitl.neighbours`);
- hears the cells around its vehicles and writes what it hears into the board's remote slots, on a
  thread of its own (`host_hearing.Hearing`: the bad-input rules, the impostor rule, tokens).

Session: client mode, the spawn's `--zenoh-connect` endpoints (or its router), multicast off, a 1 s
lease. It cannot open without a router: it retries every RETRY_WALL_S, and once open Zenoh
reconnects by itself when the router comes back (tokens and subscriptions are declared again). It
says once on stderr when the plane goes down (no router answers: other hosts and observers see
nothing, the agents still keep clear of each other on the board) and when it is back; the header's
`connected` says the same to the agents (STAT_ZN_* and the agent's `zn_connected`), and `listened`
whether anyone subscribes to the observer keys: while no one does, an idle agent on the ground need not
write its slot at ZN_RATE, and wakes as seldom as one with no plane. Its publishers send to other
sessions only (`Locality.REMOTE`): its own subscriptions, to its cells and to its vehicles' keys for
impostors, must not count as listeners.
"""
from __future__ import annotations

import math
import os
import signal
import threading
import time
from dataclasses import dataclass

import numpy as np
import zenoh

from quadswarm.board import STALL_S, Board
from quadswarm.dialect import COPTER_MODE_NAMES

from . import neighbours as nb
from .host_hearing import Hearing
from .zenoh_session import DEFAULT_ENDPOINT, session_config

RETRY_WALL_S = 1.0
CHECK_WALL_S = 1.0            # how often the router link is checked
DEFAULT_RATE_HZ = 20.0


@dataclass
class HostSettings:
    swarm: str = "local"
    connect: tuple = (DEFAULT_ENDPOINT,)
    config_file: str | None = None
    speedup: float = 1.0          # the spawn's: how fast sim time runs against wall time (inf: flat out)
    lease_ms: int = 1000


class _Vehicle:
    """What the session declared for one live local vehicle: its token and its observer key's publisher."""

    def __init__(self, token, publisher):
        self.token, self.publisher = token, publisher

    def undeclare(self) -> None:
        for what in (self.publisher, self.token):
            try:
                what.undeclare()
            except Exception:     # noqa: BLE001 - the session may be gone already
                pass


class HostSession:
    """The session of one host's board; `run(stop)` until the event is set. announce(text): stderr."""

    def __init__(self, board: Board, settings: HostSettings, announce=print):
        self.board, self.s, self.announce = board, settings, announce
        self.session = self.hearing = None
        self.zid = ""
        self.vehicles: dict[int, _Vehicle] = {}
        self.cell_pubs: dict[tuple[int, int], object] = {}
        self.next_pub = np.full(board.count, -1.0)                # sim s each local vehicle is next due
        self.last_pub = np.full(board.count, -1.0)                # the sim time it was last published at
        self._sn = 0
        self._up = None                                           # the plane's last announced state
        self._next_check = 0.0
        self._unheard = 0                                         # checks in a row that found no subscriber
        h = board.header[0:1]
        h["session_pid"], h["connected"], h["listened"] = os.getpid(), 0, 1

    # ---- the session -----------------------------------------------------------------
    def _open(self) -> bool:
        try:
            self.session = zenoh.open(session_config(self.s.connect, self.s.config_file, self.s.lease_ms))
        except Exception as e:       # noqa: BLE001 - no router yet: fly on, try again
            self._say_plane(False, str(e).split(" at ")[0])
            return False
        self.zid = str(self.session.zid())
        self.hearing = Hearing(self.session, self.board, self.s.swarm)
        self.hearing.start()
        return True

    def _say_plane(self, up: bool, why: str = "") -> None:
        self.board.header["connected"] = 1 if up else 0
        if up == self._up:
            return
        where = ", ".join(self.s.connect)
        if up:
            self.announce(f"the neighbour plane is up: swarm '{self.s.swarm}' on {where}")
        else:
            self.announce(f"warning: the neighbour plane is down: no Zenoh router answers on {where}"
                          + (f" ({why})" if why else "") + "; this host's agents still keep clear of each other, "
                          "other hosts and observers see none of them until it is back")
        self._up = up

    def _check_link(self, wall: float) -> None:
        """Once every CHECK_WALL_S: is a router there, and does anyone subscribe to the observer keys? (Other
        hosts hear the cells; a vehicle idle on the ground is fresh to them at less than ZN_RATE.)"""
        if wall < self._next_check:
            return
        self._next_check = wall + CHECK_WALL_S
        self._say_plane(bool(list(self.session.info.routers_zid())))
        heard = any(v.publisher.matching_status.matching for v in self.vehicles.values())
        # taken as listened from the start, and as not only after two checks in a row: a subscriber's
        # interest reaches a new publisher a moment after it is declared, and its first samples count
        self._unheard = 0 if heard else self._unheard + 1
        self.board.header["listened"] = 1 if heard or self._unheard < 2 else 0

    # ---- the board's vehicles --------------------------------------------------------
    def _declare(self, sysid: int) -> _Vehicle:
        sw, ses = self.s.swarm, self.session
        return _Vehicle(ses.liveliness().declare_token(nb.token_key(sw, sysid)),
                        ses.declare_publisher(nb.state_key(sw, sysid), congestion_control=zenoh.CongestionControl.BLOCK,
                                              allowed_destination=zenoh.Locality.REMOTE))

    def _follow_vehicles(self, live: np.ndarray) -> None:
        up = set((np.flatnonzero(live) + self.board.first).tolist())
        for sysid in set(self.vehicles) - up:
            self.vehicles.pop(sysid).undeclare()
        for sysid in up - set(self.vehicles):
            self.vehicles[sysid] = self._declare(sysid)
            self.next_pub[sysid - self.board.first] = self.last_pub[sysid - self.board.first] = -1.0

    def _publish(self, live: np.ndarray) -> None:
        """Every live vehicle due at its ZN_RATE (of sim time; flat out, where sim time has no rate, every
        vehicle that moved on at each tick): its observer state (when someone listens: Zenoh would drop it
        unsent anyway) and its record in its cell's batch."""
        s, nxt = self.board.slots, self.next_pub
        t = s["t"].copy()
        on_time = t >= nxt - 1e-9 if math.isfinite(self.s.speedup) else True
        due = np.flatnonzero(live & on_time & (t > self.last_pub))
        if not due.size:
            return
        rate = s["rate"][due]
        period = 1.0 / np.where(rate > 0, rate, DEFAULT_RATE_HZ)
        nxt[due] = np.where(nxt[due] >= 0, np.maximum(nxt[due] + period, t[due]), t[due] + period)
        self.last_pub[due] = t[due]
        pos, vel, yaw, armed, mode = (s[f][due].tolist() for f in ("pos_ned", "vel_ned", "yaw", "armed", "mode"))
        batches = {}
        for n, i in enumerate(due.tolist()):
            sysid, ti, p, w = self.board.first + i, float(t[i]), tuple(pos[n]), tuple(vel[n])
            if not (nb.finite_in_range(ti, p, w) and math.isfinite(yaw[n])):
                with self.hearing.lock:
                    self.hearing.refuse(["board"])      # never published: a broken slot must not reach anyone
                continue
            pub = self.vehicles[sysid].publisher
            if pub.matching_status.matching:
                pub.put(nb.state_json(sysid, ti, p, w, yaw[n], armed[n] > 0,
                                      COPTER_MODE_NAMES.get(int(mode[n]), str(int(mode[n])))))
            batches.setdefault(nb.cell_of(p), []).append(nb.NeighbourState(sysid, ti, p, w, yaw[n], armed[n] > 0))
        for cell, states in batches.items():
            pub = self.cell_pubs.get(cell)
            if pub is None:
                pub = self.cell_pubs[cell] = self.session.declare_publisher(
                    nb.cell_key(self.s.swarm, cell, self.zid), congestion_control=zenoh.CongestionControl.BLOCK,
                    allowed_destination=zenoh.Locality.REMOTE)
            self._sn += 1
            pub.put(nb.pack_batch(states), source_info=zenoh.SourceInfo(pub.id, self._sn))
            self.board.header["published"] += len(states)

    def tick(self) -> None:
        wall = time.monotonic()
        b = self.board
        b.header["session_wall"] = wall
        live = b.live(STALL_S, wall) & (b.slots["pid"] != 0)
        self._check_link(wall)
        self._follow_vehicles(live)
        self._publish(live)

    def period(self) -> float:
        """Wall s between ticks: half the shortest wake-up or publish period of the live agents, so none is
        missed; flat out, the fastest ZN_RATE of wall time (20 Hz of sim time would be thousands of samples a
        wall second per vehicle, for no observer that can take them)."""
        s = self.board.slots
        if not math.isfinite(self.s.speedup):
            rate = s["rate"][self.board.live(STALL_S)]
            return 1.0 / float(rate.max()) if rate.size and rate.max() > 0 else 1.0 / DEFAULT_RATE_HZ
        live = self.board.live(STALL_S)
        sim = DEFAULT_RATE_HZ ** -1
        if live.any():
            rate = s["rate"][live]
            step = s["step"][live]
            sim = min(float(step[step > 0].min()) if (step > 0).any() else sim,
                      1.0 / float(rate.max()) if rate.max() > 0 else sim)
        return min(0.05, max(0.001, 0.5 * sim / self.s.speedup))

    def run(self, stop: threading.Event) -> int:
        while not stop.is_set():
            self.board.header["session_wall"] = time.monotonic()
            if self.session is None and not self._open():
                stop.wait(RETRY_WALL_S)
                continue
            try:
                self.tick()
            except Exception as e:   # noqa: BLE001 - a session error must never end the host's plane
                self.announce(f"warning: the host's Zenoh session failed ({type(e).__name__}: {e}); opening it again")
                self.close()
                continue
            stop.wait(self.period())
        self.close()
        return 0

    def close(self) -> None:
        if self.hearing is not None:
            self.hearing.close()
            self.hearing = None
        for v in self.vehicles.values():
            v.undeclare()
        self.vehicles.clear()
        self.cell_pubs.clear()
        if self.session is not None:
            try:
                self.session.close()
            except Exception:     # noqa: BLE001 - its router may be gone
                pass
            self.session = None
        self.board.header["connected"] = 0


def serve(board: Board, settings: HostSettings, announce) -> int:
    """Run a host session until SIGTERM (the process body spawn forks); returns an exit code."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    return HostSession(board, settings, announce).run(stop)
