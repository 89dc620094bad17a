"""A spawn whose board a test or bench reads (`spawn --board FILE`), the way a tool reads it."""
from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import time

from quadswarm.board import Board
from tests.agentproc import REPO, agent_cmd, free_port_block, stop_process


def ran(board) -> bool:
    """Every agent has run a step."""
    return bool((board.slots["t"] > 0).all())


def started(board) -> bool:
    """Every agent has written its slot (it may stand at sim 0, waiting for a lockstep service)."""
    return bool((board.slots["pid"] != 0).all())


@contextlib.contextmanager
def spawned(tmp_path, count, speedup, *extra, timeout=30.0, ready=ran, plane=False):
    """Yields (spawn process, its board, base port) once `ready(board)`; stops it on exit. plane: with its
    Zenoh router (on a free port) and host session, as by default; else no Zenoh."""
    path = os.path.join(str(tmp_path), "swarm.board")
    base = free_port_block(count)
    zenoh = ([f"--router=tcp/127.0.0.1:{free_port_block(1, socket.SOCK_STREAM)}", f"--swarm=b{os.getpid()}{count}"]
             if plane else ["--zenoh-connect=none", "--router=none"])
    proc = subprocess.Popen(agent_cmd("spawn", f"--count={count}", f"--speedup={speedup}", f"--base-port={base}",
                                      "--out=none", *zenoh, "--quiet", f"--board={path}", *extra),
                            cwd=REPO, stdin=subprocess.DEVNULL)
    try:
        board = _open(path, proc, timeout, ready)
        yield proc, board, base
        board.close()
    finally:
        stop_process(proc)
    assert not os.path.exists(path), "spawn left its board file behind"


def _open(path, proc, timeout, ready):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "spawn exited"
        with contextlib.suppress(FileNotFoundError, ValueError):
            board = Board.open(path)
            if ready(board):
                return board
            board.close()
        time.sleep(0.05)
    raise AssertionError("the agents never all ran")
