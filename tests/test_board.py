"""The host's board as the agents read it: the neighbour query over local and remote slots (pure code,
one process; the board is shared memory, written here as agents and the host session write it)."""
from __future__ import annotations

import math
import os
import time

import pytest

from quadswarm.board import REASONS, REMOTE, Board, SlotWriter
from quadswarm.sitl.avoidance import Neighbours
from quadswarm.sitl.board_link import query

pytestmark = pytest.mark.fast
STEP = 0.04


@pytest.fixture(autouse=True, scope="module")
def _compiled():
    """The query compiled before any slot is written: a cold compile takes over a second, after which
    slots written before it would read as stalled (STALL_S 1 s of wall time)."""
    board = Board(1)
    for lockstep in (False, True):
        query(board, 0, (0.0, 0.0, 0.0), 0.0, 1.0, 0.5, Neighbours(), lockstep, 0, STEP)
    board.close()


def _board(positions, first=1, vel=(0.5, 0.0, 0.0), t=7 * STEP):
    board = Board(len(positions), first=first)
    writers = {k: SlotWriter(board, k, STEP) for k in board.sysids}
    for k, pos in zip(board.sysids, positions):
        writers[k].write(t, pos, vel)
    return board, writers


def _ids(out):
    return [n[0] for n in out.as_list()]


def test_lockstep_neighbours_are_one_wake_up_back_whatever_the_others_reached():
    """In lockstep the on-board avoidance reads its neighbours at the wake-up it began: a neighbour that has
    stepped on since still shows that wake-up's state, so every run reads the same."""
    k = 7
    board, writers = _board([(0.0, 0.0, -2.0), (1.0, 0.0, -2.0), (0.0, 3.0, -2.0), (40.0, 0.0, -2.0)])
    out = Neighbours()
    assert query(board, 1, (0.0, 0.0, -2.0), (k + 1) * STEP, 5.0, 0.5, out, lockstep=True, k=k, step=STEP) == 0
    first = out.as_list()
    # nearest first, itself and the one beyond the range left out, brought forward one wake-up at 0.5 m/s
    assert [n[0] for n in first] == [2, 3]
    assert first[0][1] == pytest.approx((1.0 + 0.5 * STEP, 0.0, -2.0)) and first[0][3] == pytest.approx(1.0 + 0.5 * STEP)
    assert 1.0 > out.age[0] >= out.age[1] >= 0.0         # wall s since each slot was written: 2 before 3
    writers[2].write((k + 1) * STEP, (9.0, 9.0, -9.0), (0.0, 0.0, 0.0))      # vehicle 2 stepped on meanwhile
    query(board, 1, (0.0, 0.0, -2.0), (k + 1) * STEP, 5.0, 0.5, out, lockstep=True, k=k, step=STEP)
    assert out.as_list() == first
    board.slots["wall"][2] -= 2.0                                            # vehicle 3 stalled: out
    query(board, 1, (0.0, 0.0, -2.0), (k + 1) * STEP, 5.0, 0.5, out, lockstep=True, k=k, step=STEP)
    assert _ids(out) == [2]
    board.close()


def test_paced_neighbours_are_brought_to_the_readers_time_and_ranged_in_3d():
    board, writers = _board([(0.0, 0.0, -2.0), (0.0, 2.0, -2.0), (0.0, 0.0, -4.5)], first=11, t=1.0)
    out = Neighbours()
    query(board, 11, (0.0, 0.0, -2.0), 1.2, 3.0, 0.5, out)
    got = dict((n[0], n) for n in out.as_list())
    assert sorted(got) == [12, 13]                           # sysids of a board that starts at 11
    assert got[12][1] == pytest.approx((0.1, 2.0, -2.0))     # 0.2 s along 0.5 m/s north
    assert got[13][3] == pytest.approx(math.hypot(0.1, 2.5))
    query(board, 11, (0.0, 0.0, -2.0), 5.0, 3.0, 0.5, out)   # the reader 4 s ahead: at most ZN_STALE forward
    assert dict((n[0], n) for n in out.as_list())[12][1] == pytest.approx((0.25, 2.0, -2.0))
    writers[13].stop()                                       # spawn reaped it
    query(board, 11, (0.0, 0.0, -2.0), 1.2, 3.0, 0.5, out)
    assert _ids(out) == [12]
    board.close()


