"""Neighbour data on the Zenoh plane: keys, wire formats, spatial cells and the neighbour table.

Pure code (no sessions): `sitl.host_session` (a spawn's one session for its host) and
`sitl.zenoh_plane` (a standalone agent's own) move the bytes, this module says what they mean.

Keys, for a swarm named S (design.md, "Zenoh and the host"):

    quadswarm/S/agents/<sysid>/state      JSON for observers (the contract), every vehicle, ZN_RATE Hz
    quadswarm/S/agents/<sysid>            liveliness token while the vehicle lives
    quadswarm/S/cells/<i>/<j>/<zid>       a batch: every vehicle of one publisher in cell (i, j), packed

Cells: the north-east plane is cut into squares of side CELL_M (7.5 m, half the default sensing
range; a swarm-wide constant, since every publisher must cut the plane the same way), cell (i, j) =
(floor(n / CELL_M), floor(e / CELL_M)); altitude is not cut (a formation is mostly flat). A publisher
(a host session, or a standalone agent) puts one batch per occupied cell per period, holding every
vehicle of its own in that cell, on a key ending in its Zenoh id; it subscribes to every cell that
meets the square of half-width D + h around each of its vehicles (D: that vehicle's ZN_RANGE, h =
D / 4 of hysteresis). So every vehicle within D is always heard, a host receives one sample per
remote cell per period rather than one per vehicle, and what is heard beyond D is bounded by that
square: traffic grows with the density of vehicles around a host's own, never with the swarm's size.

The batch format (little-endian): a header `BATCH_HEADER` (version u8 = 2, flags u8 = 0, count u16),
then `count` records `RECORD` of 52 bytes: sysid u16, flags u8 (bit 0 armed), a pad byte, t f64 (swarm
sim s), pos_ned 3 x f64 (m, swarm frame), vel_ned 3 x f32 (m/s), yaw f32 (rad). A batch of the wrong
size, version or count, or naming one sysid twice, is refused whole; a record whose sysid is out of
1..250, whose values are not finite or out of range, or that does not lie in the batch's cell, is
refused alone. Each refusal has a reason (`quadswarm.board.REASONS`), which the session counts. The
JSON state is checked the same way where a session reads one (`unpack_state_json`: 'size', 'json',
'type', 'value', 'sysid').

Who owns a sysid: the Zenoh session that publishes it, as the samples' source info says (every
batch carries its publisher's id). A neighbour's entry is bound to the session it was first heard
from; while that entry is fresh (heard within ZN_STALE), records for the same sysid from another
session are refused ('impostor'), and so is any record naming one of the receiving host's own live
vehicles; once it goes stale or its token goes, the next session heard takes the sysid. Samples
without source info are refused ('source'). This stops a second publisher of a live vehicle (a
duplicated --sysid, a second host given an overlapping --first-sysid, a replayed log) from moving
that vehicle in its neighbours' tables; it does not stop one that forges the source info too:
keeping such a client off the router is mutual TLS's job (README, "Mutual TLS").
"""
from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import dataclass

from quadswarm.board import MAX_SYSID

BATCH_HEADER = struct.Struct("<BBH")
RECORD = struct.Struct("<HBxd3d3ff")
BATCH_VERSION = 2
STATE_VERSION = 1
CELL_M = 7.5
POS_LIMIT_M = 100_000.0
VEL_LIMIT_MS = 200.0
MAX_STATE_BYTES = 1024     # a JSON state is about 200 bytes; anything much larger is refused unread
_SWARM_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def check_swarm_name(name: str) -> str:
    """A swarm name is one Zenoh key chunk: letters, digits, '_', '-', '.'; raises ValueError."""
    if not _SWARM_NAME.match(name or ""):
        raise ValueError(f"swarm name {name!r}: use 1-64 letters, digits, '_', '-' or '.'")
    return name


# ---- keys --------------------------------------------------------------------------------
def state_key(swarm: str, sysid: int) -> str:
    return f"quadswarm/{swarm}/agents/{sysid}/state"


def all_states(swarm: str) -> str:
    """The one key expression an observer subscribes to, to see every agent."""
    return f"quadswarm/{swarm}/agents/*/state"


def token_key(swarm: str, sysid: int) -> str:
    return f"quadswarm/{swarm}/agents/{sysid}"


def all_tokens(swarm: str) -> str:
    return f"quadswarm/{swarm}/agents/*"


def cell_key(swarm: str, cell: tuple[int, int], publisher: str) -> str:
    """Where `publisher` (its Zenoh id) puts its batch for cell (i, j)."""
    return f"quadswarm/{swarm}/cells/{cell[0]}/{cell[1]}/{publisher}"


