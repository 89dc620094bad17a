"""Hostile MAVLink for a flying agent: a seeded generator of mixed datagrams, and a sender that paces them.

Used by `tests/test_fuzz.py` (5 000 datagrams, in CI) and `tests/bench_fuzz.py` (100 000, `make bench`).
Every datagram has a kind:

    random       random bytes (1-300)                                          -> counted as a bad packet
    truncated    a valid frame (pymavlink-built, one that would act) cut short -> counted
    corrupt      the same with 1-3 bits flipped (CRC-16/X.25 catches every 1-3 bit error) -> counted
    poison       a well-formed message of a type the agent handles, addressed to it, with NaN, inf or
                 absurd values in the fields it uses (refused with COMMAND_ACK / STATUSTEXT / MISSION_ACK, or
                 answered harmlessly: TIMESYNC, PING, PARAM_REQUEST_READ, HEARTBEAT)
    nan_setpoint SET_POSITION_TARGET_* whose used fields are all NaN               (refused)
    other        the valid, acting messages of `truncated`, for another sysid or another component, or
                 broadcast setpoints and SET_MODE (ignored by the addressing rules)

Only the first three are malformed: the agent's STAT_BADPKT must grow by exactly their number (the
sender never lets the agent's socket buffer overflow, see `FuzzSender`). Nothing here may move the
vehicle if the agent is right: a poison message always carries a bad value in every field it uses, and
commands that use no field at all (NAV_LAND, NAV_RETURN_TO_LAUNCH) are only ever sent to others.
"""
from __future__ import annotations

import collections
import math
import os
import random
import socket
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
GARBAGE = ("random", "truncated", "corrupt")
KINDS = (*GARBAGE, "poison", "nan_setpoint", "other")
WEIGHTS = (2, 2, 2, 3, 1, 2)
INT32_MIN, INT32_MAX = -2**31, 2**31 - 1
# finite ones lie beyond every limit the agent has (100 km, 100 m/s, 100 rad, 300 km parameter ranges)
BAD_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 3.4e38, -3.4e38, 1e7)
# commands the agent handles whose every used parameter can carry a bad value (LAND and RTL use none)
POISON_COMMANDS = (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_DO_SET_MODE,
                   M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_CONDITION_YAW, M.MAV_CMD_SET_MESSAGE_INTERVAL,
                   M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_MISSION_START,
                   M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_DO_REPOSITION)
PARAM_NAMES = (b"WPNAV_SPEED", b"FS_GCS_ENABLE", b"AVD_DIST", b"ZN_RANGE", b"INITIAL_MODE", b"DISARM_DELAY",
               b"SYSID_THISMAV", b"STAT_BADPKT", b"NO_SUCH_PARAM", b"\xff\xfe\x00\x01")
TYPE_MASKS = (0b0000_1111_1111_1000,   # position
              0b0000_1001_1111_1000,   # position + yaw (MAVSDK's 2552)
              0b0000_1111_1100_0111,   # velocity
              0b0000_1111_1100_0000,   # position + velocity
              0b0000_1110_0000_0000,   # position + velocity + acceleration + yaw
              0b0000_1110_0011_1111,   # acceleration
              0b0000_0111_1111_1111)   # yaw rate
LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                M.MAV_FRAME_BODY_OFFSET_NED, 2, 255)
GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL, 1, 255)
COMPONENT_ADDRESSED = (0, 1, 2, 3, 4, 5, 6, 8, 10)    # the choices of Fuzzer.acting that name a component
BROADCAST_IGNORED = (0, 1, 2, 7)                      # ... that ArduCopter takes only addressed to it (no broadcast)
UNKNOWN_COMMANDS = tuple(range(1000, 65536, 97))      # no MAV_CMD the agent handles


