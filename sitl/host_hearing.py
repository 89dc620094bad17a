"""What a host's Zenoh session hears: the cells around its vehicles, written into the board's remote slots.

`Hearing` runs on a thread of its own beside the session's publishing loop (`host_session`). It
subscribes to every cell that meets the square of half-width 1.25 x ZN_RANGE around each live local
vehicle, rounded out to whole cells (`neighbours.CELL_M`), and keeps a cell no longer needed for
UNSUBSCRIBE_AFTER_S wall s (no churn at a cell's edge); it watches each live vehicle's own observer
key for another publisher; and it follows the swarm's liveliness tokens. A subscriber's declaration
takes about 0.3 ms here (it releases the GIL): on the publishing loop a burst of them, a swarm coming
up or crossing cells, would delay its 20 Hz.

What it hears is written into the board as it arrives, on Zenoh's threads, under `lock`:
- a batch's records become remote slots (`RemoteSlots`), by the rules of `neighbours.take_batch`
  (malformed, out of range, outside the batch's cell, no source, another session's sysid: refused);
- a record naming one of this host's own sysids is an impostor's: refused, and counted in that
  vehicle's slot (`impostors`), which its agent reports in a STATUSTEXT; so is anything published on
  a local vehicle's own state key by someone else;
- a remote vehicle whose token goes is cleared at once.
Every refusal counts in the header (`dropped`, and `dropped_by` per reason: `quadswarm.board.REASONS`).
"""
from __future__ import annotations

import hashlib
import threading
import time

import numpy as np
import zenoh

from quadswarm.board import EMPTY, REASONS, REMOTE, STALL_S, Board

from . import neighbours as nb

SUBSCRIBE_WALL_S = 0.05       # how often the subscriptions follow the vehicles
UNSUBSCRIBE_AFTER_S = 2.0     # wall s a cell no longer needed stays subscribed
DEFAULT_RANGE_M, DEFAULT_STALE_S = 15.0, 0.5
_REASON = {r: i for i, r in enumerate(REASONS)}


def source_id(zid: str) -> int:
    """A publishing session's id as the board keeps it: 63 bits of its hash (0 is no source)."""
    return int.from_bytes(hashlib.blake2b(zid.encode(), digest_size=8).digest(), "little") >> 1 or 1


class RemoteSlots:
    """The board's remote slots as a neighbour table (`neighbours.NeighbourTable`'s `heard` / `remove`):
    each sysid is bound to the session first heard while it stays fresh (heard within `stale_s` sim s
    on the host's clock)."""

    def __init__(self, board: Board, stale_s: float = DEFAULT_STALE_S):
        self.board, self.stale_s = board, stale_s

    def heard(self, state: nb.NeighbourState, t_now: float, source: str) -> bool:
        s = self.board.remote[state.sysid - 1:state.sysid]
        src = source_id(source)
        if s["state"][0] == REMOTE and t_now - s["heard_t"][0] <= self.stale_s and s["source"][0] != src:
            return False
        s["pos_ned"], s["vel_ned"] = state.pos_ned, state.vel_ned
        s["yaw"], s["armed"], s["t"], s["source"] = state.yaw, 1.0 if state.armed else 0.0, state.t, src
        s["wall"] = time.monotonic()
        s["heard_t"] = t_now
        s["state"] = REMOTE
        return True

    def remove(self, sysid: int) -> None:
        self.board.remote[sysid - 1]["state"] = EMPTY

    def prune(self, t_now: float) -> None:
        """Free the slots not heard for long (readers skip them already, by their own ZN_STALE)."""
        r = self.board.remote
        old = (r["state"] == REMOTE) & (t_now - r["heard_t"] > 10 * self.stale_s)
        r["state"][old] = EMPTY


