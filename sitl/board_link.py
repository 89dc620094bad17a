"""An agent's neighbours from its host's board: one compiled read per wake-up, whatever is in range.

A spawn's agents meet at the board (`quadswarm.board`): each writes its slot once per wake-up, and
each finds its neighbours with one pass over every slot, local and remote, in compiled code
(`sitl.jit`): about a microsecond for the board's 250 remote slots and a spawn's local ones, with no
Zenoh delivery in the agent at all. Remote slots are what the host's Zenoh session
(`sitl.host_session`) heard from other hosts; to the agent they are neighbours like the others.

What the query takes (positions NED, swarm frame, m; times in swarm sim s):
- a local slot whose agent runs (state RUNNING, written within `stall_s` wall s, pid set) and is not
  the reader. Paced, its latest state, brought forward along its velocity to the reader's time (at
  most ZN_STALE). In lockstep, its state at the wake-up the reader just integrated (`pos_hist` by the
  parity of the wake-up's number), brought forward one wake-up: the same values whether the other
  agent has run its next wake-up yet or not, so a lockstep run gives the same numbers every time;
- a remote slot heard within the reader's ZN_STALE (sim s on the host's clock, `heard_t`), brought
  forward by its age;
- within the reader's ZN_RANGE. A slot whose position or velocity is not finite or out of range is
  skipped and counted (the bad-input rule: dropped and counted, never flown on).
"""
from __future__ import annotations

import math
import time

import numpy as np

from quadswarm.board import COLUMN, MAX_SYSID, REMOTE, RUNNING, STALL_S, Board, SlotWriter
from .avoidance import Neighbours
from .neighbours import POS_LIMIT_M, VEL_LIMIT_MS
from .jit import jit

IMPOSTOR_NOTE_S = 10.0    # sim s between two STATUSTEXTs about another publisher of this sysid

_WALL, _T, _POS, _VEL = COLUMN["wall"], COLUMN["t"], COLUMN["pos_ned"], COLUMN["vel_ned"]
_STATE, _PID, _HPOS, _HVEL, _HEARD = COLUMN["state"], COLUMN["pid"], COLUMN["pos_hist"], COLUMN["vel_hist"], \
    COLUMN["heard_t"]


@jit
def _query(words, ints, n_local, first, me, px, py, pz, t_now, radius, stale, now_wall, stall_s, lockstep, k, step,
           out_ids, out_pos, out_vel, out_r, out_age):
    """Fill the out_ arrays with the neighbours within radius, nearest first (ties by sysid); returns (how
    many, slots refused); out_age: wall s since each one's slot was written (by its agent, or by the host
    session as it heard it). Sysids are visited in order, local ones on their rows, the others on their
    remote rows (the host session never writes a local sysid's remote row), then sorted stably by range."""
    n = 0
    bad = 0
    t_k = k * step
    b = k % 2
    r2max = radius * radius
    for sysid in range(1, MAX_SYSID + 1):
        local = first <= sysid < first + n_local
        row = sysid - first if local else n_local + sysid
        if row == me:
            continue
        state = ints[row, _STATE]
        if local:
            if state != RUNNING or ints[row, _PID] == 0 or now_wall - words[row, _WALL] >= stall_s:
                continue
            t = words[row, _T]
            if lockstep:
                if t < t_k - 1e-6 or t > t_k + step + 1e-6:
                    continue
                c, cv, dt = _HPOS + 3 * b, _HVEL + 3 * b, step
            else:
                c, cv, dt = _POS, _VEL, min(max(t_now - t, 0.0), stale)
        else:
            if state != REMOTE:
                continue
            age = t_now - words[row, _HEARD]
            if age > stale:
                continue
            c, cv, dt = _POS, _VEL, max(age, 0.0)
        vx, vy, vz = words[row, cv], words[row, cv + 1], words[row, cv + 2]
        x, y, z = words[row, c] + vx * dt, words[row, c + 1] + vy * dt, words[row, c + 2] + vz * dt
        if not (abs(x) <= POS_LIMIT_M and abs(y) <= POS_LIMIT_M and abs(z) <= POS_LIMIT_M
                and abs(vx) <= VEL_LIMIT_MS and abs(vy) <= VEL_LIMIT_MS and abs(vz) <= VEL_LIMIT_MS):
            bad += 1                                  # NaN fails every comparison
            continue
        dx, dy, dz = x - px, y - py, z - pz
        d2 = dx * dx + dy * dy + dz * dz
        if d2 > r2max:
            continue
        out_ids[n], out_r[n], out_age[n] = sysid, math.sqrt(d2), now_wall - words[row, _WALL]
        out_pos[n, 0], out_pos[n, 1], out_pos[n, 2] = x, y, z
        out_vel[n, 0], out_vel[n, 1], out_vel[n, 2] = vx, vy, vz
        n += 1
    if n > 1:
        order = np.argsort(out_r[:n], kind="mergesort")
        out_ids[:n] = out_ids[:n][order]
        out_r[:n] = out_r[:n][order]
        out_age[:n] = out_age[:n][order]
        out_pos[:n] = out_pos[:n][order]
        out_vel[:n] = out_vel[:n][order]
    return n, bad


