"""Hosts for tests as Linux network namespaces joined by veth pairs (root only).

    with Hosts(["h1", "h2"], links=[("root", "h1"), ("root", "h2"), ("h1", "h2")]) as net:
        a = net.addr("h1", "root")          # h1's address on its link to the root namespace
        proc = net.popen("h1", ["python", ...])
        ...

Each run gets its own names (namespaces `qs<tag><host>`, veths `qs<tag><n>a/b`) and its own
10.77.X.0/24 subnets (X not used by any address the root namespace holds, chosen under a lock
file), so parallel runs on one machine do not clash. On exit every process started with
`popen` (and anything else left inside the namespaces) is stopped by PID, the namespaces are
deleted and every veth end left in the root namespace is removed, even when the body failed.
`skip_reason()` says why the machine cannot do this (not root, no `ip`), or None.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import random
import shutil
import signal
import subprocess
import time

LOCK = "/tmp/quadswarm-netns.lock"


def skip_reason() -> str | None:
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "the 'ip' command (iproute2) is not installed"
    probe = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"'ip netns' does not work here: {probe.stderr.strip()}"
    return None


def ip(*args: str, ns: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    argv = ["ip", *(["-n", ns] if ns else []), *args]
    out = subprocess.run(argv, capture_output=True, text=True)
    if check and out.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: {out.stderr.strip()}")
    return out


def namespaces() -> set[str]:
    out = ip("netns", "list", check=False).stdout
    return {line.split()[0] for line in out.splitlines() if line.strip()}


class Hosts:
    """Namespaces named by `hosts` ("root" is the test's own namespace) and one veth pair per link."""

    def __init__(self, hosts, links):
        self.tag = f"{random.randrange(16 ** 4):04x}"
        self.ns = {h: f"qs{self.tag}{h}" for h in hosts}
        self.links = [tuple(link) for link in links]
        self._addrs: dict[tuple[str, str], str] = {}      # (host, peer host) -> address
        self._veths_root: list[str] = []
        self.procs: list[subprocess.Popen] = []

    # ---- set-up and tear-down ---------------------------------------------------------
    def __enter__(self) -> Hosts:
        try:
            with open(LOCK, "a+") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                self._build()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _free_subnets(self, n: int) -> list[int]:
        used = set()
        for line in ip("-o", "-4", "addr").stdout.splitlines():
            parts = line.split()
            addr = parts[parts.index("inet") + 1] if "inet" in parts else ""
            if addr.startswith("10.77."):
                used.add(int(addr.split(".")[2]))
        free = [x for x in range(256) if x not in used]
        random.shuffle(free)
        if len(free) < n:
            raise RuntimeError("no free 10.77.X.0/24 subnet left")
        return free[:n]

    def _build(self) -> None:
        for h, name in self.ns.items():
            ip("netns", "add", name)
            ip("link", "set", "lo", "up", ns=name)
        for n, ((a, b), x) in enumerate(zip(self.links, self._free_subnets(len(self.links)))):
            ends = {a: f"qs{self.tag}{n}a", b: f"qs{self.tag}{n}b"}
            ip("link", "add", ends[a], "type", "veth", "peer", "name", ends[b])
            for side, addr in ((a, f"10.77.{x}.1"), (b, f"10.77.{x}.2")):
                if side == "root":
                    self._veths_root.append(ends[side])
                else:
                    ip("link", "set", ends[side], "netns", self.ns[side])
                ns = None if side == "root" else self.ns[side]
                ip("addr", "add", f"{addr}/24", "dev", ends[side], ns=ns)
                ip("link", "set", ends[side], "up", ns=ns)
            self._addrs[(a, b)] = f"10.77.{x}.1"
            self._addrs[(b, a)] = f"10.77.{x}.2"

    def close(self) -> None:
        for p in self.procs:
            with contextlib.suppress(ProcessLookupError):
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 10
        for p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        for name in self.ns.values():
            if name not in namespaces():
                continue
            # anything still inside was started by this test (a forked agent, a router): end it by PID
            for pid in ip("netns", "pids", name, check=False).stdout.split():
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            for _ in range(50):
                if not ip("netns", "pids", name, check=False).stdout.split():
                    break
                time.sleep(0.05)
            ip("netns", "del", name, check=False)
        for dev in self._veths_root:            # gone with its peer's namespace; make sure
            if ip("link", "show", dev, check=False).returncode == 0:
                ip("link", "del", dev, check=False)

    # ---- use --------------------------------------------------------------------------
    def addr(self, host: str, peer: str) -> str:
        """host's address on its link to peer."""
        return self._addrs[(host, peer)]

    def cmd(self, host: str, argv: list[str]) -> list[str]:
        return list(argv) if host == "root" else ["ip", "netns", "exec", self.ns[host], *argv]

    def popen(self, host: str, argv: list[str], **kw) -> subprocess.Popen:
        """Start argv inside host (`ip netns exec` execs it: the PID is the command's); stopped on exit."""
        kw.setdefault("stdin", subprocess.DEVNULL)
        p = subprocess.Popen(self.cmd(host, argv), **kw)
        self.procs.append(p)
        return p

    def leftovers(self) -> list[str]:
        """Namespaces and root-side veths of this run that still exist (empty after close)."""
        left = sorted(set(self.ns.values()) & namespaces())
        left += [d for d in self._veths_root if ip("link", "show", d, check=False).returncode == 0]
        return left