class Hearing:
    """The subscriptions of one host session on `board`; `start()` its thread, `close()` for good."""

    def __init__(self, session, board: Board, swarm: str):
        self.session, self.board, self.swarm = session, board, swarm
        self.lock = threading.Lock()
        self.remote = RemoteSlots(board)
        self.cells: dict[tuple[int, int], object] = {}          # subscribed cell -> subscriber
        self.unneeded_since: dict[tuple[int, int], float] = {}
        self.watches: dict[int, object] = {}                     # local sysid -> its own state key's subscriber
        self._occupied = None                                    # the (cell, reach) set last subscribed for
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="host-hearing", daemon=True)
        self._alive = session.liveliness().declare_subscriber(nb.all_tokens(swarm), self._on_token, history=True)

    # ---- counters (any thread, under the lock) ---------------------------------------
    def refuse(self, reasons) -> None:
        h = self.board.header
        for reason in reasons:
            h["dropped"] += 1
            h["dropped_by"][0, _REASON[reason]] += 1

    def _own(self, sysid: int) -> bool:
        """A record names one of this host's sysids: an impostor's, counted where its agent sees it."""
        if sysid in self.board.sysids:
            self.board.slot(sysid)["impostors"] += 1
            return True
        return False

    def host_time(self) -> float:
        """The host's sim time: the newest local agent's (s)."""
        live = self.board.live(STALL_S)
        return float(self.board.slots["t"][live].max()) if live.any() else 0.0

    # ---- Zenoh's threads -------------------------------------------------------------
    def _on_batch(self, sample, cell) -> None:
        source = sample.source_info
        with self.lock:
            taken, refused = nb.take_batch(sample.payload.to_bytes(), cell,
                                           None if source is None else str(source.source_id.zid), self.host_time(),
                                           self.remote, self._own)
            self.board.header["heard"] += taken
            self.refuse(refused)

    def _on_own_state(self, sample, sysid) -> None:
        try:
            nb.unpack_state_json(sample.payload.to_bytes(), sysid)
            reason = "impostor"
        except nb.BadMessage as e:
            reason = str(e)
        with self.lock:
            self.refuse([reason])
            self.board.slot(sysid)["impostors"] += 1

    def _on_token(self, sample) -> None:
        sysid = nb.sysid_of(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.DELETE and sysid is not None and sysid not in self.board.sysids:
            with self.lock:
                self.remote.remove(sysid)

    # ---- its own thread --------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(SUBSCRIBE_WALL_S):
            try:
                self.follow(time.monotonic())
            except Exception:        # noqa: BLE001 - the session went: the publishing loop opens it again
                return

    def follow(self, wall: float) -> None:
        b = self.board
        live = b.live(STALL_S, wall) & (b.slots["pid"] != 0)
        self._follow_watches(live)
        self._follow_cells(live, wall)
        stale = b.slots["stale"][live]
        with self.lock:
            self.remote.stale_s = float(stale.max()) if stale.size and stale.max() > 0 else DEFAULT_STALE_S
            self.remote.prune(self.host_time())

    def _follow_watches(self, live: np.ndarray) -> None:
        up = set((np.flatnonzero(live) + self.board.first).tolist())
        for sysid in set(self.watches) - up:
            self.watches.pop(sysid).undeclare()
        for sysid in up - set(self.watches):
            self.watches[sysid] = self.session.declare_subscriber(
                nb.state_key(self.swarm, sysid), lambda smp, k=sysid: self._on_own_state(smp, k),
                allowed_origin=zenoh.Locality.REMOTE)

    def _follow_cells(self, live: np.ndarray, wall: float) -> None:
        s = self.board.slots
        pos, rng = s["pos_ned"][live], s["range"][live]
        rng = np.where(rng > 0, rng, DEFAULT_RANGE_M)
        ok = np.isfinite(pos[:, :2]).all(axis=1) & (np.abs(pos[:, :2]) <= nb.POS_LIMIT_M).all(axis=1)
        cells = np.floor(pos[ok, :2] / nb.CELL_M).astype(np.int64)
        reach = np.ceil(1.25 * np.minimum(rng[ok], 200.0) / nb.CELL_M).astype(np.int64)
        occupied = set(zip(cells[:, 0].tolist(), cells[:, 1].tolist(), reach.tolist()))
        if occupied != self._occupied:
            want = {(i + di, j + dj) for i, j, m in occupied for di in range(-m, m + 1) for dj in range(-m, m + 1)}
            for c in want - set(self.cells):
                self.cells[c] = self.session.declare_subscriber(
                    nb.cell_expr(self.swarm, c), lambda smp, c=c: self._on_batch(smp, c),
                    allowed_origin=zenoh.Locality.REMOTE)
            for c in want:
                self.unneeded_since.pop(c, None)
            for c in set(self.cells) - want:
                self.unneeded_since.setdefault(c, wall)
            self._occupied = occupied
        for c, since in list(self.unneeded_since.items()):
            if wall - since > UNSUBSCRIBE_AFTER_S:
                del self.unneeded_since[c]
                self.cells.pop(c).undeclare()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        for sub in [*self.cells.values(), *self.watches.values(), self._alive]:
            try:
                sub.undeclare()
            except Exception:        # noqa: BLE001 - the session may be gone already
                pass
        self.cells.clear()
        self.watches.clear()
