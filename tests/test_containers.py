"""The container files, run in a real engine (podman with runc, as root): docker/Dockerfile built on a
Debian base image made with debootstrap (docker/base-image.sh, cached in the engine), docker/compose.yaml
and docker/compose.hosts.yaml flown with podman-compose, docker/kubernetes/pods.yaml with
`podman kube play --network NET`.

    host (this test)                              the project's own podman network
    pymavlink on GATEWAY:14550  <--- MAVLink ---  agents (--out udp:host.docker.internal:14550,
    zenoh observer ------------ tcp ------------>   or host.containers.internal in the Pods)
                                                  router(s), formation service (gcs)

Every flight asserts what the service reports (R_i and d_ij at each dwell, table 6.1/6.2), what a
ground station on the host hears (one HEARTBEAT source per vehicle) and what an observer on the
router sees (quadswarm/SWARM/agents/*/state: every vehicle, holding the formation at 2 m after the
run), and a clean exit of every container. Traffic goes only to loopback and to the networks made
here; containers, pods, networks and volumes are removed even when a test fails. The engine settings
come from docker/podman/containers.conf (CONTAINERS_CONF), never /etc/containers.

Needs root, podman, runc, debootstrap and podman-compose (`make test` installs them as root); skipped
with the reason otherwise, failed under CI=true. Nothing here imports quadswarm: the product under
test is the image.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import random
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
import uuid

import pytest
import yaml

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from tests.zobserver import StateObserver, client_config  # noqa: E402

pytestmark = pytest.mark.containers

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCKER = os.path.join(REPO, "docker")
CONF = os.path.join(DOCKER, "podman", "containers.conf")
BASE_IMAGE = "localhost/debian-py:bookworm"
SBIN = "/usr/local/sbin:/usr/sbin:/sbin"
SPEED = 5               # sim s per wall s, agents and service
GCS_PORT = 14550        # where QGroundControl listens
RADIUS = 1.5            # the files' --shape circle --size
ALT = 2.0               # their --takeoff-alt and path altitude
R_TOL = 0.01            # m: |R_i - 1.5| and |d_ij - D| at every dwell (native runs: 0.5 mm)
WALL_LIMIT = 240        # s: the longest any flight here may take


def _tool(name: str) -> str | None:
    path = os.environ.get("PATH", "") + ":" + SBIN
    if name == "podman-compose":
        here = os.path.join(os.path.dirname(sys.executable), name)
        if os.access(here, os.X_OK):
            return here
    return shutil.which(name, path=path)


def _missing() -> str | None:
    if os.geteuid() != 0:
        return "not root: these tests run podman as root (`make test` as root installs podman, runc, debootstrap)"
    for name in ("podman", "runc", "debootstrap"):
        if _tool(name) is None:
            return f"{name} is not installed (`make test` as root installs it: apt-get install podman runc debootstrap)"
    if _tool("podman-compose") is None:
        return "podman-compose is not installed (it is in the `test` extra: pip install -e '.[test]')"
    return None


def _env(**extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("QS_")}
    env.setdefault("CONTAINERS_CONF", CONF)
    env["PATH"] = env.get("PATH", "") + ":" + SBIN
    env.update(extra)
    return env


def _run(cmd: list[str], timeout: float = 120, check: bool = True, env: dict | None = None,
         cwd: str = REPO) -> subprocess.CompletedProcess:
    p = subprocess.run(cmd, cwd=cwd, env=env or _env(), capture_output=True, text=True, timeout=timeout)
    if check and p.returncode != 0:
        raise AssertionError(f"`{' '.join(cmd)}` exit {p.returncode}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    return p


def podman(*args: str, **kw) -> subprocess.CompletedProcess:
    return _run([_tool("podman"), *args], **kw)


def until(pred, timeout: float, what: str, poll_s: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout:g} s wall: {what}")


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _free_udp_block(n: int) -> int:
    for _ in range(200):
        lo = random.randrange(20000, 60000 - n)
        socks = []
        try:
            for p in range(lo, lo + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return lo
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise AssertionError(f"no {n} consecutive free UDP ports")


# --- the engine and the image -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def engine():
    reason = _missing()
    if reason is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true: the container tests must run here, but {reason}")
        pytest.skip(reason)


TIMES: dict[str, float] = {}


@pytest.fixture(scope="module")
def image(engine, tmp_path_factory):
    """The quadswarm image built from this working tree on the debootstrap base; a tag of this run's own."""
    t0 = time.monotonic()
    _run([os.path.join(DOCKER, "base-image.sh"), BASE_IMAGE], timeout=900)
    TIMES["base image"] = time.monotonic() - t0
    tag = f"localhost/quadswarm:test-{uuid.uuid4().hex[:8]}"
    cmd = [_tool("podman"), "build", "-f", "docker/Dockerfile", "-t", "localhost/quadswarm:latest", "-t", tag,
           "--build-arg", f"BASE={BASE_IMAGE}"]
    # a proxy that re-signs PyPI needs its CA in pip's hands (never copied into the image)
    ca = os.environ.get("PIP_CERT") or os.environ.get("SSL_CERT_FILE") or "/etc/ssl/certs/ca-certificates.crt"
    if os.path.isfile(ca):
        cmd += ["--secret", f"id=ca-bundle,src={ca}"]
    t0 = time.monotonic()
    _run([*cmd, "."], timeout=900)
    TIMES["image build"] = time.monotonic() - t0
    size = int(podman("image", "inspect", tag, "--format", "{{.Size}}").stdout.strip())
    print(f"\nbase image {TIMES['base image']:.1f} s, image build {TIMES['image build']:.1f} s, "
          f"{size / 1e6:.0f} MB ({tag})")
    yield tag
    podman("untag", tag, tag, check=False)      # this name only (alone, untag removes every name)