class Fuzzer:
    """Datagrams for the agent with sysid `target`, reproducible from `seed`; `counts` tallies kinds.

    hover_ned: where the vehicle holds (m, swarm NED); the sane parts of messages point near it or
    far from it, so any that slipped through would show as motion."""

    def __init__(self, target: int, seed: int = 0, hover_ned=(0.0, 0.0, -3.0), src=(254, 190)):
        self.target = target
        self.rng = random.Random(seed)
        self.hover = hover_ned
        self.mav = M.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
        self.counts: collections.Counter = collections.Counter()

    # ---- helpers
    def bad(self) -> float:
        return self.rng.choice(BAD_FLOATS)

    def bad_int32(self) -> int:
        return self.rng.choice((INT32_MIN, INT32_MAX, INT32_MAX - 1, 2**30))

    def pack(self, msg) -> bytes:
        return msg.pack(self.mav)

    def other_target(self) -> tuple[int, int]:
        """Another system, our system with another component, or broadcast (for what ignores broadcasts)."""
        r = self.rng
        x = r.random()
        if x < 0.6:
            return r.choice([s for s in range(1, 256) if s != self.target]), 1
        if x < 0.85:
            return self.target, r.randint(2, 255)
        return 0, 0

    # ---- the message sets
    def acting(self, ts: int, tc: int) -> bytes:
        """A valid message that would change what the vehicle does, if it were for it. For our own
        system (another component) only the component-addressed ones: SET_MODE names no component
        and REQUEST_DATA_STREAM is for any component of the system; broadcast, only setpoints and SET_MODE."""
        r, e = self.rng, self.mav
        n, east, d = self.hover
        if ts == 0:
            choice = r.choice(BROADCAST_IGNORED)
        elif ts == self.target and tc != 1:
            choice = r.choice(COMPONENT_ADDRESSED)
        else:
            choice = r.randrange(11)
        if choice == 0:
            m = e.set_position_target_local_ned_encode(0, ts, tc, M.MAV_FRAME_LOCAL_NED, TYPE_MASKS[0],
                                                       n + 20, east - 20, d - 5, 0, 0, 0, 0, 0, 0, 0, 0)
        elif choice == 1:
            m = e.set_position_target_local_ned_encode(0, ts, tc, M.MAV_FRAME_LOCAL_NED, TYPE_MASKS[2],
                                                       0, 0, 0, 4, -4, 1, 0, 0, 0, 0, 0)
        elif choice == 2:
            m = e.set_position_target_global_int_encode(0, ts, tc, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                        TYPE_MASKS[0], 473_980_000, 85_460_000, 10,
                                                        0, 0, 0, 0, 0, 0, 0, 0)
        elif choice == 3:
            cmd = r.choice((M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
            m = e.command_long_encode(ts, tc, cmd, 0, 0, 0, 0, 0, 0, 0, 0)
        elif choice == 4:
            m = e.command_long_encode(ts, tc, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
        elif choice == 5:
            m = e.command_long_encode(ts, tc, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                      r.choice((6, 9, 17, 5)), 0, 0, 0, 0, 0)
        elif choice == 6:
            m = e.command_int_encode(ts, tc, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                     -1, 1, 0, math.nan, 473_980_000, 85_460_000, 10)
        elif choice == 7:
            m = e.set_mode_encode(ts, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)
        elif choice == 8:
            m = e.param_set_encode(ts, tc, r.choice((b"WPNAV_SPEED", b"AVD_DIST", b"FS_GCS_ENABLE")), 1.0,
                                   M.MAV_PARAM_TYPE_REAL32)
        elif choice == 9:
            m = e.request_data_stream_encode(ts, tc, M.MAV_DATA_STREAM_ALL, 0, 0)    # stop every stream
        else:
            m = e.mission_clear_all_encode(ts, tc, M.MAV_MISSION_TYPE_MISSION)
        return self.pack(m)

    def poison(self) -> bytes:
        """A message of a type the agent handles, for it, with every used field bad."""
        r, e, ts, tc = self.rng, self.mav, self.target, 1
        b = self.bad
        choice = r.randrange(15)
        if choice in (0, 1):
            cmd = r.choice(POISON_COMMANDS if choice == 0 else UNKNOWN_COMMANDS)
            m = e.command_long_encode(ts, tc, cmd, r.randrange(256), b(), b(), b(), b(), b(), b(), b())
        elif choice == 2:
            m = e.command_int_encode(ts, tc, r.choice(GLOBAL_FRAMES), r.choice(POISON_COMMANDS), 0, 0,
                                     b(), b(), b(), b(), self.bad_int32(), self.bad_int32(), b())
        elif choice in (3, 4):
            return self.setpoint(all_bad=False)
        elif choice == 5:
            m = e.set_attitude_target_encode(0, ts, tc, 0, [b(), b(), b(), b()], b(), b(), b(), b())
        elif choice == 6:
            m = e.param_set_encode(ts, tc, r.choice(PARAM_NAMES), b(), r.randrange(11))
        elif choice == 7:
            m = e.param_request_read_encode(ts, tc, r.choice(PARAM_NAMES), r.choice((-1, 30000, 32767)))
        elif choice == 8:
            m = e.mission_count_encode(ts, tc, r.randint(721, 65535), r.choice((0, 1, 2, 255)))
        elif choice == 9:
            m = e.mission_item_int_encode(ts, tc, r.randrange(65536), r.choice(GLOBAL_FRAMES),
                                          r.choice((M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, 65000)), 0, 1,
                                          b(), b(), b(), b(), self.bad_int32(), self.bad_int32(), b(), 0)
        elif choice == 10:
            seq = r.choice((65535, 720, 30000))
            m = r.choice((e.mission_set_current_encode(ts, tc, seq), e.mission_request_int_encode(ts, tc, seq, 0)))
        elif choice == 11:
            # no custom-mode flag but LAND's number, or the flag with a mode ArduCopter does not have
            m = r.choice((e.set_mode_encode(ts, 0, 9),
                          e.set_mode_encode(ts, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, r.randint(1000, 2**32 - 1))))
        elif choice == 12:
            m = e.file_transfer_protocol_encode(0, ts, tc, [r.randrange(256) for _ in range(251)])
        elif choice == 13:
            m = r.choice((e.timesync_encode(r.choice((0, -1, 2**63 - 1)), r.choice((-2**63, 2**63 - 1, 1))),
                          e.ping_encode(r.choice((0, 2**64 - 1)), 2**32 - 1, 0, 0)))
        else:
            m = e.heartbeat_encode(r.randrange(256), r.randrange(256), r.randrange(256), 2**32 - 1,
                                   r.randrange(256))
        return self.pack(m)

    def setpoint(self, all_bad: bool) -> bytes:
        """SET_POSITION_TARGET_*: used fields all NaN (all_bad) or sane with at least one bad."""
        r, e, ts = self.rng, self.mav, self.target
        mask = r.choice(TYPE_MASKS)
        n, east, d = self.hover
        fields = [n, east, d, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # x y z vx vy vz afx afy afz yaw rate
        used = [i for i, bit in enumerate((1, 2, 4, 8, 16, 32, 64, 128, 256, 1024, 2048)) if not mask & bit]
        bad = used if all_bad else r.sample(used, r.randint(1, len(used)))
        for i in bad:
            fields[i] = math.nan if all_bad else self.bad()
        if r.random() < 0.5:
            return self.pack(e.set_position_target_local_ned_encode(0, ts, 1, r.choice(LOCAL_FRAMES[:4]), mask,
                                                                    *fields))
        # global: the position is lat/lon (int32, 1e-7 deg) and alt; a bad x, y or z spoils one of them
        lat, lon, alt = 473_977_420, 85_455_940, -d
        if min(bad) <= 2:
            if not all_bad and r.random() < 0.3:       # an int32 lat/lon beyond +-90/180 deg
                lat, lon = self.bad_int32(), self.bad_int32()
            else:
                alt = math.nan if all_bad else self.bad()
        return self.pack(e.set_position_target_global_int_encode(0, ts, 1, r.choice(GLOBAL_FRAMES[:3]), mask,
                                                                 lat, lon, alt, *fields[3:]))

    # ---- one datagram
    def datagram(self) -> tuple[str, bytes]:
        r = self.rng
        kind = r.choices(KINDS, WEIGHTS)[0]
        self.counts[kind] += 1
        if kind == "random":
            return kind, r.randbytes(r.randint(1, 300))
        if kind == "truncated":
            frame = self.acting(self.target, 1)
            return kind, frame[:r.randint(1, len(frame) - 1)]
        if kind == "corrupt":
            frame = bytearray(self.acting(self.target, 1))
            for bit in r.sample(range(len(frame) * 8), r.randint(1, 3)):
                frame[bit // 8] ^= 1 << (bit % 8)
            return kind, bytes(frame)
        if kind == "poison":
            return kind, self.poison()
        if kind == "nan_setpoint":
            return kind, self.setpoint(all_bad=True)
        return kind, self.acting(*self.other_target())

    @property
    def garbage(self) -> int:
        """Malformed datagrams generated so far."""
        return sum(self.counts[k] for k in GARBAGE)


class FuzzSender:
    """Sends a Fuzzer's datagrams to one agent port from one socket, in chunks, each chunk closed by a
    PING whose answer proves the agent has read everything before it (one socket, datagrams in order):
    so the agent's receive buffer never overflows and every datagram is seen. `on_chunk()` runs after
    each answered chunk (a test samples the vehicle's position there)."""

    def __init__(self, fuzzer: Fuzzer, port: int, chunk: int = 100, host: str = "127.0.0.1"):
        self.fuzzer, self.chunk = fuzzer, chunk
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.settimeout(0.2)
        self.dest = (host, port)
        self._rx = M.MAVLink(None)
        self._rx.robust_parsing = True
        self._ping_seq = 0
        self.sent = 0

    def barrier(self, timeout: float = 10.0) -> None:
        """A PING request; returns once the agent has answered it."""
        self._ping_seq += 1
        seq, e = self._ping_seq, self.fuzzer.mav
        self.sock.sendto(e.ping_encode(seq, seq, 0, 0).pack(e), self.dest)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                continue
            for m in self._rx.parse_buffer(data) or []:
                if m.get_type() == "PING" and m.seq == seq and m.target_system == e.srcSystem:
                    return
        raise AssertionError(f"the agent did not answer PING {seq} within {timeout} s")

    def send(self, count: int, on_chunk=None) -> None:
        self.barrier()
        while count > 0:
            n = min(self.chunk, count)
            for _ in range(n):
                self.sock.sendto(self.fuzzer.datagram()[1], self.dest)
            self.sent += n
            count -= n
            self.barrier()
            if on_chunk is not None:
                on_chunk()

    def close(self) -> None:
        self.sock.close()