def test_remote_slots_are_neighbours_while_fresh_on_the_hosts_clock():
    board, _ = _board([(0.0, 0.0, -2.0)], t=10.0)
    r = board.remote[41:42]                                  # sysid 42, heard from another host
    r["pos_ned"], r["vel_ned"], r["heard_t"], r["state"] = (1.0, 0.0, -2.0), (0.0, 1.0, 0.0), 10.0, REMOTE
    out = Neighbours()
    query(board, 1, (0.0, 0.0, -2.0), 10.3, 5.0, 0.5, out)
    assert out.as_list() == [(42, pytest.approx((1.0, 0.3, -2.0)), (0.0, 1.0, 0.0), pytest.approx(math.hypot(1, 0.3)))]
    query(board, 1, (0.0, 0.0, -2.0), 10.6, 5.0, 0.5, out)   # older than ZN_STALE: not a neighbour
    assert out.n == 0
    board.close()


@pytest.mark.parametrize("field, value", [("pos_ned", math.nan), ("vel_ned", math.inf), ("pos_ned", 2e5),
                                          ("vel_ned", -500.0)])
def test_a_slot_that_is_not_finite_or_out_of_range_is_skipped_and_counted(field, value):
    board, _ = _board([(0.0, 0.0, -2.0), (1.0, 0.0, -2.0), (0.0, 1.0, -2.0)])
    board.slots[field][1, 0] = value
    board.slots["pos_hist" if field == "pos_ned" else "vel_hist"][1, :, 0] = value
    out = Neighbours()
    for lockstep in (False, True):
        assert query(board, 1, (0.0, 0.0, -2.0), 8 * STEP, 5.0, 0.5, out, lockstep, 7, STEP) == 1
        assert _ids(out) == [3]
    board.close()


def test_a_board_file_is_opened_by_its_layout_and_anything_else_is_refused(tmp_path):
    path = str(tmp_path / "b.board")
    board = Board(3, path, first=7)
    # made under another name and renamed into place whole: nothing else is left in the folder
    assert os.listdir(tmp_path) == ["b.board"]
    SlotWriter(board, 8, STEP).write(0.04, (1.0, 2.0, -3.0), (0, 0, 0))
    seen = Board.open(path)
    assert (seen.first, seen.count, list(seen.sysids)) == (7, 3, [7, 8, 9])
    assert tuple(seen.slot(8)["pos_ned"][0]) == (1.0, 2.0, -3.0) and seen.slot(8)["pid"][0] > 0
    assert len(seen.header["dropped_by"][0]) == len(REASONS)
    with pytest.raises(KeyError):
        seen.slot(10)
    with pytest.raises(ValueError, match="first 250, count 2"):
        Board(2, first=250)
    seen.close()
    board.close()
    junk = tmp_path / "junk"
    junk.write_bytes(b"\0" * 100_000)
    with pytest.raises(ValueError, match="not a quadswarm board"):
        Board.open(str(junk))


def test_a_stalled_agent_is_no_neighbour_and_an_expected_one_with_no_position_neither():
    board, writers = _board([(0.0, 0.0, -2.0), (1.0, 0.0, -2.0), (0.0, 1.0, -2.0)])
    board.slots["wall"][1] = time.monotonic() - 1.5
    board.expect(3)                                          # restarted: expected, pid 0, no position yet
    out = Neighbours()
    query(board, 1, (0.0, 0.0, -2.0), 8 * STEP, 5.0, 0.5, out)
    assert out.n == 0
    board.close()
