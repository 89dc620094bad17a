"""The swarm's UDP port defaults, and free loopback ports for the processes a run starts (demo, tests, benchmarks)."""
from __future__ import annotations

import random
import socket

# agent K (sysid K) listens on BASE_PORT + K - 1 unless told otherwise
BASE_PORT = 14560
# where a ground station listens (QGroundControl's default), and the agents' --out form of it
GCS_PORT = 14550
GCS_OUT = f"udp:127.0.0.1:{GCS_PORT}"
# the stand-in fleet's (quadswarm.testing.fakefleet), a thousand above the agents' so the two never meet
STAND_IN_BASE_PORT = 15560


def free_port_block(n: int, kind: int = socket.SOCK_DGRAM) -> int:
    """First port of n consecutive ports on 127.0.0.1 that are free right now (bind-checked).

    A random start keeps parallel runs apart; the ports are released before returning, so a
    process started next binds them (a race with an unrelated process is possible, not likely)."""
    for _ in range(200):
        base = random.randrange(20000, 60000 - n)
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, kind)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free block of ports on 127.0.0.1")