def query(board: Board, me: int, pos_ned, t: float, radius: float, stale_s: float, out: Neighbours,
          lockstep: bool = False, k: int = 0, step: float = 0.0, stall_s: float = STALL_S) -> int:
    """Fill `out` with the neighbours of local sysid `me` (0: none) standing at pos_ned at sim time t:
    within radius (m), heard within stale_s (sim s); in lockstep as of wake-up k (of `step` sim s).
    Returns the slots refused as bad input."""
    n, bad = _query(board.words, board.ints, board.count, board.first, me - board.first if me else -1,
                    float(pos_ned[0]), float(pos_ned[1]), float(pos_ned[2]), float(t), float(radius), float(stale_s),
                    time.monotonic(), stall_s, lockstep, k, step, out.sysid, out.pos_ned, out.vel_ned, out.r,
                    out.age)
    out.n = n
    return bad


class BoardLink:
    """The agent's per-wake service on its host's board: it hands the autopilot the neighbours within
    ZN_RANGE, tells the host session its ZN_* settings, and writes the plane's counters into the snapshot
    (STAT_ZN_NBRS: in range now; STAT_ZN_RX / STAT_ZN_BAD: what the host session heard and refused, plus
    the slots this agent refused). say(text): a STATUSTEXT, when another publisher claims this sysid."""

    def __init__(self, writer: SlotWriter, state, params, set_neighbours, lockstep: bool = False, say=None):
        self.writer, self.board, self.state, self.params = writer, writer.board, state, params
        self.set_neighbours, self.lockstep, self.say = set_neighbours, lockstep, say
        self.nbrs = Neighbours()
        self.refused = 0
        self._sample = 0
        self._settings = None
        self._impostors_told = 0
        self._told_t = -math.inf

    @property
    def listened(self) -> bool:
        """Someone subscribes to the observer keys the host session publishes."""
        return bool(self.board.header["listened"][0])

    def tick(self) -> None:
        st, p, w = self.state, self.params, self.writer
        settings = (p["ZN_RATE"], p["ZN_RANGE"], p["ZN_STALE"])
        if settings != self._settings:
            w.settings(*settings)
            self._settings = settings
        k = round(st.t / w.step) - 1 if w.step > 0 else 0     # the wake-up just integrated began at k * step
        self.refused += query(self.board, st.sysid, st.pos_ned, st.t, settings[1], settings[2], self.nbrs,
                              self.lockstep, k, w.step)
        self._sample += 1
        # one neighbour's age per read, each in turn: over many reads, a sample of publish-to-read ages
        w.slot["nbr_age"] = self.nbrs.age[self._sample % self.nbrs.n] if self.nbrs.n else 0.0
        self.set_neighbours(st.sysid, self.nbrs)
        h = self.board.header[0]
        st.zn_connected = bool(h["connected"]) and time.monotonic() - h["session_wall"] < 2.0
        st.zn_neighbours = self.nbrs.n
        st.zn_heard = int(h["heard"])
        st.zn_dropped = int(h["dropped"]) + self.refused
        if self.say is not None and w.impostors > self._impostors_told and st.t - self._told_t >= IMPOSTOR_NOTE_S:
            self.say(f"Zenoh: another publisher uses sysid {st.sysid}")
            self._impostors_told, self._told_t = w.impostors, st.t
