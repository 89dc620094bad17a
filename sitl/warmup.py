"""Import and compile everything an agent touches, once, in the process that forks the agents.

spawn and the test fork server call `warm_up()` before they fork: the children inherit the
imported modules and numba's compiled code (the kernel, the board query, the avoidance), so a
vehicle starts in milliseconds instead of paying an interpreter start and a compile each. A
standalone agent joining a swarm clock calls it too, before it takes the epoch: the first
compile would otherwise put it a debt behind.
"""
from __future__ import annotations


def warm_up() -> None:
    from quadswarm.board import Board, SlotWriter

    from . import mavlink  # noqa: F401 - every MAVLink service
    from .autopilot import Autopilot
    from .avoidance import Neighbours, compile_now
    from .board_link import query
    from .barrier import Lockstep
    from .vehicle import Vehicle
    v = Vehicle(pos_ned=(0.0, 0.0, 0.0))
    ap = Autopilot(v)
    ap.arm()
    ap.takeoff(1.0)
    for _ in range(60):
        ap.update(0.02)
        v.advance(0.02)
        ap.post()
        v.vel_ned, v.power_w, v.volts, v.euler, v.rates_body  # noqa: B018 - compile the read-outs too
    board = Board(2)
    SlotWriter(board, 2, 0.04).write(0.04, (0.5, 0.0, -1.0), (0.0, 0.0, 0.0))
    Lockstep(SlotWriter(board, 1, 0.04)).ready(0.04)
    near = Neighbours(4)
    for lockstep in (False, True):
        query(board, 1, (0.0, 0.0, -1.0), 0.04, 5.0, 0.5, near, lockstep, 0, 0.04)
    compile_now()
    board.close()
