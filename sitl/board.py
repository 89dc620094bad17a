"""The swarm's board: one shared-memory slot per agent, written by the agent, read by everyone.

`spawn` maps the board before it forks, so every agent inherits it (anonymous memory), or in a
file under /dev/shm (`spawn --board FILE`) that tools open to read the swarm's ground truth.
Each agent writes its own slot once per wake-up: a handful of aligned 8-byte fields, each written
in one store, so a reader sees every field either old or new (no lock). The board carries what no
MAVLink message has to: that an agent is alive and advancing (a stalled process is seen even while
it lives), which sim time it has reached, where it is. The lockstep barrier (`swarm_clock.py`) and
the skew benchmark read it.

Slot fields: wall (time.monotonic of the agent's last write, s), t (sim s reached), pos_ned (m, swarm
frame), vel_ned (m/s), state (0 never written, 1 running, 2 stopped cleanly), pid, step (sim s one
wake-up integrates), pos_hist / vel_hist (the same at the last two wake-ups, by the parity of the
wake-up's number t / step: in lockstep no agent is ever two wake-ups ahead of another, so the entry
of wake-up k is intact until every agent has passed it; `Board.near_at` reads it).

After the agents' slots comes one more, the formation service's (`Board.service`): a service that
steps on the swarm clock (`quadswarm gcs --lockstep FILE`) writes there, as `t`, the sim time up to
which the agents may run; they wait for it as for a slower agent (`swarm_clock.Lockstep`).
"""
from __future__ import annotations

import math
import mmap
import os
import time

import numpy as np

SLOT = np.dtype([("wall", "<f8"), ("t", "<f8"), ("pos_ned", "<f8", 3), ("vel_ned", "<f8", 3),
                 ("state", "<i8"), ("pid", "<i8"), ("step", "<f8"), ("pos_hist", "<f8", (2, 3)),
                 ("vel_hist", "<f8", (2, 3))], align=True)
EMPTY, RUNNING, STOPPED = 0, 1, 2
START_GRACE_S = 10.0     # wall s an expected agent may take to write its slot the first time
SERVICE_GRACE_S = 60.0   # wall s an expected service may take (started by hand, after the swarm)


def _mark_expected(slot) -> None:
    """Running at sim 0 from now, by no process yet (pid 0): waited for through its grace period."""
    slot["t"], slot["wall"], slot["state"], slot["pid"] = 0.0, time.monotonic(), RUNNING, 0


class Board:
    """Slots for sysids 1..count (`slots`), and the service's (`service`, a one-slot array). `Board(count)`
    maps anonymous memory (create it before forking); `Board(count, path)` creates the file;
    `Board.open(path)` maps an existing one."""

    def __init__(self, count: int, path: str | None = None, _mem=None):
        if not 1 <= count <= 250:
            raise ValueError("a board holds 1..250 slots")
        size = SLOT.itemsize * (count + 1)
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
        every = np.frombuffer(self.mem, dtype=SLOT, count=count + 1)
        self.slots, self.service = every[:count], every[count:]
        self.count = count

    @classmethod
    def open(cls, path: str) -> "Board":
        fd = os.open(path, os.O_RDWR)
        try:
            size = os.fstat(fd).st_size
            if size < 2 * SLOT.itemsize or size % SLOT.itemsize:
                raise ValueError(f"{path}: not a quadswarm board")
            mem = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        return cls(size // SLOT.itemsize - 1, path, _mem=mem)

    def expect(self, sysid: int) -> None:
        """Mark a slot as running from now (spawn, before forking its agent), so a barrier waits for it
        from the start instead of running ahead until it first writes."""
        _mark_expected(self.slots[sysid - 1])

    def expect_service(self) -> None:
        """The agents wait at sim 0 for a formation service to join (spawn --lockstep-gcs), for up to
        SERVICE_GRACE_S wall s, so a lockstep run starts the same way every time."""
        _mark_expected(self.service)

    def service_release(self, stall_s: float, now: float | None = None) -> float:
        """Sim s up to which the service lets the agents run; inf when no live service takes part."""
        now = time.monotonic() if now is None else now
        s = self.service[0]
        age = now - s["wall"]
        if s["state"] == RUNNING and (age < stall_s or (s["pid"] == 0 and age < SERVICE_GRACE_S)):
            return float(s["t"])
        return math.inf

    def near_at(self, k: int, me: int, pos_ned, radius: float, stall_s: float, step: float) -> list:
        """[(sysid, pos_ned, vel_ned, range m)], nearest first, of the live agents other than sysid `me`
        within `radius` of pos_ned at wake-up k (sim time k * step, step the reader's), each brought
        forward one wake-up along its velocity. For agents in lockstep: the same values whenever it is
        read while the reader is at wake-up k or k + 1. It runs every wake-up of every agent, so it
        touches the fields once each and returns at the first empty answer."""
        s = self.slots
        t_k = k * step
        t = s["t"]
        use = self.live(stall_s) & (t >= t_k - 1e-6) & (t <= t_k + step + 1e-6)
        use[me - 1] = False
        idx = np.flatnonzero(use)
        if not idx.size:
            return []
        b = k % 2
        vel = s["vel_hist"][idx, b]
        d = s["pos_hist"][idx, b] + vel * step - np.asarray(pos_ned, dtype=float)
        r2 = np.einsum("ij,ij->i", d, d)
        inside = np.flatnonzero(r2 <= radius * radius)
        if not inside.size:
            return []
        pos = d[inside] + np.asarray(pos_ned, dtype=float)
        r = np.sqrt(r2[inside])
        order = np.lexsort((idx[inside], r))
        return [(int(idx[inside[n]]) + 1, tuple(pos[n].tolist()), tuple(vel[inside[n]].tolist()), float(r[n]))
                for n in order]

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

    def times(self) -> np.ndarray:
        """Every slot's sim time at one instant: copied until two copies agree. A single copy is not one
        instant: a reader preempted while it copies sees agents that advanced meanwhile (two wake-ups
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

    def close(self) -> None:
        """Unmap; the board's maker also removes its file."""
        self.slots = self.service = None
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

    def __init__(self, board: Board, sysid: int, step_s: float = 0.0):
        if not 1 <= sysid <= board.count:
            raise ValueError(f"sysid {sysid} has no slot on a board of {board.count}")
        self.board, self.sysid, self.step = board, sysid, step_s
        self.slot = board.slots[sysid - 1:sysid]
        self.slot["step"] = step_s
        self.pid = os.getpid()

    def write(self, t: float, pos_ned, vel_ned) -> None:
        s = self.slot
        s["pos_ned"] = pos_ned
        s["vel_ned"] = vel_ned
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

    def stop(self) -> None:
        self.slot["state"] = STOPPED
