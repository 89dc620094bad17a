"""A standalone agent's Zenoh session: publish its state, hear its neighbours, keep the neighbour table.

Agents of a `spawn` open no session: they meet at their host's board and the host's one session
(`sitl.host_session`) carries them. A `quadswarm agent` started on its own has no board, so it keeps
a client session of its own and is, to everyone else, a host of one vehicle: it publishes the
observer state and a batch of one in its cell, declares its token, and hears the batches of the
cells around it, from host sessions and other standalone agents alike. Keys, cells and wire formats
are in `sitl.neighbours`.

The agent calls `tick(t, ...)` once per wake-up, on its own thread; nothing here runs Python on
Zenoh's threads (every subscription is a FIFO channel drained by `tick`), so the agent's state
is never touched concurrently.

Session: client mode, explicit endpoints (`--zenoh-connect`, default the loopback router on
tcp/127.0.0.1:7447), multicast scouting off, a 1 s lease so a vanished agent is noticed within a
second. A client cannot open without a reachable router, so while none answers the agent flies
on and `tick` tries again every `RETRY_WALL_S`; once open, Zenoh reconnects by itself when the
router restarts (tokens and subscriptions are declared again). The order in which router and
agents start does not matter. `zenoh.open` runs on a helper thread, never on the agent's: an
endpoint that accepts TCP but does not finish Zenoh's handshake (an overloaded router, another
service on the port) holds an open for Zenoh's open timeout (10 s), which would stop the vehicle.

Bad input: every subscription takes remote samples only (`Locality.REMOTE`: an agent never hears
its own puts), so anything on its own state key was published by someone else, and a batch record
naming its sysid is someone else's: both are dropped and counted ('impostor', or the reason the
payload is malformed), and the agent says so in a STATUSTEXT at most every IMPOSTOR_NOTE_S sim s
("Zenoh: another publisher uses sysid K"). Malformed batches are dropped by reason the same way.
Every drop counts in `stats['dropped']` (STAT_ZN_BAD), by reason in `dropped_by_reason`.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import zenoh

from quadswarm.dialect import COPTER_MODE_NAMES

from . import neighbours as nb
from .avoidance import Neighbours
from .board_link import IMPOSTOR_NOTE_S
from .zenoh_session import DEFAULT_ENDPOINT, session_config

RETRY_WALL_S = 1.0
FIFO_DEPTH = 4096


@dataclass
class PlaneSettings:
    """What the plane needs to know; rate and range follow the ZN_RATE / ZN_RANGE parameters."""

    swarm: str = "local"
    connect: tuple = (DEFAULT_ENDPOINT,)
    config_file: str | None = None     # JSON5, any Zenoh setting (TLS, mTLS, ...); our defaults fill the rest
    rate_hz: float = 20.0              # publish rate, sim Hz
    sensing_range: float = 15.0        # D, m
    stale_s: float = 0.5               # sim s after which a silent neighbour is dropped
    lease_ms: int = 1000


class ZenohPlane:
    """The Zenoh side of one standalone agent. `table` holds the neighbours; `stats` counts what was heard."""

    def __init__(self, sysid: int, settings: PlaneSettings):
        self.sysid = sysid
        self.s = settings
        self.table = nb.NeighbourTable(sysid, settings.stale_s)
        self.stats = {"published": 0, "heard": 0, "dropped": 0, "opens": 0, "open_failures": 0}
        self.dropped_by_reason: dict[str, int] = {}
        self.last_error = ""
        self.session = None
        self.zid = ""
        self._next_open_wall = 0.0
        self._opening: threading.Thread | None = None    # a zenoh.open in flight
        self._opened = None                               # its outcome: a Session or an error text
        self._closed = False
        self._next_pub_t = -1.0
        self._cells: dict[tuple[int, int], object] = {}   # cell -> subscriber
        self._sub_at = None                                # where the cell set was last chosen
        self._my_cell = None
        self._cell_pub = None
        self._state_pub = None
        self._token = None
        self._alive = None
        self._own_state = None                             # a subscriber on this agent's own state key
        self._cell_sn = 0                                  # source-info sequence number of batch puts
        self.impostors = 0                                 # samples naming our sysid from someone else

    # ---- session ---------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self.session is not None

    def _open_in_background(self, config) -> None:
        """Runs on the helper thread: open, hand the outcome over (a plain attribute, read by `tick`)."""
        try:
            session = zenoh.open(config)
        except Exception as e:       # noqa: BLE001 - any failure is one more attempt later
            self._opened = str(e).split(" at ")[0]
            return
        if self._closed:             # the agent stopped meanwhile
            session.close()
            return
        self._opened = session

    def _open(self, wall: float) -> None:
        """Start an open if none is in flight and the retry period is over; take one that finished."""
        if self._opening is not None:
            if self._opening.is_alive():
                return
            self._opening, outcome, self._opened = None, self._opened, None
            if not isinstance(outcome, zenoh.Session):
                self.stats["open_failures"] += 1
                self.last_error = str(outcome)
                return
            try:
                self._declare(outcome)
            except Exception as e:   # noqa: BLE001 - the session went while declaring: start over
                self.last_error = f"{type(e).__name__}: {e}"
                self.session = outcome
                self._reset()
            return
        if wall < self._next_open_wall:
            return
        self._next_open_wall = wall + RETRY_WALL_S
        config = session_config(self.s.connect, self.s.config_file, self.s.lease_ms)
        self._opening = threading.Thread(target=self._open_in_background, args=(config,), daemon=True,
                                         name="zenoh-open")
        self._opening.start()

    def _declare(self, session) -> None:
        self.session = session
        self.zid = str(session.zid())
        self.stats["opens"] += 1
        sw = self.s.swarm
        # BLOCK, not Zenoh's default DROP: a loaded router must not thin the 20 Hz an observer is promised;
        # a hung router cannot stall the vehicle, the 1 s lease closes the session long before the
        # socket buffer fills at this rate
        self._state_pub = self.session.declare_publisher(nb.state_key(sw, self.sysid),
                                                         congestion_control=zenoh.CongestionControl.BLOCK)
        self._token = self.session.liveliness().declare_token(nb.token_key(sw, self.sysid))
        self._alive = self.session.liveliness().declare_subscriber(
            nb.all_tokens(sw), handler=zenoh.handlers.FifoChannel(FIFO_DEPTH), history=True)
        self._own_state = self._subscribe(nb.state_key(sw, self.sysid))

    def _subscribe(self, key_expr: str):
        return self.session.declare_subscriber(key_expr, handler=zenoh.handlers.FifoChannel(FIFO_DEPTH),
                                               allowed_origin=zenoh.Locality.REMOTE)

    def close(self) -> None:
        """For good (the agent stops): an open still in flight closes what it gets."""
        self._closed = True
        self._drop_session()

    def _drop_session(self) -> None:
        if self.session is not None:
            try:
                self.session.close()
            except Exception:      # closing a session whose router vanished must not stop the agent
                pass
            self.session = None

    def _reset(self) -> None:
        """Start over: a session error must never stop the vehicle."""
        self._drop_session()
        self._cells.clear()
        self._cell_pub = self._state_pub = self._token = self._alive = self._own_state = None
        self._sub_at = self._my_cell = None

    # ---- cells -----------------------------------------------------------------------
    def _follow_cells(self, pos_ned) -> None:
        d = self.s.sensing_range
        sw = self.s.swarm
        cell = nb.cell_of(pos_ned)
        if cell != self._my_cell:
            if self._cell_pub is not None:
                self._cell_pub.undeclare()
            self._cell_pub = self.session.declare_publisher(nb.cell_key(sw, cell, self.zid),
                                                            congestion_control=zenoh.CongestionControl.BLOCK)
            self._my_cell = cell
        h = 0.25 * d
        if self._sub_at is not None and max(abs(pos_ned[0] - self._sub_at[0]), abs(pos_ned[1] - self._sub_at[1])) <= h:
            return
        want = nb.cells_around(pos_ned, d + h)
        for c in set(self._cells) - want:
            self._cells.pop(c).undeclare()
        for c in want - set(self._cells):
            self._cells[c] = self._subscribe(nb.cell_expr(sw, c))
        self._sub_at = (pos_ned[0], pos_ned[1])

    def resubscribe(self) -> None:
        """Choose the cells again at the next tick (the sensing range changed)."""
        self._sub_at = None

    # ---- the per-wake work -----------------------------------------------------------
    def _drop(self, reason: str) -> None:
        self.stats["dropped"] += 1
        self.dropped_by_reason[reason] = self.dropped_by_reason.get(reason, 0) + 1

    def _own(self, sysid: int) -> bool:
        if sysid == self.sysid:
            self.impostors += 1
            return True
        return False

    def _hear(self, t: float) -> None:
        for cell, sub in self._cells.items():
            while (sample := sub.try_recv()) is not None:
                source = sample.source_info
                taken, refused = nb.take_batch(sample.payload.to_bytes(), cell,
                                               None if source is None else str(source.source_id.zid), t,
                                               self.table, self._own)
                self.stats["heard"] += taken
                for reason in refused:
                    self._drop(reason)
        while (sample := self._own_state.try_recv()) is not None:
            try:
                nb.unpack_state_json(sample.payload.to_bytes(), self.sysid)
                reason = "impostor"
            except nb.BadMessage as e:
                reason = str(e)
            self._drop(reason)
            self.impostors += 1
        while (sample := self._alive.try_recv()) is not None:
            if sample.kind == zenoh.SampleKind.DELETE:
                sysid = nb.sysid_of(str(sample.key_expr))
                if sysid is not None:
                    self.table.remove(sysid)
        self.table.prune(t)

    def tick(self, t: float, pos_ned, vel_ned, yaw: float, armed: bool, mode: str) -> None:
        """Once per wake-up, t in swarm sim seconds: open if needed, hear, publish when due."""
        if self.session is None:
            self._open(time.monotonic())
            if self.session is None:
                return
        try:
            self._follow_cells(pos_ned)
            self._hear(t)
            if t >= self._next_pub_t:
                period = 1.0 / self.s.rate_hz
                self._next_pub_t = max(self._next_pub_t + period, t) if self._next_pub_t >= 0 else t + period
                self._cell_sn += 1
                me = nb.NeighbourState(self.sysid, t, tuple(pos_ned), tuple(vel_ned), yaw, armed)
                self._cell_pub.put(nb.pack_batch([me]), source_info=zenoh.SourceInfo(self._cell_pub.id, self._cell_sn))
                self._state_pub.put(nb.state_json(self.sysid, t, pos_ned, vel_ned, yaw, armed, mode))
                self.stats["published"] += 1
        except Exception as e:       # noqa: BLE001 - a session error must never stop the vehicle: start over
            self.last_error = f"{type(e).__name__}: {e}"
            self._reset()


class NeighbourLink:
    """A standalone agent's per-wake service for its plane: it reads the snapshot, hands the autopilot the
    neighbours within the sensing range and writes the plane's counters back into the snapshot.

    Rate, range and staleness follow the ZN_RATE / ZN_RANGE / ZN_STALE parameters as they change.
    say(text): how the agent tells its ground station (a STATUSTEXT) that someone publishes as it."""

    def __init__(self, plane: ZenohPlane, state, params, set_neighbours, say=None):
        self.plane, self.state, self.params, self.set_neighbours = plane, state, params, set_neighbours
        self.say = say
        self.nbrs = Neighbours()
        self._impostors_told = 0
        self._told_t = -math.inf

    def _follow_params(self) -> None:
        s, p = self.plane.s, self.params
        s.rate_hz = p["ZN_RATE"]
        self.plane.table.stale_s = s.stale_s = p["ZN_STALE"]
        if p["ZN_RANGE"] != s.sensing_range:
            s.sensing_range = p["ZN_RANGE"]
            self.plane.resubscribe()

    def tick(self) -> None:
        st, plane = self.state, self.plane
        self._follow_params()
        plane.tick(st.t, st.pos_ned, st.vel_ned, st.euler[2], st.armed, COPTER_MODE_NAMES.get(st.mode, str(st.mode)))
        self.nbrs.fill(plane.table.near(st.pos_ned, plane.s.sensing_range, st.t))
        self.set_neighbours(st.sysid, self.nbrs)
        st.zn_connected = plane.connected
        st.zn_neighbours = len(plane.table)
        st.zn_heard = plane.stats["heard"]
        st.zn_dropped = plane.stats["dropped"]
        if self.say is not None and plane.impostors > self._impostors_told and st.t - self._told_t >= IMPOSTOR_NOTE_S:
            self.say(f"Zenoh: another publisher uses sysid {st.sysid}")
            self._impostors_told, self._told_t = plane.impostors, st.t

    def close(self) -> None:
        self.plane.close()
