"""`quadswarm gcs` (the formation service) as a process against a `Swarm`, for a test.

    svc = FormationService(swarm, ["--shape", "line", "--path", "0,0,-2;2,0,-2"])
    assert svc.wait(timeout=120) == 0          # it ends by itself at the path's end (or --duration)
    cols = svc.record()                        # the run's --record CSV, column name -> numpy array

It is given the swarm's ports (``--count N --base-port P``), ``--speedup-hint``, ``--lockstep BOARD``
for a Swarm(service_lockstep=True), and a ``--record`` CSV in the swarm's workdir; its stdout and
stderr go to files there too (a pipe nobody reads would stall it). `stop` sends SIGINT, as Ctrl-C:
the service prints its tables and exits.
"""
from __future__ import annotations

import itertools
import math
import signal
import subprocess
import sys

STOP_TIMEOUT_S = 30.0
_counter = itertools.count(1)


class FormationService:
    def __init__(self, swarm, flags=(), record: bool = True):
        n = next(_counter)
        self.record_path = swarm.path(f"gcs{n}.csv") if record else None
        self.stdout_path, self.stderr_path = swarm.path(f"gcs{n}.out"), swarm.path(f"gcs{n}.err")
        hint = f"{swarm.speedup:g}" if math.isfinite(swarm.speedup) else "100"
        self.cmd = [sys.executable, "-m", "quadswarm", "gcs", "--count", str(len(swarm)), "--base-port",
                    str(swarm.base_port), "--speedup-hint", hint,
                    *(["--record", self.record_path] if record else []),
                    *(["--signing-key", swarm.signing_key_file] if swarm.signing_key_file else []),
                    *(["--lockstep", swarm.board.path] if swarm.service_lockstep else []),
                    *map(str, flags)]
        with open(self.stdout_path, "w") as out, open(self.stderr_path, "w") as err:
            self.proc = subprocess.Popen(self.cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=err)

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float) -> int:
        """Its exit code once it ends by itself; TimeoutError (it keeps running) after timeout wall s."""
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"the formation service did not end within {timeout:g} s: {self.stderr[-800:]}") from None

    def stop(self) -> int:
        """SIGINT (it reports and exits), then SIGKILL if it does not; its exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode

    @property
    def stdout(self) -> str:
        with open(self.stdout_path, encoding="utf-8", errors="replace") as f:
            return f.read()

    @property
    def stderr(self) -> str:
        with open(self.stderr_path, encoding="utf-8", errors="replace") as f:
            return f.read()

    def record(self) -> dict:
        """The --record CSV as columns (quadswarm.gcs.record.read_csv)."""
        from quadswarm.gcs.record import read_csv
        return read_csv(self.record_path)

    def report(self) -> str:
        state = "running" if self.running else f"exit code {self.proc.returncode}"
        tail = self.stderr[-600:].strip()
        return "\n".join([f"formation service ({state}): {' '.join(self.cmd[2:])}",
                          f"  record: {self.record_path}", f"  stdout: {self.stdout_path}"]
                         + ([f"  stderr (last lines):\n{tail}"] if tail else []))
