"""The host's board: the shared memory where one host's vehicles meet, and the contract for reading it.

`spawn` maps the board before it forks, so every agent inherits it (anonymous memory), or in a
file under /dev/shm (`spawn --board FILE`) that tools open to read the host's ground truth. Both
sides may import this module: the agents write it, the formation service's lockstep adapter and
tools read it (numpy only, no simulator code).

Layout, one mapping:

    header   magic, version, the local sysid range (first, count), the lockstep barrier's round
             (a futex word: see `Board.wait_round`), the host session's state (connected; listened: someone
             subscribes to what it publishes) and its counters
    slots    one per local vehicle, sysids first..first+count-1 (`slots[sysid - first]`)
    service  one slot: the formation service's, for lockstep (`quadswarm gcs --lockstep FILE`)
    remote   one per sysid 1..250 (`remote[sysid - 1]`): vehicles of other hosts, written by this
             host's Zenoh session (`sitl.host_session`) as it hears them

Each agent writes its own slot once per wake-up: a handful of aligned 8-byte fields, each written
in one store and `t` last, so a reader sees every field either old or new (no lock). The board
carries what no MAVLink message has to: that an agent is alive and advancing (a stalled process is
seen even while it lives), which sim time it has reached, where it is, and its neighbour-plane
settings (ZN_RATE, ZN_RANGE, ZN_STALE), which the host session follows.

Slot fields (local and remote alike; units s, m, m/s, rad; NED in the swarm frame):
  wall        time.monotonic() of the last write (local: the agent's; remote: the host session's)
  t           sim s the vehicle has reached (remote: the t its publisher stamped)
  pos_ned, vel_ned, yaw, armed (0/1), mode (ArduCopter number)
  state       EMPTY, RUNNING (a local agent), STOPPED, REMOTE (heard from another host)
  pid         the agent's process (0: expected by spawn, not written yet)
  step        sim s one wake-up integrates
  pos_hist, vel_hist   the same at the last two wake-ups, by the parity of the wake-up's number
              t / step: in lockstep no agent is ever two wake-ups ahead of another, so the entry of
              wake-up k is intact until every agent has passed it (the agents' neighbour query reads it)
  rate, range, stale   the agent's ZN_RATE (Hz), ZN_RANGE (m), ZN_STALE (sim s)
  heard_t     remote: the host's sim time when it was heard (the newest local agent's t)
  source      remote: the publishing Zenoh session, hashed to 63 bits (who owns the sysid)
  impostors   local: samples that named this sysid from another publisher (refused by the host session)
  nbr_age     local: wall s since a neighbour's slot was written, when this agent last read it (one
              neighbour per read, each in turn: a sample of the plane's publish-to-read age)

The service slot's `t` is the sim time up to which the agents may run: a service that steps on the
swarm clock writes it, and the agents wait for it as for a slower agent (`sitl.barrier.Lockstep`).
"""
from __future__ import annotations

import math
import mmap
import os
import time

import numpy as np

from . import futex as _futex

MAX_SYSID = 250
MAGIC = 0x32445241424D5351          # b"QSMBARD2" little-endian
VERSION = 3
SLOT = np.dtype([("wall", "<f8"), ("t", "<f8"), ("pos_ned", "<f8", 3), ("vel_ned", "<f8", 3), ("yaw", "<f8"),
                 ("armed", "<f8"), ("mode", "<f8"), ("state", "<i8"), ("pid", "<i8"), ("step", "<f8"),
                 ("pos_hist", "<f8", (2, 3)), ("vel_hist", "<f8", (2, 3)), ("rate", "<f8"), ("range", "<f8"),
                 ("stale", "<f8"), ("heard_t", "<f8"), ("source", "<i8"), ("impostors", "<i8"), ("nbr_age", "<f8")],
                align=True)
# why a neighbour datum was refused: the host session counts each in header["dropped_by"][index]
REASONS = ("size", "version", "count", "duplicate", "sysid", "cell", "value", "impostor", "source", "json",
           "type", "board")
HEADER = np.dtype([("magic", "<i8"), ("version", "<i8"), ("first", "<i8"), ("count", "<i8"), ("round", "<i8"),
                   ("session_pid", "<i8"), ("session_wall", "<f8"), ("connected", "<i8"), ("listened", "<i8"),
                   ("heard", "<i8"),
                   ("dropped", "<i8"), ("published", "<i8"), ("dropped_by", "<i8", len(REASONS))], align=True)