def test_the_image_runs_as_a_user_with_the_kernels_compiled(image):
    cfg = json.loads(podman("image", "inspect", image, "--format", "{{json .Config}}").stdout)
    assert cfg["User"] == "10001:10001"                # numeric, so Kubernetes' runAsNonRoot can check it
    env = dict(e.split("=", 1) for e in cfg["Env"])
    assert env["PATH"].split(":")[0] == "/opt/venv/bin"
    assert podman("run", "--rm", "--entrypoint", "id", image, "-un").stdout.strip() == "quadswarm"
    assert podman("run", "--rm", image, "--help").stdout.startswith("usage: quadswarm")
    # what spawn does first in every container: every kernel comes from the image's cache, none compiled
    p = podman("run", "--rm", "-e", "NUMBA_DEBUG_CACHE=1", "--entrypoint", "python", image, "-c",
               "from quadswarm.sitl.warmup import warm_up; warm_up()")
    out = p.stdout + p.stderr
    loaded = re.findall(r"\[cache\] data loaded from '([^']+)'", out)
    assert loaded and all(f.startswith(env["NUMBA_CACHE_DIR"]) for f in loaded), out[-2000:]
    assert "data saved" not in out, out[-2000:]
    # the multi-host launcher is on PATH
    p = podman("run", "--rm", "-e", "QUADSWARM_HOST_DRY_RUN=1", "--hostname", "swarm-host-2",
               "--entrypoint", "quadswarm-host", image, "3", "-3")
    assert p.stdout.split() == ["quadswarm", "spawn", "--count", "3", "--first-sysid", "7", "--offset=-6,0,0"]


# --- what the flights are watched with --------------------------------------------------------------

class Listener:
    """A ground station as QGroundControl runs one: pymavlink listening on ADDRESS:14550, counting the
    HEARTBEATs of every vehicle (component 1) that streams to it. It sends nothing."""

    def __init__(self, address: str, port: int = GCS_PORT):
        # the bridge takes its gateway address when its first container starts: bind once it has it
        self.conn = until(lambda: self._bind(address, port), 30, f"bind {address}:{port}")
        self.heard: dict[int, int] = {}
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @staticmethod
    def _bind(address, port):
        try:
            return mavutil.mavlink_connection(f"udpin:{address}:{port}", source_system=254, dialect="ardupilotmega")
        except OSError:
            return None

    def _run(self):
        while not self._stop.is_set():
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if m is not None and m.get_srcComponent() == 1:
                with self.lock:
                    self.heard[m.get_srcSystem()] = self.heard.get(m.get_srcSystem(), 0) + 1

    def sysids(self, min_count: int = 1) -> set[int]:
        with self.lock:
            return {k for k, n in self.heard.items() if n >= min_count}

    def close(self):
        self._stop.set()
        self._thread.join(5)
        self.conn.close()


