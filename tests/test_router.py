"""`quadswarm router` relays Zenoh samples between two client sessions over loopback."""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading

import zenoh


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def client(endpoint: str):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def test_router_relays_between_clients():
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "quadswarm", "router", "--listen", endpoint],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert "listening on" in proc.stdout.readline()
        got = threading.Event()
        received = []
        with client(endpoint) as a, client(endpoint) as b:
            sub = a.declare_subscriber("quadswarm/test/ping",
                                       lambda s: (received.append(s.payload.to_string()), got.set()))
            # The subscription needs a moment to reach the router: publish until it lands.
            for _ in range(100):
                b.put("quadswarm/test/ping", "hello")
                if got.wait(0.05):
                    break
            sub.undeclare()
        assert received and received[0] == "hello"
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0


def test_router_refuses_a_bad_endpoint():
    out = subprocess.run([sys.executable, "-m", "quadswarm", "router", "--listen", "nonsense"],
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "PROTO/HOST:PORT" in out.stderr