def cell_expr(swarm: str, cell: tuple[int, int]) -> str:
    """Every publisher's batch for cell (i, j)."""
    return f"quadswarm/{swarm}/cells/{cell[0]}/{cell[1]}/*"


def sysid_of(key: str) -> int | None:
    """The sysid a token or state key names, None if it names none."""
    chunk = key.removesuffix("/state").rsplit("/", 1)[-1]
    return int(chunk) if chunk.isdigit() and 1 <= int(chunk) <= MAX_SYSID else None


# ---- cells -------------------------------------------------------------------------------
def cell_of(pos_ned, size: float = CELL_M) -> tuple[int, int]:
    return math.floor(pos_ned[0] / size), math.floor(pos_ned[1] / size)


def cells_around(pos_ned, reach: float, size: float = CELL_M) -> set[tuple[int, int]]:
    """Every cell meeting the square of half-width `reach` (m) around pos_ned."""
    i0, j0 = math.floor((pos_ned[0] - reach) / size), math.floor((pos_ned[1] - reach) / size)
    i1, j1 = math.floor((pos_ned[0] + reach) / size), math.floor((pos_ned[1] + reach) / size)
    return {(i, j) for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)}


# ---- wire formats ------------------------------------------------------------------------
@dataclass(frozen=True)
class NeighbourState:
    """One neighbour's published state: sim time t (s), swarm-frame NED position (m) and velocity (m/s)."""

    sysid: int
    t: float
    pos_ned: tuple[float, float, float]
    vel_ned: tuple[float, float, float]
    yaw: float
    armed: bool


class BadMessage(ValueError):
    """A neighbour message that is refused; str() is the reason counted."""


def finite_in_range(t, pos, vel) -> bool:
    """A state a neighbour may hold: every value finite, |pos| <= POS_LIMIT_M, |vel| <= VEL_LIMIT_MS, t >= 0."""
    return (all(math.isfinite(x) for x in (t, *pos, *vel)) and max(map(abs, pos)) <= POS_LIMIT_M
            and max(map(abs, vel)) <= VEL_LIMIT_MS and t >= 0)


def pack_batch(states) -> bytes:
    """One batch of NeighbourStates (1..250 of them, one cell's)."""
    out = [BATCH_HEADER.pack(BATCH_VERSION, 0, len(states))]
    out += [RECORD.pack(s.sysid, 1 if s.armed else 0, s.t, *s.pos_ned, *s.vel_ned, s.yaw) for s in states]
    return b"".join(out)


def unpack_batch(payload: bytes, cell: tuple[int, int], size: float = CELL_M):
    """Decode a batch published for `cell`: ([NeighbourState], [reason of each record refused]).
    Raises BadMessage('size' | 'version' | 'count' | 'duplicate') when the batch is refused whole."""
    if len(payload) < BATCH_HEADER.size:
        raise BadMessage("size")
    version, _flags, count = BATCH_HEADER.unpack_from(payload)
    if version != BATCH_VERSION:
        raise BadMessage("version")
    if not 1 <= count <= MAX_SYSID:
        raise BadMessage("count")
    if len(payload) != BATCH_HEADER.size + count * RECORD.size:
        raise BadMessage("size")
    states, refused, seen = [], [], set()
    for sysid, flags, t, n, e, d, vn, ve, vd, yaw in RECORD.iter_unpack(payload[BATCH_HEADER.size:]):
        if sysid in seen:
            raise BadMessage("duplicate")
        seen.add(sysid)
        if not 1 <= sysid <= MAX_SYSID:
            refused.append("sysid")
        elif not (finite_in_range(t, (n, e, d), (vn, ve, vd)) and math.isfinite(yaw)):
            refused.append("value")
        elif cell_of((n, e), size) != cell:
            refused.append("cell")
        else:
            states.append(NeighbourState(sysid, t, (n, e, d), (vn, ve, vd), yaw, bool(flags & 1)))
    return states, refused


def take_batch(payload: bytes, cell: tuple[int, int], source, t_now: float, table, own) -> tuple[int, list[str]]:
    """Hand a received batch's records to `table` (a NeighbourTable, or anything with its `heard`):
    (records taken, [reason of each refusal]). source: the publishing session's id (None: refused);
    own(sysid): whether the sysid is the receiver's own (a record naming it is an impostor's)."""
    if source is None:
        return 0, ["source"]
    try:
        states, refused = unpack_batch(payload, cell)
    except BadMessage as e:
        return 0, [str(e)]
    taken = 0
    for st in states:
        if own(st.sysid) or not table.heard(st, t_now, source):
            refused.append("impostor")
        else:
            taken += 1
    return taken, refused