def _observer(endpoint: str, swarm: str) -> StateObserver:
    """A zenoh client on the router; the router's container may still be starting (a client with no
    router fails at once), so retry until it opens."""
    def try_open():
        try:
            return StateObserver(client_config(endpoint), swarm, SPEED)
        except Exception:  # zenoh.ZError: nothing listening yet
            return None
    return until(try_open, 60, f"a zenoh session on {endpoint}", poll_s=0.5)


def _report_table(log: str, number: str) -> tuple[list[str], list[tuple[str, list[float]]]]:
    """Table 6.1 or 6.2 of the service's report: the column names and (waypoint, values) per dwell."""
    lines = log.splitlines()
    start = [i for i, line in enumerate(lines) if line.startswith(f"Table {number} ")]
    assert start, f"no table {number} in the service's report:\n{log[-3000:]}"
    i = start[-1]
    header = lines[i + 1].split()[2:]            # after "leader waypoint"
    rows = []
    for line in lines[i + 2:]:
        m = re.match(r"^(\([^)]*\))\s+(.+)$", line)
        if not m:
            break
        rows.append((m.group(1), [float(x) for x in m.group(2).split()]))
    return header, rows


def _circle_pairs(followers: int) -> list[float]:
    """Every follower-to-follower distance of the circle: `followers` slots evenly around the leader."""
    return sorted(2 * RADIUS * math.sin(math.pi * abs(a - b) / followers)
                  for a in range(followers) for b in range(a + 1, followers))


def check_flight(log: str, vehicles: int, waypoints: int, duration: float):
    """The service's report: the path flown inside the run, R_i and d_ij of the circle at every dwell."""
    m = re.search(r"path flown at sim ([\d.]+) s", log)
    assert m, f"the path was not flown:\n{log[-3000:]}"
    assert float(m.group(1)) < duration
    followers = vehicles - 1
    header, rows = _report_table(log, "6.1")
    assert header == [f"R_{i}" for i in range(1, vehicles)], header
    assert len(rows) == waypoints, rows
    for wp, values in rows:
        assert all(abs(r - RADIUS) <= R_TOL for r in values), (wp, values)
    worst = max(abs(r - RADIUS) for _, values in rows for r in values)
    header, rows = _report_table(log, "6.2")
    assert len(header) == followers * (followers - 1) // 2 and len(rows) == waypoints, (header, rows)
    want = _circle_pairs(followers)
    for wp, values in rows:
        assert all(abs(a - b) <= R_TOL for a, b in zip(sorted(values), want)), (wp, values, want)
    return worst


def check_holding(obs: StateObserver, sysids: set[int], leader_at: tuple[float, float]):
    """After the run, on the router: every vehicle armed, at 2 m, the followers 1.5 m from the leader,
    the leader where the path ends."""
    with obs.lock:
        latest = {k: d for k, (_, d) in obs.latest.items()}
    assert set(latest) == sysids, sorted(latest)
    for k, d in latest.items():
        assert d["armed"] and abs(-d["pos_ned"][2] - ALT) < 0.1, (k, d)
    lead = latest[min(sysids)]["pos_ned"]
    assert math.dist(lead[:2], leader_at) < 0.05, lead
    for k in sysids - {min(sysids)}:
        assert abs(math.dist(latest[k]["pos_ned"], lead) - RADIUS) < 2 * R_TOL, (k, latest[k]["pos_ned"], lead)


def _exit_code(name: str) -> int:
    return int(podman("inspect", name, "--format", "{{.State.ExitCode}}").stdout.strip())


def _logs(name: str) -> str:
    p = podman("logs", name, check=False)
    return p.stdout + p.stderr


