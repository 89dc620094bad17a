"""The neighbour plane over mutual TLS: certificates made with the openssl CLI (as the README shows),
`quadswarm router --zenoh-config router.json5` on a tls/ endpoint, an agent given
`--zenoh-config client.json5`. An observer holding a certificate of the swarm's CA sees the agent;
a client without a certificate, one whose certificate another CA signed, and a plain-TCP client do not.
"""
from __future__ import annotations

import json
import shutil
import socket
import subprocess
import time
import uuid

import pytest
import zenoh

from tests.agentproc import REPO, agent_cmd, free_port_block, stop_process
from tests.zobserver import StateObserver

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="the openssl CLI is not installed")

EC = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]


def openssl(d, *args):
    subprocess.run(["openssl", *args], cwd=d, check=True, capture_output=True)


def make_ca(d, name):
    openssl(d, "req", "-x509", *EC, "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", "2",
            "-subj", f"/CN={name}", "-addext", "basicConstraints=critical,CA:TRUE",
            "-addext", "keyUsage=critical,keyCertSign,cRLSign")


def make_cert(d, name, ca, ext):
    (d / f"{name}.ext").write_text(ext)
    openssl(d, "req", *EC, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}")
    openssl(d, "x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key", "-CAcreateserial",
            "-days", "2", "-out", f"{name}.pem", "-extfile", f"{name}.ext")


@pytest.fixture
def pki(tmp_path):
    make_ca(tmp_path, "ca")
    make_cert(tmp_path, "router", "ca", "subjectAltName=DNS:localhost,IP:127.0.0.1\n"
                                        "extendedKeyUsage=serverAuth,clientAuth\n")
    make_cert(tmp_path, "client", "ca", "subjectAltName=DNS:quadswarm-client\nextendedKeyUsage=clientAuth\n")
    make_ca(tmp_path, "rogue-ca")
    make_cert(tmp_path, "rogue", "rogue-ca", "subjectAltName=DNS:rogue\nextendedKeyUsage=clientAuth\n")
    return tmp_path


def write_configs(d, port):
    """The README's two files (paths made absolute for the temp dir)."""
    (d / "router.json5").write_text(f"""{{
  mode: "router",
  listen: {{ endpoints: ["tls/127.0.0.1:{port}"] }},
  transport: {{ link: {{ tls: {{
    root_ca_certificate: "{d}/ca.pem",        // clients must present a certificate this CA signed
    listen_certificate: "{d}/router.pem",
    listen_private_key: "{d}/router.key",
    enable_mtls: true,
  }} }} }},
}}
""")
    (d / "client.json5").write_text(f"""{{
  transport: {{ link: {{ tls: {{
    root_ca_certificate: "{d}/ca.pem",        // the router's certificate must be signed by this CA ...
    verify_name_on_connect: true,             // ... for the name or address in the endpoint
    connect_certificate: "{d}/client.pem",
    connect_private_key: "{d}/client.key",
    enable_mtls: true,
  }} }} }},
}}
""")


def client_config(endpoint, file=None, tls=None):
    conf = zenoh.Config.from_file(str(file)) if file else zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    for key, value in (tls or {}).items():
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    return conf


def sees_no_state(conf, swarm, wall_s=3.0) -> str:
    """How a client that should be kept out fared: refused at open (the expected case), or opened and
    heard nothing; anything it hears fails the test."""
    try:
        obs = StateObserver(conf, swarm)
    except zenoh.ZError as e:
        return f"refused: {str(e).split(' at ')[0]}"
    try:
        time.sleep(wall_s)
        assert not obs.counts, f"an unauthenticated client heard {obs.counts}"
        return "opened, heard nothing"
    finally:
        obs.close()


