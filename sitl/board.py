"""The swarm's board: one shared-memory slot per agent, written by the agent, read by everyone.

`spawn` maps the board before it forks, so every agent inherits it (anonymous memory), or in a
file under /dev/shm (`spawn --board FILE`) that tools open to read the swarm's ground truth.
Each agent writes its own slot once per wake-up: a handful of aligned 8-byte fields, each written
in one store, so a reader sees every field either old or new (no lock). The board carries what no
MAVLink message has to: that an agent is alive and advancing (a stalled process is seen even while
it lives), which sim time it has reached, where it is. The lockstep barrier (`swarm_clock.py`) and
the skew benchmark read it.

Slot fields: wall (time.monotonic of the agent's last write, s), t (sim s reached), pos_ned (m, swarm
frame), vel_ned (m/s), state (0 never written, 1 running, 2 stopped cleanly), pid.
"""
from __future__ import annotations

import mmap
import os
import time

import numpy as np

SLOT = np.dtype([("wall", "<f8"), ("t", "<f8"), ("pos_ned", "<f8", 3), ("vel_ned", "<f8", 3),
                 ("state", "<i8"), ("pid", "<i8")], align=True)
EMPTY, RUNNING, STOPPED = 0, 1, 2
START_GRACE_S = 10.0     # wall s an expected agent may take to write its slot the first time


class Board:
    """Slots for sysids 1..count. `Board(count)` maps anonymous memory (create it before forking);
    `Board(count, path)` creates the file; `Board.open(path)` maps an existing one."""

    def __init__(self, count: int, path: str | None = None, _mem=None):
        if not 1 <= count <= 250:
            raise ValueError("a board holds 1..250 slots")
        size = SLOT.itemsize * count
        self.path = path
        self.owner = _mem is None              # it made the mapping (and the file): close removes the file
        if _mem is not None:
            self.mem = _mem
        elif path is None:
            self.mem = mmap.mmap(-1, size)
        else:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                os.ftruncate(fd, size)
                self.mem = mmap.mmap(fd, size)
            finally:
                os.close(fd)
        self.slots = np.frombuffer(self.mem, dtype=SLOT, count=count)
        self.count = count

    @classmethod
    def open(cls, path: str) -> "Board":
        fd = os.open(path, os.O_RDWR)
        try:
            size = os.fstat(fd).st_size
            if size == 0 or size % SLOT.itemsize:
                raise ValueError(f"{path}: not a quadswarm board")
            mem = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        return cls(size // SLOT.itemsize, path, _mem=mem)

    def expect(self, sysid: int) -> None:
        """Mark a slot as running from now (spawn, before forking its agent), so a barrier waits for it
        from the start instead of running ahead until it first writes."""
        s = self.slots[sysid - 1]
        s["t"], s["wall"], s["state"], s["pid"] = 0.0, time.monotonic(), RUNNING, 0

    def clear(self, sysid: int) -> None:
        """The agent is gone (spawn saw it die): nobody waits for it."""
        self.slots[sysid - 1]["state"] = STOPPED

    def live(self, stall_s: float, now: float | None = None) -> np.ndarray:
        """Mask of the slots whose agent runs and wrote within stall_s wall seconds; an expected agent
        that has not written yet (pid 0) gets START_GRACE_S, since a fork's first write can take longer
        than a stall, and a barrier that dropped it would race ahead of it."""
        now = time.monotonic() if now is None else now
        s = self.slots
        age = now - s["wall"]
        return (s["state"] == RUNNING) & ((age < stall_s) | ((s["pid"] == 0) & (age < START_GRACE_S)))

    def skew(self, stall_s: float = 1.0) -> float:
        """Sim seconds between the most advanced and the least advanced live agent, now (nan: none)."""
        t = self.slots["t"][self.live(stall_s)]
        return float(t.max() - t.min()) if t.size else float("nan")

    def close(self) -> None:
        """Unmap; the board's maker also removes its file."""
        self.slots = None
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
    """An agent's own slot."""

    def __init__(self, board: Board, sysid: int):
        if not 1 <= sysid <= board.count:
            raise ValueError(f"sysid {sysid} has no slot on a board of {board.count}")
        self.board, self.sysid = board, sysid
        self.slot = board.slots[sysid - 1:sysid]
        self.slot["pid"] = os.getpid()

    def write(self, t: float, pos_ned, vel_ned) -> None:
        s = self.slot
        s["pos_ned"] = pos_ned
        s["vel_ned"] = vel_ned
        s["t"] = t
        s["state"] = RUNNING
        s["wall"] = time.monotonic()

    def touch(self) -> None:
        """Still alive (waiting at the barrier): refresh the wall stamp only."""
        self.slot["wall"] = time.monotonic()

    def stop(self) -> None:
        self.slot["state"] = STOPPED
