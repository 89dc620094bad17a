"""The view's web server: the page, its script, and the frames, on a thread of its own.

Routes (plain HTTP, standard library ThreadingHTTPServer, nothing fetched from elsewhere):

    /              the page (static/index.html), served from the package
    /view.js       its script (plain JS on canvas, no build step)
    /meta.json     what the page shows: "live" or "replay", the mode names, the frame rate
    /events        live: server-sent events, one `data:` line of JSON per frame (one message per update)
    /frames.json   replay: every frame of the recorded run at once

A live server keeps only the latest frame: each client gets the newest one when it is ready for it,
so a slow browser skips frames instead of queueing them, and the service never waits for a client.
"""
from __future__ import annotations

import ipaddress
import json
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
# a comment line this often keeps proxies and the browser from timing an idle stream out (wall s)
KEEPALIVE_S = 10.0
STATIC = {"/": ("index.html", "text/html; charset=utf-8"), "/index.html": ("index.html", "text/html; charset=utf-8"),
          "/view.js": ("view.js", "text/javascript; charset=utf-8")}


def parse_address(text: str, flag: str = "--view") -> tuple[str, int]:
    """'[HOST:]PORT' -> (host, port); the host is loopback unless named (IPv4, or localhost; 0.0.0.0 for
    every interface). ValueError with a one-line reason."""
    host, sep, port_s = str(text).strip().rpartition(":")
    host = host if sep else DEFAULT_HOST
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"{flag} must be [HOST:]PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"{flag}: port must be in 0..65535, got {port}")
    if host != "localhost":
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise ValueError(f"{flag}: HOST must be an IPv4 address or localhost, got {host!r}") from None
    return host, port


def _static(name: str) -> bytes:
    return resources.files("quadswarm.gcs.view").joinpath("static", name).read_bytes()


class ViewServer:
    """Serves the page on (host, port) from a daemon thread; `publish` hands it a live frame, `close` ends it.

    meta : the /meta.json object;  frames_json : replay only, the /frames.json text.
    OSError (with the address in its message) when the address cannot be bound."""

    def __init__(self, host: str, port: int, meta: dict, frames_json: str | None = None):
        self.meta_json = json.dumps(meta).encode()
        self.frames_json = frames_json.encode() if frames_json is not None else None
        self._cond = threading.Condition()
        self._seq = 0
        self._frame = b""
        self._closing = False
        handler = type("Handler", (_Handler,), {"view": self})
        try:
            self.httpd = ThreadingHTTPServer((host, port), handler)
        except OSError as exc:
            raise OSError(f"cannot serve the view on {host}:{port}: {exc.strerror or exc}") from None
        self.httpd.daemon_threads = True
        self.host, self.port = self.httpd.server_address[:2]
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="view-http", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def publish(self, frame_json: str):
        """The newest frame (JSON text); clients waiting for one are woken."""
        data = f"data: {frame_json}\n\n".encode()
        with self._cond:
            self._frame = data
            self._seq += 1
            self._cond.notify_all()

    def close(self):
        """Tell every client the run ended, stop serving, free the port."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(5)

    def next_frame(self, seen: int, timeout: float):
        """(seq, bytes) of a frame newer than `seen`, (seen, None) after `timeout`, or (None, None) when closing."""
        with self._cond:
            self._cond.wait_for(lambda: self._seq != seen or self._closing, timeout)
            if self._closing:
                return None, None
            if self._seq == seen:
                return seen, None
            return self._seq, self._frame


class _Handler(BaseHTTPRequestHandler):
    view: ViewServer
    server_version = "quadswarm-view"

    def log_message(self, format, *args):   # noqa: A002 - the base class's name; the page's requests are not news
        pass

    def _send(self, body: bytes, ctype: str, status=HTTPStatus.OK):
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self):  # noqa: N802 - http.server's name
        path = self.path.split("?", 1)[0]
        v = self.view
        if path in STATIC:
            name, ctype = STATIC[path]
            self._send(_static(name), ctype)
        elif path == "/meta.json":
            self._send(v.meta_json, "application/json")
        elif path == "/frames.json" and v.frames_json is not None:
            self._send(v.frames_json, "application/json")
        elif path == "/events" and v.frames_json is None:
            self._stream()
        else:
            self._send(b"not found\n", "text/plain", HTTPStatus.NOT_FOUND)

    def _stream(self):
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        seen = 0
        try:
            while True:
                seq, data = self.view.next_frame(seen, KEEPALIVE_S)
                if seq is None:
                    self.wfile.write(b"event: end\ndata: {}\n\n")
                    self.wfile.flush()
                    return
                self.wfile.write(data if data is not None else b": keepalive\n\n")
                self.wfile.flush()
                seen = seq
        except OSError:            # the browser went away
            return