def _wait_exit(name: str, timeout: float) -> int:
    try:
        podman("wait", name, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{name} still running after {timeout:g} s wall:\n{_logs(name)[-3000:]}") from None
    return _exit_code(name)


def _gateway(network: str) -> str:
    return podman("network", "inspect", network, "--format", "{{range .Subnets}}{{.Gateway}}{{end}}").stdout.strip()


# --- compose ---------------------------------------------------------------------------------------

class Project:
    def __init__(self, name, file, env, gateway):
        self.name, self.file, self.env, self.gateway = name, file, env, gateway

    def container(self, service: str) -> str:
        return f"{self.name}_{service}_1"           # podman-compose's names

    def compose(self, *args: str, timeout: float = 120, check: bool = True):
        return _run([_tool("podman-compose"), "-p", self.name, "-f", self.file, *args], env=self.env,
                    timeout=timeout, check=check)


def _compose_leftovers(name: str) -> list[str]:
    label = f"label=io.podman.compose.project={name}"
    left = podman("ps", "-a", "--filter", label, "--format", "{{.Names}}", check=False).stdout.split()
    left += podman("pod", "ps", "--filter", f"name=^pod_{name}$", "--format", "{{.Name}}", check=False).stdout.split()
    left += podman("volume", "ls", "--filter", label, "--format", "{{.Name}}", check=False).stdout.split()
    if podman("network", "exists", f"{name}_default", check=False).returncode == 0:
        left.append(f"{name}_default")
    return left


@contextlib.contextmanager
def compose_up(file: str, image: str, **settings: str):
    """`podman-compose -p qsXXXX -f FILE up -d` on a network made here first (podman-compose's own name
    for it, PROJECT_default), so the agents can be given its gateway as host.docker.internal; down and
    everything of the project removed afterwards, whatever happened."""
    name = f"qs{uuid.uuid4().hex[:8]}"
    network = f"{name}_default"
    try:
        podman("network", "create", "--label", f"io.podman.compose.project={name}", network)
        gateway = _gateway(network)
        env = _env(QS_IMAGE=image, QS_HOST_GATEWAY=gateway, QS_SPEEDUP=str(SPEED), **settings)
        project = Project(name, os.path.join(DOCKER, file), env, gateway)
        project.compose("up", "-d")
        yield project
    finally:
        _run([_tool("podman-compose"), "-p", name, "-f", os.path.join(DOCKER, file), "down", "-v", "-t", "5"],
             env=_env(QS_IMAGE=image), timeout=120, check=False)
        label = f"label=io.podman.compose.project={name}"
        for c in podman("ps", "-a", "-q", "--filter", label, check=False).stdout.split():
            podman("rm", "-f", "-t", "2", c, check=False)
        podman("pod", "rm", "-f", f"pod_{name}", check=False)
        for v in podman("volume", "ls", "-q", "--filter", label, check=False).stdout.split():
            podman("volume", "rm", "-f", v, check=False)
        podman("network", "rm", "-f", network, check=False)
    left = _compose_leftovers(name)
    assert left == [], f"left behind: {left}"


def _fly_compose(project: Project, services: list[str], gcs: str, routers: list[str], vehicles: int,
                 waypoints: int, duration: float, swarm: str, router_port: int, leader_at):
    """Listen and observe while the service flies; its report; every container's clean exit."""
    sysids = set(range(1, vehicles + 1))
    # both names podman and docker give the host resolve to the gateway the listener is on
    for svc in services:
        name = project.container(svc)
        p = podman("exec", name, "getent", "hosts", "host.docker.internal", "host.containers.internal", check=False)
        assert p.returncode == 0, f"{name}: {p.stderr.strip()}\n{_logs(name)[-3000:]}"
        got = p.stdout.split()
        assert got[0::2] == [project.gateway] * 2 and got[1::2] == ["host.docker.internal",
                                                                   "host.containers.internal"], got
    listener = Listener(project.gateway)
    obs = None
    try:
        obs = _observer(f"tcp/127.0.0.1:{router_port}", swarm)
        code = _wait_exit(project.container(gcs), WALL_LIMIT)
        log = _logs(project.container(gcs))
        assert code == 0, f"the service exited {code}:\n{log[-3000:]}\n" + "".join(
            f"--- {svc}:\n{_logs(project.container(svc))[-1500:]}\n" for svc in services + routers)
        worst = check_flight(log, vehicles, waypoints, duration)
        until(lambda: listener.sysids(5) == sysids, 10, f"heartbeats of {sorted(sysids)} on 14550: {listener.heard}")
        assert set(listener.heard) == sysids, listener.heard
        obs.wait(lambda o: set(o.latest) == sysids and min(o.counts.values()) > 20, 10, "every vehicle's state")
        check_holding(obs, sysids, leader_at)
    finally:
        listener.close()
        if obs is not None:
            obs.close()
    # a clean exit: SIGTERM stops the agents and the routers with code 0, and no agent died
    project.compose("stop", "-t", "10")
    for svc in services + routers:
        name = project.container(svc)
        assert _exit_code(name) == 0, f"{name} exited {_exit_code(name)}:\n{_logs(name)[-2000:]}"
        assert " died" not in _logs(name), _logs(name)[-2000:]
    return worst


def test_compose_flies_the_swarm(image):
    """docker/compose.yaml: the router, 4 agents, the service flying its circle along the square path."""
    router_port, agent_ports = _free_tcp_port(), _free_udp_block(4)
    duration = 70.0
    t0 = time.monotonic()
    with compose_up("compose.yaml", image, QS_ROUTER_PORT=str(router_port), QS_DURATION=f"{duration:g}",
                    QS_AGENT_PORTS=f"{agent_ports}-{agent_ports + 3}") as project:
        # a host tool dials an agent on its published loopback port, as the file says
        gcs = until(lambda: _dial(agent_ports), 30, f"a HEARTBEAT from 127.0.0.1:{agent_ports}")
        assert gcs == 1
        worst = _fly_compose(project, ["swarm"], "gcs", ["router"], vehicles=4, waypoints=4, duration=duration,
                             swarm="docker", router_port=router_port, leader_at=(0.0, 0.0))
    TIMES["compose"] = time.monotonic() - t0
    print(f"\ncompose flight {TIMES['compose']:.1f} s wall, worst |R_i - {RADIUS}| {worst * 1000:.1f} mm")


def _dial(port: int) -> int | None:
    """pymavlink dialling 127.0.0.1:PORT (udpout, sending first): the sysid of the HEARTBEAT that answers."""
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=253, dialect="ardupilotmega")
    try:
        for _ in range(10):
            conn.mav.heartbeat_send(6, 8, 0, 0, 0)       # a GCS, MAV_AUTOPILOT_INVALID
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if m is not None and m.get_srcComponent() == 1:
                return m.get_srcSystem()
        return None
    finally:
        conn.close()