def unpack_state_json(payload: bytes, key_sysid: int | None) -> NeighbourState:
    """Decode an observer state message; raises BadMessage('size' | 'json' | 'type' | 'value' | 'sysid')."""
    if len(payload) > MAX_STATE_BYTES:
        raise BadMessage("size")
    try:
        doc = json.loads(payload)
    except (ValueError, UnicodeDecodeError):
        raise BadMessage("json") from None
    try:
        sysid, t, yaw, armed = doc["sysid"], doc["t"], doc["yaw"], doc["armed"]
        pos, vel = tuple(doc["pos_ned"]), tuple(doc["vel_ned"])
        if doc["v"] != STATE_VERSION or not isinstance(doc["mode"], str) or not isinstance(armed, bool) \
                or type(sysid) is not int or len(pos) != 3 or len(vel) != 3 \
                or not all(type(x) in (int, float) for x in (t, yaw, *pos, *vel)):
            raise BadMessage("type")
    except (TypeError, KeyError):
        raise BadMessage("type") from None
    if key_sysid is None or sysid != key_sysid:
        raise BadMessage("sysid")
    try:                                  # JSON integers are unbounded: 10**400 does not fit a float
        t, yaw, pos, vel = float(t), float(yaw), tuple(map(float, pos)), tuple(map(float, vel))
    except OverflowError:
        raise BadMessage("value") from None
    if not (finite_in_range(t, pos, vel) and math.isfinite(yaw)):
        raise BadMessage("value")
    return NeighbourState(sysid, t, pos, vel, yaw, armed)


def state_json(sysid: int, t: float, pos_ned, vel_ned, yaw: float, armed: bool, mode: str) -> bytes:
    """The observer message of design.md: {"v","sysid","t","pos_ned","vel_ned","yaw","armed","mode"}."""
    return json.dumps({"v": STATE_VERSION, "sysid": sysid, "t": round(t, 6),
                       "pos_ned": [round(x, 6) for x in pos_ned], "vel_ned": [round(x, 6) for x in vel_ned],
                       "yaw": round(yaw, 6), "armed": bool(armed), "mode": mode},
                      separators=(",", ":")).encode()


# ---- the table ---------------------------------------------------------------------------
class NeighbourTable:
    """The neighbours heard recently, by sysid; ages and ranges on this agent's own sim clock.

    An entry is kept until it is older than `stale_s` (sim s since it was heard) or its
    liveliness token goes (`remove`). `near(pos, radius, t)` gives those within radius (m), each
    brought forward to t along its velocity (at most `stale_s` of extrapolation). Each entry is
    bound to its source (the publishing session's id): see "Who owns a sysid" above.
    """

    def __init__(self, own_sysid: int, stale_s: float = 0.5):
        self.own = own_sysid
        self.stale_s = stale_s
        self.entries: dict[int, tuple[float, NeighbourState]] = {}   # sysid -> (heard at, state)
        self.sources: dict[int, object] = {}                        # sysid -> the source it is bound to

    def __len__(self) -> int:
        return len(self.entries)

    def heard(self, state: NeighbourState, t_now: float, source=None) -> bool:
        """Take a neighbour's state; False (and nothing changes) if a fresh entry for its sysid is
        bound to another source."""
        sysid = state.sysid
        if sysid == self.own:
            return True
        entry = self.entries.get(sysid)
        if entry is not None and t_now - entry[0] <= self.stale_s and self.sources.get(sysid) != source:
            return False
        self.entries[sysid] = (t_now, state)
        self.sources[sysid] = source
        return True

    def remove(self, sysid: int) -> None:
        self.entries.pop(sysid, None)
        self.sources.pop(sysid, None)

    def prune(self, t_now: float) -> None:
        for sysid in [s for s, (t, _) in self.entries.items() if t_now - t > self.stale_s]:
            self.remove(sysid)

    def near(self, pos_ned, radius: float, t_now: float) -> list[tuple[int, tuple, tuple, float]]:
        """[(sysid, pos_ned now, vel_ned, range m)] of the fresh neighbours within radius, nearest first."""
        out = []
        for sysid, (t_heard, s) in self.entries.items():
            age = t_now - t_heard
            if age > self.stale_s:
                continue
            dt = max(0.0, min(age, self.stale_s))
            p = (s.pos_ned[0] + s.vel_ned[0] * dt, s.pos_ned[1] + s.vel_ned[1] * dt, s.pos_ned[2] + s.vel_ned[2] * dt)
            r = math.dist(p, pos_ned)
            if r <= radius:
                out.append((sysid, p, s.vel_ned, r))
        out.sort(key=lambda x: x[3])
        return out
