"""`quadswarm view RUN.csv`: a recorded run (`quadswarm gcs --record`) in the live view's page, with a time slider.

The whole run is turned into frames once (gcs.view.frame_json.replay_frames) and served as /frames.json;
the page then plays it without the server. Runs until Ctrl-C or SIGTERM.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import sys
import threading

from quadswarm.cli import Parser, usage_error

from ..record import read_csv
from .frame_json import replay_frames
from .observer import ViewKind, meta
from .server import DEFAULT_HOST, DEFAULT_PORT, ViewServer, parse_address

PROG = "quadswarm view"


def build_parser() -> Parser:
    p = Parser(prog=PROG, description="Replay a `quadswarm gcs --record` CSV in the browser, with a time slider.")
    p.add_argument("record", metavar="RUN.csv", help="the run's CSV")
    p.add_argument("--listen", default=f"{DEFAULT_HOST}:{DEFAULT_PORT}", metavar="[HOST:]PORT",
                   help="where the page is served (loopback unless HOST says otherwise; port 0: any free one)")
    return p


def load(path: str) -> list:
    """The frames of a record CSV; ValueError with a one-line reason."""
    try:
        cols = read_csv(path)
    except OSError as exc:
        raise ValueError(f"{path}: {exc.strerror or exc}") from None
    except (StopIteration, csv.Error, UnicodeDecodeError):
        raise ValueError(f"{path}: not a `quadswarm gcs --record` CSV (empty or not text)") from None
    except ValueError:
        raise ValueError(f"{path}: not a `quadswarm gcs --record` CSV (a cell is not a number)") from None
    try:
        return replay_frames(cols)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def main(argv=None) -> int:
    try:
        a = build_parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        address = parse_address(a.listen, "--listen")
        frames = load(a.record)
    except ValueError as exc:
        return usage_error(PROG, str(exc))
    try:
        server = ViewServer(*address, meta(ViewKind.REPLAY, os.path.basename(a.record)),
                            json.dumps(frames, separators=(",", ":")))
    except OSError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 1
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"replaying {a.record}: {len(frames)} frames, t {frames[0]['t']:g}..{frames[-1]['t']:g} s, "
          f"on {server.url} (Ctrl-C to stop)", flush=True)
    stop.wait()
    server.close()
    return 0
