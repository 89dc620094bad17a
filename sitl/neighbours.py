"""Neighbour data on the Zenoh plane: keys, wire formats, spatial cells and the neighbour table.

Pure code (no sessions): `sitl.zenoh_plane` moves the bytes, this module says what they mean.

Keys, for a swarm named S (design.md, "Zenoh"):

    quadswarm/S/agents/<sysid>/state      JSON for observers (the contract), every agent, ZN_RATE Hz
    quadswarm/S/agents/<sysid>            liveliness token while the agent lives
    quadswarm/S/cells/<i>/<j>/<sysid>     the same state, packed, in the agent's spatial cell

Cells: the north-east plane is cut into squares of side C = D / 2 (D: the sensing range,
ZN_RANGE), cell (i, j) = (floor(n / C), floor(e / C)); altitude is not cut (a formation is
mostly flat). An agent publishes into its own cell and subscribes to every cell that meets the
square of half-width D + h around the point where it last subscribed (h = D / 4), and subscribes
again once it has moved more than h from there. So every vehicle within D is always heard, and
what is heard beyond D is bounded by that square: an agent's traffic grows with the density of
vehicles around it, never with the size of the swarm.

The packed cell format (little-endian, `CELL_FORMAT`, 52 bytes): version u8, flags u8 (bit 0
armed), sysid u16, t f64 (swarm sim s), pos_ned 3 x f64 (m, swarm frame), vel_ned 3 x f32 (m/s),
yaw f32 (rad). Anything else on a cell key (wrong size, version, a sysid other than the key's,
a value not finite or out of range) is refused with a reason, which the plane counts. The JSON
state is checked the same way where an agent reads one (`unpack_state_json`: 'size', 'json',
'type', 'value', 'sysid').

Who owns a sysid: the Zenoh session that publishes it, as the samples' source info says (every
cell sample carries its publisher's id). A neighbour's entry is bound to the session it was first
heard from; while that entry is fresh (heard within ZN_STALE), samples for the same sysid from
another session are refused ('impostor'); once it goes stale or its token goes, the next session
heard takes the sysid. Samples without source info are refused ('source'). This stops a second
publisher of a live vehicle's key (a duplicated --sysid, a replayed log) from moving that vehicle
in its neighbours' tables; it does not stop one that forges the source info too: keeping such
a client off the router is mutual TLS's job (README, "Mutual TLS").
"""
from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import dataclass

CELL_FORMAT = struct.Struct("<BBHd3d3ff")
CELL_VERSION = 1
STATE_VERSION = 1
POS_LIMIT_M = 100_000.0
VEL_LIMIT_MS = 200.0
MAX_SYSID = 250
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


def cell_key(swarm: str, cell: tuple[int, int], sysid: int) -> str:
    return f"quadswarm/{swarm}/cells/{cell[0]}/{cell[1]}/{sysid}"


def cell_expr(swarm: str, cell: tuple[int, int]) -> str:
    return f"quadswarm/{swarm}/cells/{cell[0]}/{cell[1]}/*"


def own_cells_expr(swarm: str, sysid: int) -> str:
    """Every cell key naming `sysid`: where only that vehicle may publish."""
    return f"quadswarm/{swarm}/cells/*/*/{sysid}"


def sysid_of(key: str) -> int | None:
    """The sysid a cell or token key names (its last chunk), None if it names none."""
    chunk = key.rsplit("/", 1)[-1]
    return int(chunk) if chunk.isdigit() and 1 <= int(chunk) <= MAX_SYSID else None


# ---- cells -------------------------------------------------------------------------------
def cell_size(sensing_range: float) -> float:
    """C = D / 2 (m)."""
    return 0.5 * sensing_range


def cell_of(pos_ned, size: float) -> tuple[int, int]:
    return math.floor(pos_ned[0] / size), math.floor(pos_ned[1] / size)


def cells_around(pos_ned, reach: float, size: float) -> set[tuple[int, int]]:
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


def pack_cell(sysid: int, t: float, pos_ned, vel_ned, yaw: float, armed: bool) -> bytes:
    return CELL_FORMAT.pack(CELL_VERSION, 1 if armed else 0, sysid, t, *pos_ned, *vel_ned, yaw)


def unpack_cell(payload: bytes, key_sysid: int | None) -> NeighbourState:
    """Decode a cell message; raises BadMessage('size' | 'version' | 'sysid' | 'value')."""
    if len(payload) != CELL_FORMAT.size:
        raise BadMessage("size")
    ver, flags, sysid, t, n, e, d, vn, ve, vd, yaw = CELL_FORMAT.unpack(payload)
    if ver != CELL_VERSION:
        raise BadMessage("version")
    if key_sysid is None or sysid != key_sysid:
        raise BadMessage("sysid")
    vals = (t, n, e, d, vn, ve, vd, yaw)
    if not all(math.isfinite(v) for v in vals) or max(abs(n), abs(e), abs(d)) > POS_LIMIT_M \
            or max(abs(vn), abs(ve), abs(vd)) > VEL_LIMIT_MS or t < 0:
        raise BadMessage("value")
    return NeighbourState(sysid, t, (n, e, d), (vn, ve, vd), yaw, bool(flags & 1))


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
    if not all(math.isfinite(x) for x in (t, yaw, *pos, *vel)) or max(map(abs, pos)) > POS_LIMIT_M \
            or max(map(abs, vel)) > VEL_LIMIT_MS or t < 0:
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
