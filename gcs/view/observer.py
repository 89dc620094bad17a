"""`quadswarm gcs --view [HOST:]PORT`: the live view, an observer of the service loop.

Each pass of the loop hands the view its snapshot (`tick`: one assignment, the whole per-pass cost);
a thread of the view's own turns the latest one into a frame (gcs.view.frame_json) VIEW_HZ times a wall
second and gives it to the server (gcs.view.server), so the JSON is built at the view's rate, never
per pass, and the page updates at that rate even while the loop is busy. Everything it reads is
frozen or replaced whole by the loop (the snapshot, the Formation, the record's ticks), so the view
needs no lock with the service.
"""
from __future__ import annotations

import enum
import json
import sys
import threading
import time

from quadswarm.dialect import COPTER_MODE_NAMES

from ..fleet import DEFAULT_LINK_TIMEOUT_S as LINK_TIMEOUT_S
from ..observer import Observer
from .frame_json import live_frame
from .server import ViewServer

# frames a wall second: the page must update at 10 Hz or more, and on a loaded machine (load 20 on
# 2 cores) 12.5 Hz arrived as 9.5 Hz
VIEW_HZ = 15.0


class ViewKind(enum.StrEnum):
    """What the page shows (meta.json's "kind")."""
    LIVE = "live"             # a running service's passes
    REPLAY = "replay"         # a record CSV


def meta(kind: ViewKind, source: str = "") -> dict:
    """The page's /meta.json: its ViewKind, what it shows, and the mode names."""
    return {"kind": kind, "source": source, "rate_hz": VIEW_HZ, "link_timeout_s": LINK_TIMEOUT_S,
            "modes": {str(k): v for k, v in COPTER_MODE_NAMES.items()}}


class LiveView(Observer):
    """Serves the page on `address` (host, port) from now on, `rate` frames a wall second once the
    formation has started. OSError if the address cannot be bound. Says where it listens on `out`."""

    def __init__(self, address: tuple[str, int], rate: float = VIEW_HZ, out=None):
        self.server = ViewServer(*address, meta(ViewKind.LIVE))
        self.period = 1.0 / rate
        self.frames_built = 0
        self._latest = None                  # (snapshot, service) of the last pass
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="view-frames", daemon=True)
        self._thread.start()
        print(f"live view on {self.server.url}", file=out if out is not None else sys.stdout, flush=True)

    def tick(self, t: float, fleet, svc):
        self._latest = (fleet, svc)

    def _run(self):
        built_for, text = None, ""
        due = time.monotonic()
        while not self._stop.wait(max(0.0, due - time.monotonic())):
            due = max(due + self.period, time.monotonic() - self.period)
            latest = self._latest
            if latest is None:
                continue
            if latest[0] is not built_for:   # a new pass since the last frame (else the same frame again)
                built_for = latest[0]
                text = json.dumps(live_frame(*latest), separators=(",", ":"))
                self.frames_built += 1
            self.server.publish(text)

    def finish(self, svc):
        self._stop.set()
        self._thread.join(5)
        self.server.close()
