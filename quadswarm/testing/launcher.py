"""The client of the fork server (`forkserver`), in the test process: requests, replies, children's ends.

`shared()` is the process's one server, started on first use (its warm-up, about a second, is
paid once per test run) and closed at exit; closing it ends every process it forked.
"""
from __future__ import annotations

import atexit
import json
import os
import signal
import subprocess
import sys
import threading

READY_TIMEOUT_S = 120.0     # a cold start compiles the kernel (numba) when its cache is empty


class LauncherError(RuntimeError):
    """The fork server failed or refused a request (the message says why)."""


class Launcher:
    """The client side: start the server, send requests, hear which children ended."""

    def __init__(self):
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "quadswarm.testing.forkserver"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, start_new_session=True, env=env)
        self.exits: dict[int, str] = {}          # pid -> how it ended
        self._replies: dict[int, dict] = {}
        self._next_id = 0
        self._cond = threading.Condition()
        self._write_lock = threading.Lock()
        self._ready = False
        self._reader = threading.Thread(target=self._read, name="quadswarm-launcher", daemon=True)
        self._reader.start()
        with self._cond:
            if not self._cond.wait_for(lambda: self._ready or self.proc.poll() is not None, READY_TIMEOUT_S):
                self.close()
                raise LauncherError(f"the fork server did not get ready within {READY_TIMEOUT_S:g} s")
        if not self._ready:
            raise LauncherError(f"the fork server exited at start ({self.proc.poll()})")

    def _read(self) -> None:
        for line in self.proc.stdout:
            try:
                doc = json.loads(line)
            except ValueError:
                continue                          # not ours (a library printing on stdout)
            with self._cond:
                if doc.get("event") == "ready":
                    self._ready = True
                elif doc.get("event") == "exit":
                    self.exits[doc["pid"]] = doc["how"]
                else:
                    self._replies[doc["id"]] = doc
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def request(self, op: str, timeout: float = 30.0, **kw) -> dict:
        with self._cond:
            self._next_id += 1
            rid = self._next_id
        try:
            with self._write_lock:
                self.proc.stdin.write(json.dumps({"id": rid, "op": op, **kw}) + "\n")
                self.proc.stdin.flush()
        except (BrokenPipeError, ValueError):
            raise LauncherError("the fork server is gone") from None
        with self._cond:
            if not self._cond.wait_for(lambda: rid in self._replies or not self.alive(), timeout):
                raise LauncherError(f"the fork server did not answer {op!r} within {timeout:g} s")
            reply = self._replies.pop(rid, None)
        if reply is None:
            raise LauncherError("the fork server is gone")
        if "error" in reply:
            raise ValueError(reply["error"])
        return reply

    def wait_exit(self, pid: int, timeout: float) -> str | None:
        """How child pid ended, once it has (None if it still runs after timeout wall s)."""
        with self._cond:
            self._cond.wait_for(lambda: pid in self.exits or not self.alive(), timeout)
            return self.exits.get(pid)

    def close(self) -> None:
        """Close the server's stdin: it kills its children and exits; a stuck one is killed with its group."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        self._reader.join(5)


_shared: Launcher | None = None
_shared_lock = threading.Lock()


def shared() -> Launcher:
    """The process's one fork server, started on first use (its warm-up is paid once per test run)."""
    global _shared
    with _shared_lock:
        if _shared is None or not _shared.alive():
            _shared = Launcher()
        return _shared


@atexit.register
def _close_shared() -> None:
    if _shared is not None:
        _shared.close()
