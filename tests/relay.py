"""A lossy, slow UDP relay between a ground station and N agents, for tests (no netem on this kernel).

    with LossyRelay(agent_base=15000, count=4, loss=0.2, delay_s=(0.05, 0.15), speedup=5, seed=1) as relay:
        # point the service at relay.base_port instead of 15000

Vehicle K's front port is relay.base_port + K - 1 (a fresh free block); what arrives there goes
out of a socket of its own to the agent at agent_base + K - 1, so the agent answers that socket,
and its answers go back from the front port to whoever last sent to it. In each direction every
datagram is dropped with probability `loss`, and the rest are held for a delay drawn uniformly in
`delay_s` and sent in due order, so datagrams overtake each other (reordering) whenever the draws
differ by more than the gap between them.

`delay_s` is in SIM seconds: the agents fly `speedup` times faster than the wall clock, so the relay
holds each datagram delay / speedup wall seconds, and a 100 ms delay is 100 ms of the vehicles'
time whatever the speedup. One thread, one seeded random.Random: a run is repeatable in what is
dropped and how long each datagram waits, though not in the wall-clock interleaving.
"""
from __future__ import annotations

import heapq
import itertools
import random
import select
import socket
import threading
import time
from dataclasses import dataclass

from quadswarm.ports import free_port_block


@dataclass
class Counts:
    """Datagrams per direction (up: ground station -> agents, down: agents -> ground station)."""

    up_in: int = 0
    up_dropped: int = 0
    down_in: int = 0
    down_dropped: int = 0
    reordered: int = 0       # datagrams sent after a later one of the same stream (vehicle, direction)


class LossyRelay:
    """The relay of the module docstring; `start()`/`stop()` or a `with` block."""

    def __init__(self, agent_base: int, count: int, loss: float = 0.2, delay_s=(0.05, 0.15), speedup: float = 1.0,
                 seed: int = 1, host: str = "127.0.0.1"):
        if not 0 <= loss < 1 or not 0 <= delay_s[0] <= delay_s[1] or speedup <= 0:
            raise ValueError("loss in [0, 1), 0 <= min delay <= max delay, speedup > 0")
        self.loss, self.delay_s, self.speedup = loss, tuple(delay_s), speedup
        self.rng = random.Random(seed)
        self.counts = Counts()
        self.base_port = free_port_block(count)
        self._front, self._back = [], []
        self._agent = [(host, agent_base + k) for k in range(count)]
        self._gcs = [None] * count          # the ground station's address, per front port, once heard
        for k in range(count):
            f = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            f.bind((host, self.base_port + k))
            b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            b.bind((host, 0))
            self._front.append(f)
            self._back.append(b)
        self._role = {s.fileno(): ("up", k) for k, s in enumerate(self._front)}
        self._role.update({s.fileno(): ("down", k) for k, s in enumerate(self._back)})
        self._queue: list = []               # (wall s due, arrival number, stream, socket, address, bytes)
        self._arrival = itertools.count()
        self._last_sent = {}                 # stream (direction, k) -> arrival number of its latest datagram sent
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)

    def start(self) -> "LossyRelay":
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)
        for s in self._front + self._back:
            s.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _hold(self, stream, sock, addr, data: bytes, dropped_attr: str):
        if self.rng.random() < self.loss:
            setattr(self.counts, dropped_attr, getattr(self.counts, dropped_attr) + 1)
            return
        wall_delay = self.rng.uniform(*self.delay_s) / self.speedup
        heapq.heappush(self._queue, (time.monotonic() + wall_delay, next(self._arrival), stream, sock, addr, data))

    def _receive(self, fileno: int):
        direction, k = self._role[fileno]
        sock = self._front[k] if direction == "up" else self._back[k]
        try:
            data, src = sock.recvfrom(65536)
        except OSError:              # an ICMP port-unreachable from an agent not yet listening
            return
        if direction == "up":
            self.counts.up_in += 1
            self._gcs[k] = src
            self._hold(("up", k), self._back[k], self._agent[k], data, "up_dropped")
        elif self._gcs[k] is not None:
            self.counts.down_in += 1
            self._hold(("down", k), self._front[k], self._gcs[k], data, "down_dropped")

    def _send_due(self):
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            _, n, stream, sock, addr, data = heapq.heappop(self._queue)
            if n < self._last_sent.get(stream, -1):
                self.counts.reordered += 1
            self._last_sent[stream] = max(self._last_sent.get(stream, -1), n)
            try:
                sock.sendto(data, addr)
            except OSError:
                pass                 # the peer is gone; a real link would lose it too

    def _run(self):
        socks = self._front + self._back
        while not self._stop.is_set():
            timeout = 0.05 if not self._queue else max(0.0, min(0.05, self._queue[0][0] - time.monotonic()))
            try:
                readable, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):
                return
            for s in readable:
                self._receive(s.fileno())
            self._send_due()