def test_compose_hosts_flies_two_hosts_with_linked_routers(image):
    """docker/compose.hosts.yaml: two spawns (sysids 1-3, 4-6), each on its own router, the routers
    linked; one service flying all six. The observer sits on host-a's router: host-b's states reach it
    only over the link."""
    router_port = _free_tcp_port()
    duration = 40.0
    t0 = time.monotonic()
    with compose_up("compose.hosts.yaml", image, QS_ROUTER_PORT=str(router_port),
                    QS_DURATION=f"{duration:g}") as project:
        worst = _fly_compose(project, ["host-a", "host-b"], "gcs", ["router-a", "router-b"], vehicles=6,
                             waypoints=2, duration=duration, swarm="hosts", router_port=router_port,
                             leader_at=(3.0, 0.0))
    TIMES["compose hosts"] = time.monotonic() - t0
    print(f"\ncompose hosts flight {TIMES['compose hosts']:.1f} s wall, worst |R_i - {RADIUS}| {worst * 1000:.1f} mm")


# --- kube play -------------------------------------------------------------------------------------

def _set_flag(args: list[str], flag: str, value: str):
    assert flag in args, (flag, args)
    args[args.index(flag) + 1] = value


def _prefixed(docs: list[dict], prefix: str) -> list[dict]:
    """The Pods with PREFIX before every pod name, host name, and pod name the arguments dial
    (tcp/router:7447, udpout:swarm-host-0:14560), so that runs never share a name."""
    names = {d["metadata"]["name"] for d in docs}
    pattern = re.compile(r"(?<=[/:])(" + "|".join(map(re.escape, sorted(names, key=len, reverse=True))) + r")(?=:)")
    for d in docs:
        d["metadata"]["name"] = prefix + d["metadata"]["name"]
        if "hostname" in d["spec"]:
            d["spec"]["hostname"] = prefix + d["spec"]["hostname"]
        for c in d["spec"]["containers"]:
            c["args"] = [pattern.sub(lambda m: prefix + m.group(1), t) for t in c["args"]]
    return docs