def test_agent_over_mtls_seen_by_a_certified_observer_and_by_no_client_without_a_certificate(pki):
    d = pki
    port = free_port_block(1, socket.SOCK_STREAM)
    endpoint = f"tls/127.0.0.1:{port}"
    write_configs(d, port)
    swarm = f"t{uuid.uuid4().hex[:8]}"
    router = subprocess.Popen(agent_cmd("router", "--zenoh-config", str(d / "router.json5")), cwd=REPO,
                              stdout=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    agent = None
    try:
        line = router.stdout.readline()
        assert f"listening on {endpoint}" in line, line          # the file's endpoint, not the flag's default
        agent = subprocess.Popen(agent_cmd("agent", "--sysid", "7", "--start=1,2,0", "--speedup", "10",
                                           "--base-port", str(free_port_block(7)), "--out", "none", "--swarm", swarm,
                                           "--zenoh-connect", endpoint, "--zenoh-config", str(d / "client.json5")),
                                 cwd=REPO, stdin=subprocess.DEVNULL)
        obs = StateObserver(client_config(endpoint, d / "client.json5"), swarm)
        try:
            obs.wait(lambda o: o.counts.get(7, 0) >= 20, 30, "the agent's state over mTLS")
            assert obs.latest[7][1]["pos_ned"][:2] == pytest.approx([1.0, 2.0], abs=1e-3)
        finally:
            obs.close()
        outcomes = {
            "no certificate": sees_no_state(client_config(endpoint, tls={"root_ca_certificate": f"{d}/ca.pem",
                                                                         "enable_mtls": True}), swarm),
            "another CA's certificate": sees_no_state(client_config(endpoint, tls={
                "root_ca_certificate": f"{d}/ca.pem", "enable_mtls": True,
                "connect_certificate": f"{d}/rogue.pem", "connect_private_key": f"{d}/rogue.key"}), swarm),
            "plain TCP": sees_no_state(client_config(f"tcp/127.0.0.1:{port}"), swarm, wall_s=0.5),
        }
        assert all(o.startswith(("refused", "opened, heard nothing")) for o in outcomes.values()), outcomes
        assert agent.poll() is None and router.poll() is None
    finally:
        if agent is not None:
            stop_process(agent)
        stop_process(router)


def test_spawn_with_its_own_tls_router_and_a_router_linked_to_it_over_mtls(pki):
    """One file with both halves (listen_* and connect_*): spawn hands it to the router it forks on
    --router tls/... and to its agents; a second router links to that one over mTLS with it. A plain
    observer on the second router sees the spawn's agents only through that link."""
    d = pki
    (d / "both.json5").write_text(f"""{{
  transport: {{ link: {{ tls: {{
    root_ca_certificate: "{d}/ca.pem",
    listen_certificate: "{d}/router.pem",
    listen_private_key: "{d}/router.key",
    connect_certificate: "{d}/router.pem",
    connect_private_key: "{d}/router.key",
    verify_name_on_connect: true,
    enable_mtls: true,
  }} }} }},
}}
""")
    tls_port, tcp_port = free_port_block(1, socket.SOCK_STREAM), free_port_block(1, socket.SOCK_STREAM)
    tls_ep, tcp_ep = f"tls/127.0.0.1:{tls_port}", f"tcp/127.0.0.1:{tcp_port}"
    swarm = f"t{uuid.uuid4().hex[:8]}"
    spawn = subprocess.Popen(agent_cmd("spawn", "--count", "2", "--speedup", "10", "--out", "none", "--quiet",
                                       "--base-port", str(free_port_block(2)), "--swarm", swarm,
                                       "--router", tls_ep, "--zenoh-config", str(d / "both.json5")),
                             cwd=REPO, stdin=subprocess.DEVNULL)
    link = subprocess.Popen(agent_cmd("router", "--listen", tcp_ep, "--connect", tls_ep,
                                      "--zenoh-config", str(d / "both.json5")),
                            cwd=REPO, stdout=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        line = link.stdout.readline()
        assert f"listening on {tcp_ep}, linked to {tls_ep}" in line, line
        from tests.zobserver import client_config as plain
        obs = StateObserver(plain(tcp_ep), swarm)
        try:
            obs.wait(lambda o: len(o.counts) == 2 and min(o.counts.values()) >= 20, 30,
                     "both agents, through the mTLS link")
        finally:
            obs.close()
        assert spawn.poll() is None
    finally:
        stop_process(link)
        stop_process(spawn)