EMPTY, RUNNING, STOPPED, REMOTE = 0, 1, 2, 3
START_GRACE_S = 10.0     # wall s an expected agent may take to write its slot the first time
STALL_S = 1.0            # wall s without a write after which an agent (or the service) is out of the barrier
SERVICE_GRACE_S = 60.0   # wall s an expected service may take (started by hand, after the swarm)
COLUMN = {name: SLOT.fields[name][1] // 8 for name in SLOT.names}   # a field's first 8-byte word in a slot
_WALL, _T, _STATE, _PID = COLUMN["wall"], COLUMN["t"], COLUMN["state"], COLUMN["pid"]


def _mark_expected(slot) -> None:
    """Running at sim 0 from now, by no process yet (pid 0): waited for through its grace period."""
    slot["t"], slot["wall"], slot["state"], slot["pid"] = 0.0, time.monotonic(), RUNNING, 0


def _size(count: int) -> int:
    return HEADER.itemsize + SLOT.itemsize * (count + 1 + MAX_SYSID)


class Board:
    """`Board(count)` maps anonymous memory (create it before forking), `Board(count, path)` creates the
    file, `Board.open(path)` maps an existing one. Local sysids are first..first+count-1.

    Views: `header` (one record), `slots` (local, by sysid - first), `service` (a one-slot array),
    `remote` (by sysid - 1), and `words` / `ints`, every slot (local, service, remote in that order)
    as rows of 8-byte floats / ints for compiled readers (`COLUMN` gives a field's first word)."""

    def __init__(self, count: int, path: str | None = None, first: int = 1, _mem=None):
        if not 1 <= count <= MAX_SYSID or not 1 <= first <= MAX_SYSID - count + 1:
            raise ValueError(f"a board holds sysids 1..{MAX_SYSID}: first {first}, count {count} do not fit")
        size = _size(count)
        self.path = path
        self.owner = _mem is None              # it made the mapping (and the file): close removes the file
        if _mem is not None:
            self.mem = _mem
        elif path is None:
            self.mem = mmap.mmap(-1, size)
        else:
            # made under a temporary name and renamed into place once its header is written (below): a
            # reader that finds the path (gcs --lockstep, started with spawn) never maps half a board
            building = f"{path}.{os.getpid()}.new"
            fd = os.open(building, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                os.ftruncate(fd, size)
                self.mem = mmap.mmap(fd, size)
            finally:
                os.close(fd)
        self.header = np.frombuffer(self.mem, dtype=HEADER, count=1)
        every = np.frombuffer(self.mem, dtype=SLOT, count=count + 1 + MAX_SYSID, offset=HEADER.itemsize)
        self.slots, self.service, self.remote = every[:count], every[count:count + 1], every[count + 1:]
        words = SLOT.itemsize // 8
        self.words = np.frombuffer(self.mem, dtype="<f8", offset=HEADER.itemsize).reshape(-1, words)
        self.ints = self.words.view("<i8")
        self.count, self.first = count, first
        self._round_addr = self.header.ctypes.data + HEADER.fields["round"][1]
        if _mem is None:
            h = self.header
            h["magic"], h["version"], h["first"], h["count"] = MAGIC, VERSION, first, count
            if path is not None:
                os.replace(building, path)

    @classmethod
    def open(cls, path: str) -> "Board":
        """Map the board at path (a ValueError if it is none)."""
        fd = os.open(path, os.O_RDWR)
        try:
            size = os.fstat(fd).st_size
            if size < HEADER.itemsize:
                raise ValueError(f"{path}: not a quadswarm board")
            mem = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        magic, version, first, count = (int(x) for x in np.frombuffer(mem, dtype="<i8", count=4))
        if magic != MAGIC or version != VERSION or not 1 <= count <= MAX_SYSID or size != _size(count):
            mem.close()
            raise ValueError(f"{path}: not a quadswarm board (version {VERSION})")
        return cls(count, path, first, _mem=mem)

    @property
    def sysids(self) -> range:
        """The local vehicles' sysids."""
        return range(self.first, self.first + self.count)

    def slot(self, sysid: int):
        """Local vehicle sysid's slot (a one-record view); KeyError if it is not local."""
        if sysid not in self.sysids:
            raise KeyError(f"sysid {sysid} is not local to this board ({self.first}..{self.first + self.count - 1})")
        i = sysid - self.first
        return self.slots[i:i + 1]

    def expect(self, sysid: int) -> None:
        """Mark a slot as running from now (spawn, before forking its agent), so a barrier waits for it
        from the start instead of running ahead until it first writes."""
        _mark_expected(self.slot(sysid)[0])

    def expect_service(self) -> None:
        """The agents wait at sim 0 for a formation service to join (spawn --lockstep-gcs), for up to
        SERVICE_GRACE_S wall s, so a lockstep run starts the same way every time."""
        _mark_expected(self.service[0])

    def service_release(self, stall_s: float, now: float | None = None) -> float:
        """Sim s up to which the service lets the agents run; inf when no live service takes part."""
        now = time.monotonic() if now is None else now
        row, ints, words = self.count, self.ints, self.words      # plain 8-byte words: read in a wake-up's hot path
        if ints[row, _STATE] != RUNNING:
            return math.inf
        age = now - words[row, _WALL]
        if age < stall_s or (ints[row, _PID] == 0 and age < SERVICE_GRACE_S):
            return float(words[row, _T])
        return math.inf

    def clear(self, sysid: int) -> None:
        """The agent is gone (spawn saw it die): nobody waits for it, the host session withdraws it."""
        self.slot(sysid)["state"] = STOPPED
        self.next_round()

    def live(self, stall_s: float, now: float | None = None) -> np.ndarray:
        """Mask of the local slots whose agent runs and wrote within stall_s wall seconds; an expected agent
        that has not written yet (pid 0) gets START_GRACE_S, since a fork's first write can take longer
        than a stall, and a barrier that dropped it would race ahead of it."""
        now = time.monotonic() if now is None else now
        s = self.slots
        age = now - s["wall"]
        return (s["state"] == RUNNING) & ((age < stall_s) | ((s["pid"] == 0) & (age < START_GRACE_S)))

    def times(self) -> np.ndarray:
        """Every local slot's sim time at one instant: copied until two copies agree. A single copy is not
        one instant: a reader preempted while it copies sees agents that advanced meanwhile (two wake-ups
        apart in a lockstep swarm, on a loaded machine). Sim times only grow, so two equal copies held
        between the end of the first and the start of the second."""
        t = self.slots["t"].copy()
        for _ in range(100):
            again = self.slots["t"].copy()
            if np.array_equal(t, again):
                break
            t = again
        return t

    def skew(self, stall_s: float = 1.0) -> float:
        """Sim seconds between the most advanced and the least advanced live agent, now (nan: none)."""
        live = self.live(stall_s)
        t = self.times()[live]
        return float(t.max() - t.min()) if t.size else float("nan")

    # ---- the lockstep barrier's wake-ups -------------------------------------------------
    def round(self) -> int:
        """The barrier's round: read it, check the condition you wait for, then `wait_round(it)`."""
        return int(self.header["round"][0]) & 0xFFFFFFFF

    def wait_round(self, seen: int, timeout_s: float) -> None:
        """Sleep in the kernel until the round moves on from `seen` (`next_round`) or timeout_s passes: a
        waiting agent takes no CPU from the ones it waits for (a futex on the board's shared memory)."""
        _futex.wait(self._round_addr, seen, timeout_s)

    def next_round(self) -> None:
        """Move the round on and wake every waiter: the last agent to reach a time, a service releasing one."""
        h = self.header
        h["round"] = (int(h["round"][0]) + 1) & 0xFFFFFFFF
        _futex.wake(self._round_addr)

    def close(self) -> None:
        """Unmap; the board's maker also removes its file."""
        self.header = self.slots = self.service = self.remote = self.words = self.ints = None
        try:
            self.mem.close()
        except BufferError:
            pass        # a caller still holds a view of the slots (a traceback's frame): unmapped when it goes
        if self.owner and self.path is not None:
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass


class SlotWriter:
    """An agent's own slot: `write` once per wake-up, `touch` while it waits at a barrier."""

    def __init__(self, board: Board, sysid: int, step_s: float = 0.0):
        try:
            self.slot = board.slot(sysid)
        except KeyError as e:
            raise ValueError(str(e).strip("'\"")) from None
        self.board, self.sysid, self.step = board, sysid, step_s
        self.row = sysid - board.first           # in board.words / board.ints
        self.slot["step"] = step_s
        self.pid = os.getpid()

    def settings(self, rate_hz: float, range_m: float, stale_s: float) -> None:
        """The agent's ZN_RATE, ZN_RANGE and ZN_STALE, for the host session."""
        s = self.slot
        s["rate"], s["range"], s["stale"] = rate_hz, range_m, stale_s

    def write(self, t: float, pos_ned, vel_ned, yaw: float = 0.0, armed: bool = False, mode: int = 0) -> None:
        s = self.slot
        s["pos_ned"] = pos_ned
        s["vel_ned"] = vel_ned
        s["yaw"], s["armed"], s["mode"] = yaw, 1.0 if armed else 0.0, mode
        if self.step > 0:
            k = round(t / self.step) % 2
            s["pos_hist"][0, k] = pos_ned
            s["vel_hist"][0, k] = vel_ned
        s["t"] = t
        s["state"] = RUNNING
        s["wall"] = time.monotonic()
        s["pid"] = self.pid          # from the first write on: till then an expected slot has START_GRACE_S

    def touch(self) -> None:
        """Still alive (waiting at the barrier): refresh the wall stamp only."""
        self.slot["wall"] = time.monotonic()

    @property
    def impostors(self) -> int:
        """Samples naming this sysid that the host session refused as another publisher's."""
        return int(self.slot["impostors"][0])

    def stop(self) -> None:
        self.slot["state"] = STOPPED