@contextlib.contextmanager
def kube_play(file: str, image: str, tmp_path, duration: float):
    """`podman kube play --network NET FILE` on a network made here, FILE as written but for the image
    (this run's), the speed-up, the service's --duration and a prefix of this run's own on the pod
    names (the DNS names the Pods dial each other by); `--down` and the network removed after.
    Yields the network, the prefix and the Pods as played, by their names in FILE."""
    with open(os.path.join(DOCKER, file), encoding="utf-8") as f:
        docs = [d for d in yaml.safe_load_all(f) if d]
    by_name = {d["metadata"]["name"]: d for d in docs}
    for doc in docs:
        for c in doc["spec"]["containers"]:
            c["image"] = image
            args = c["args"]
            if "--speedup" in args:
                _set_flag(args, "--speedup", str(SPEED))
            if args[0] == "gcs":
                _set_flag(args, "--speedup-hint", str(SPEED))
                _set_flag(args, "--start-timeout", "60")
                _set_flag(args, "--duration", f"{duration:g}")
    prefix = f"qs{uuid.uuid4().hex[:8]}-"
    docs = _prefixed(docs, prefix)
    pods = [d["metadata"]["name"] for d in docs]
    played = tmp_path / os.path.basename(file)
    played.write_text(yaml.safe_dump_all(docs, sort_keys=False))
    network = f"{prefix}net"
    try:
        podman("network", "create", network)
        podman("kube", "play", "--network", network, str(played))
        yield network, prefix, by_name
    finally:
        podman("kube", "play", "--down", str(played), check=False, timeout=120)
        for pod in pods:
            podman("pod", "rm", "-f", "-t", "2", pod, check=False)
        podman("network", "rm", "-f", network, check=False)
    left = [p for p in pods if podman("pod", "exists", p, check=False).returncode == 0]
    if podman("network", "exists", network, check=False).returncode == 0:
        left.append(network)
    assert left == [], f"left behind: {left}"


def _pod_address(pod: str, network: str) -> str:
    infra = podman("pod", "inspect", pod, "--format", "{{.InfraContainerID}}").stdout.strip()
    return podman("inspect", infra, "--format",
                  f'{{{{(index .NetworkSettings.Networks "{network}").IPAddress}}}}').stdout.strip()


def test_kube_pods_fly_two_swarm_hosts(image, tmp_path):
    """docker/kubernetes/pods.yaml (the StatefulSet's containers as Pods): the router, swarm-host-0
    and swarm-host-1 taking their sysids from their names, the service flying all six by pod name;
    the agents stream to host.containers.internal."""
    duration = 40.0
    sysids = set(range(1, 7))
    t0 = time.monotonic()
    with kube_play("kubernetes/pods.yaml", image, tmp_path, duration) as (network, prefix, docs):
        def container(pod):                                 # podman's name: POD-CONTAINER
            return f"{prefix}{pod}-{docs[pod]['spec']['containers'][0]['name']}"
        gateway = _gateway(network)
        listener = Listener(gateway)
        obs = None
        try:
            obs = _observer(f"tcp/{_pod_address(prefix + 'router', network)}:7447", "k8s")
            code = _wait_exit(container("formation"), WALL_LIMIT)
            log = _logs(container("formation"))
            assert code == 0, f"the service exited {code}:\n{log[-3000:]}\n" + "".join(
                f"--- {pod}:\n{_logs(container(pod))[-1500:]}\n" for pod in docs if pod != "formation")
            worst = check_flight(log, 6, 2, duration)
            until(lambda: listener.sysids(5) == sysids, 10, f"heartbeats of 1-6 on 14550: {listener.heard}")
            assert set(listener.heard) == sysids, listener.heard
            obs.wait(lambda o: set(o.latest) == sysids and min(o.counts.values()) > 20, 10, "every vehicle's state")
            check_holding(obs, sysids, (3.0, 0.0))
        finally:
            listener.close()
            if obs is not None:
                obs.close()
        # each host flew the sysids its name gives it, on its own ports
        for i in (0, 1):
            table = _logs(container(f"swarm-host-{i}"))
            for k in range(3 * i + 1, 3 * i + 4):
                assert re.search(rf"^\s*{k}\s+{14559 + k}\s", table, re.M), table[-2000:]
        for pod in ("swarm-host-0", "swarm-host-1", "router"):
            podman("pod", "stop", "-t", "10", prefix + pod)
            name = container(pod)
            assert _exit_code(name) == 0, f"{name} exited {_exit_code(name)}:\n{_logs(name)[-2000:]}"
            assert " died" not in _logs(name), _logs(name)[-2000:]
    TIMES["kube play"] = time.monotonic() - t0
    print(f"\nkube play flight {TIMES['kube play']:.1f} s wall, worst |R_i - {RADIUS}| {worst * 1000:.1f} mm")
