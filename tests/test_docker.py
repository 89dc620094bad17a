"""docker/: the compose files, the Kubernetes manifests and the Dockerfile, checked without an engine
in a fraction of a second: every container's command line is parsed and validated by the subcommand's
own parser and config checks (nothing is started), and the services fit together (names, ports,
counts, sysids, routers). tests/test_containers.py builds the image and flies compose.yaml,
compose.hosts.yaml and kubernetes/pods.yaml in podman; kubernetes/quadswarm.yaml (the StatefulSet
form) runs on no cluster here, so these checks, and its sameness with pods.yaml, are what it gets."""
from __future__ import annotations

import os
import re
import subprocess
import tomllib

import pytest
import yaml

from tests.agentproc import REPO

fast = pytest.mark.fast           # the tests that run docker/swarm-host.sh (a sh process each) are not
DOCKER = os.path.join(REPO, "docker")
KUBE = os.path.join(DOCKER, "kubernetes")


def _load(path: str) -> dict:
    with open(os.path.join(DOCKER, path), encoding="utf-8") as f:
        return yaml.safe_load(f)


def _load_all(path: str) -> list[dict]:
    with open(os.path.join(DOCKER, path), encoding="utf-8") as f:
        return [d for d in yaml.safe_load_all(f) if d]


def interpolate(text: str, env: dict | None = None) -> str:
    """Compose's ${VAR:-default} and ${VAR} with env (unset: the defaults)."""
    env = env or {}

    def sub(m):
        name, default = m.group(1), m.group(3)
        return env.get(name) or (default if default is not None else "")
    return re.sub(r"\$\{(\w+)(:-([^}]*))?\}", sub, text)


def _validate(argv: list[str]):
    """Parse one container command as `quadswarm ARGV` would and run that subcommand's config checks
    (the parser's SystemExit or ValueError fail the test); returns the checked result."""
    sub, rest = argv[0], argv[1:]
    if sub == "router":
        from quadswarm.sitl import router
        return router.check_args(router.build_parser().parse_args(rest))
    if sub == "spawn":
        from quadswarm.sitl import spawn
        return spawn.configs_from_args(spawn.build_parser().parse_args(rest))
    if sub == "agent":
        from quadswarm.sitl import config
        return config.config_from_args(config.build_parser().parse_args(rest))
    if sub == "gcs":
        from quadswarm.gcs import flags
        return flags.config_from_args(flags.build_parser().parse_args(rest))
    raise AssertionError(f"no parser for subcommand {sub!r}")


def swarm_host(args: list[str], hostname: str, env: dict | None = None) -> list[str]:
    """The `quadswarm ...` command docker/swarm-host.sh (the image's quadswarm-host) runs on HOSTNAME."""
    p = subprocess.run(["sh", os.path.join(DOCKER, "swarm-host.sh"), *args], capture_output=True, text=True,
                       env={"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOSTNAME": hostname,
                            "QUADSWARM_HOST_DRY_RUN": "1", **(env or {})}, timeout=10)
    assert p.returncode == 0, p.stderr
    words = p.stdout.splitlines()
    assert words[0] == "quadswarm", words
    return words[1:]


def _compose_commands(file: str):
    return [(f"{file}:{name}", [interpolate(t) for t in svc["command"]])
            for name, svc in _load(file)["services"].items()]


def _kube_commands(file: str):
    """(name, container) of every container; quadswarm-host's command is found when the test runs."""
    out = []
    for doc in _load_all(file):
        spec = doc["spec"]["template"]["spec"] if "template" in doc.get("spec", {}) else doc.get("spec", {})
        for c in spec.get("containers", []):
            out.append((f"{file}:{doc['kind']}/{doc['metadata']['name']}", dict(c, pod=doc["metadata"]["name"])))
    return out


def _argv(command) -> list[str]:
    if isinstance(command, list):
        return command
    env = {e["name"]: e["value"] for e in command.get("env", [])}
    if command.get("command") == ["quadswarm-host"]:
        pod = command["pod"]
        return swarm_host(command["args"], pod if pod[-1].isdigit() else f"{pod}-0", env)
    return command["args"]


COMMANDS = [pytest.param(n, c, marks=fast, id=n) for n, c in
            _compose_commands("compose.yaml") + _compose_commands("compose.hosts.yaml")]
COMMANDS += [pytest.param(n, c, marks=() if c.get("command") == ["quadswarm-host"] else fast, id=n) for n, c in
             _kube_commands("kubernetes/quadswarm.yaml") + _kube_commands("kubernetes/pods.yaml")]


@pytest.mark.parametrize("name,command", COMMANDS)
def test_every_container_command_is_accepted_by_the_cli(name, command):
    command = _argv(command)
    assert isinstance(command, list) and all(isinstance(t, str) for t in command), (name, command)
    try:
        _validate(command)
    except SystemExit as e:                  # argparse printed the reason
        pytest.fail(f"{name}: `quadswarm {' '.join(command)}` refused by the parser (exit {e.code})")
    except ValueError as e:
        pytest.fail(f"{name}: `quadswarm {' '.join(command)}`: {e}")


@fast
def test_the_validation_does_refuse_a_bad_command():
    with pytest.raises(ValueError):
        _validate(["spawn", "--count", "4", "--zenoh-connect", "router:7447"])
    with pytest.raises(SystemExit):
        _validate(["router", "--no-such-flag"])
    with pytest.raises(ValueError):
        _validate(["gcs", "--count", "4", "--size", "-1"])
    with pytest.raises(SystemExit):          # a negative offset must be written --offset=-3,0,0
        _validate(["spawn", "--count", "3", "--offset", "-3,0,0"])


@fast
def test_interpolation_takes_the_environment_or_the_default():
    assert interpolate("127.0.0.1:${QS_ROUTER_PORT:-7447}:7447") == "127.0.0.1:7447:7447"
    assert interpolate("${QS_ROUTER_PORT:-7447}", {"QS_ROUTER_PORT": "27447"}) == "27447"
    assert interpolate("a${X}b") == "ab"


def _published(ports: list[str], proto: str) -> set[int]:
    published = set()
    for spec in ports:
        m = re.fullmatch(rf"(?:[\d.]+:)?(\d+)(?:-(\d+))?:(\d+)(?:-(\d+))?/{proto}", interpolate(spec))
        assert m, spec
        lo, hi = int(m.group(3)), int(m.group(4) or m.group(3))
        assert int(m.group(2) or m.group(1)) - int(m.group(1)) == hi - lo, spec     # as many host ports
        published |= set(range(lo, hi + 1))
    return published


def _host_gateway(svc: dict):
    assert "host.docker.internal:host-gateway" in [interpolate(h) for h in svc["extra_hosts"]]
    assert any("${QS_HOST_GATEWAY:-host-gateway}" in h for h in svc["extra_hosts"])    # podman 4 sets it


@fast
def test_the_compose_services_fit_together():
    services = _load("compose.yaml")["services"]
    assert {"router", "swarm", "gcs"} <= set(services)
    cmd = {name: [interpolate(t) for t in svc["command"]] for name, svc in services.items()}
    configs, router = _validate(cmd["swarm"])
    listen = _validate(cmd["router"])
    gcs = _validate(cmd["gcs"])
    # the agents join the router service by name, on the port it listens on; spawn starts none itself
    assert router is None
    port = listen[0].rsplit(":", 1)[1]
    assert all(c.zenoh_connect == (f"tcp/router:{port}",) for c in configs)
    assert all(c.bind == "0.0.0.0" for c in configs)                 # --listen-all
    assert all(c.outs == ["udp:host.docker.internal:14550"] for c in configs)
    _host_gateway(services["swarm"])
    assert all(c.swarm == "docker" for c in configs)
    # the formation service dials every agent of the swarm service
    links = gcs.links
    assert links.host == "swarm" and links.count == len(configs) and links.base_port == configs[0].port
    # every agent's MAVLink port and the router's are published (on the host's loopback)
    assert {c.port for c in configs} <= _published(services["swarm"]["ports"], "udp")
    assert int(port) in _published(services["router"]["ports"], "tcp")
    assert all(p.startswith("127.0.0.1:") for svc in services.values() for p in svc.get("ports", []))
    for name, svc in services.items():
        assert interpolate(svc.get("image", "")) == "quadswarm:latest", name
    assert any("build" in svc for svc in services.values())
    # run at real time and on and on unless told otherwise
    assert configs[0].speedup == 1.0 and gcs.run.duration == 0


def _urls(argv: list[str]) -> list[str]:
    return [argv[i + 1] for i, t in enumerate(argv) if t == "--url"]


@fast
def test_compose_hosts_two_hosts_routers_linked_one_service_for_all():
    services = _load("compose.hosts.yaml")["services"]
    cmd = {name: [interpolate(t) for t in svc["command"]] for name, svc in services.items()}
    routers = {n for n, c in cmd.items() if c[0] == "router"}
    hosts = {n for n, c in cmd.items() if c[0] == "spawn"}
    assert len(routers) == 2 and len(hosts) == 2
    listens = {n: _validate(cmd[n]) for n in routers}
    # exactly one router dials the other, by service name and listen port
    connects = {n: [cmd[n][i + 1] for i, t in enumerate(cmd[n]) if t == "--connect"] for n in routers}
    linked = [(n, c) for n in routers for c in connects[n]]
    assert len(linked) == 1
    (dialler, target), = linked
    other = (routers - {dialler}).pop()
    assert target == f"tcp/{other}:{listens[other][0].rsplit(':', 1)[1]}"
    # each host on a router of its own; sysids disjoint, one after the other; starts apart
    agents = {}
    used_routers = set()
    for n in hosts:
        configs, router = _validate(cmd[n])
        assert router is None
        (endpoint,) = {c.zenoh_connect for c in configs}
        used_routers.add(endpoint[0].split("/")[1].rsplit(":", 1)[0])
        assert all(c.bind == "0.0.0.0" and c.swarm == "hosts" for c in configs)
        assert all(c.outs == ["udp:host.docker.internal:14550"] for c in configs)
        _host_gateway(services[n])
        for c in configs:
            agents[c.sysid] = (n, c.port, c.start_ned)
    assert used_routers == routers
    assert sorted(agents) == list(range(1, len(agents) + 1))
    starts = [a[2] for a in agents.values()]
    assert min(((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2) ** 0.5
               for i, p in enumerate(starts) for q in starts[i + 1:]) >= 2.0
    # the one formation service dials every agent of both hosts by service name
    gcs = [n for n, c in cmd.items() if c[0] == "gcs"]
    assert len(gcs) == 1
    assert sorted(_urls(cmd[gcs[0]])) == sorted(f"udpout:{n}:{p}" for n, p, _ in agents.values())
    assert _validate(cmd[gcs[0]]).links.urls
    assert int(listens[dialler][0].rsplit(":", 1)[1]) != 0
    published = set()
    for n in routers:
        published |= _published(services[n].get("ports", []), "tcp")
    assert 7447 in published


def _by_kind(docs):
    return {(d["kind"], d["metadata"]["name"]): d for d in docs}


def test_the_statefulset_gives_each_host_its_own_sysids_and_the_service_flies_them_all():
    docs = _by_kind(_load_all("kubernetes/quadswarm.yaml"))
    sts = docs[("StatefulSet", "swarm-host")]
    assert sts["spec"]["serviceName"] == "swarm-host"
    headless = docs[("Service", "swarm-host")]["spec"]
    assert headless["clusterIP"] == "None"
    labels = sts["spec"]["template"]["metadata"]["labels"]
    assert sts["spec"]["selector"]["matchLabels"] == labels and headless["selector"] == labels
    router_svc = docs[("Service", "router")]["spec"]
    router = docs[("Deployment", "router")]["spec"]
    assert router_svc["selector"] == router["template"]["metadata"]["labels"] == router["selector"]["matchLabels"]
    listen = _validate(router["template"]["spec"]["containers"][0]["args"])
    assert int(listen[0].rsplit(":", 1)[1]) == router_svc["ports"][0]["targetPort"]

    (container,) = sts["spec"]["template"]["spec"]["containers"]
    env = {e["name"]: e["value"] for e in container.get("env", [])}
    agents = {}
    for i in range(sts["spec"]["replicas"]):
        configs, spawn_router = _validate(swarm_host(container["args"], f"swarm-host-{i}", env))
        assert spawn_router is None
        for c in configs:
            assert c.zenoh_connect == (f"tcp/router:{router_svc['ports'][0]['port']}",)
            assert c.bind == "0.0.0.0" and c.outs == [] and c.swarm == "k8s"
            agents[c.sysid] = (f"swarm-host-{i}.swarm-host", c.port, c.start_ned)
    assert sorted(agents) == list(range(1, 3 * sts["spec"]["replicas"] + 1))
    starts = [a[2] for a in agents.values()]
    assert len(set(starts)) == len(starts)
    (gcs,) = docs[("Deployment", "formation")]["spec"]["template"]["spec"]["containers"]
    assert sorted(_urls(gcs["args"])) == sorted(f"udpout:{h}:{p}" for h, p, _ in agents.values())
    _validate(gcs["args"])


def test_the_pods_are_the_statefulsets_containers_reached_by_pod_name():
    cluster = _by_kind(_load_all("kubernetes/quadswarm.yaml"))
    template = cluster[("StatefulSet", "swarm-host")]["spec"]["template"]["spec"]["containers"][0]
    pods = {d["metadata"]["name"]: d for d in _load_all("kubernetes/pods.yaml")}
    assert all(d["kind"] == "Pod" for d in pods.values())
    hosts = sorted(n for n in pods if n.startswith("swarm-host-"))
    assert hosts == [f"swarm-host-{i}" for i in range(len(hosts))] and len(hosts) >= 2
    agents = {}
    for n in hosts:
        spec = pods[n]["spec"]
        assert spec["hostname"] == n                         # quadswarm-host reads its number from it
        (c,) = spec["containers"]
        # the StatefulSet's container, but for where MAVLink streams and how the image is found
        strip = ("env", "imagePullPolicy")
        assert {k: v for k, v in c.items() if k not in strip} == {k: v for k, v in template.items() if k not in strip}
        env = {e["name"]: e["value"] for e in c["env"]}
        assert env == {"QUADSWARM_OUT": "udp:host.containers.internal:14550"}
        configs, _ = _validate(swarm_host(c["args"], n, env))
        assert all(cf.outs == ["udp:host.containers.internal:14550"] for cf in configs)
        for cf in configs:
            agents[cf.sysid] = (n, cf.port)
    assert sorted(agents) == list(range(1, len(agents) + 1))
    router = pods["router"]["spec"]["containers"][0]
    assert router["args"] == cluster[("Deployment", "router")]["spec"]["template"]["spec"]["containers"][0]["args"]
    gcs = pods["formation"]["spec"]
    assert gcs["restartPolicy"] == "Never"
    (g,) = gcs["containers"]
    assert sorted(_urls(g["args"])) == sorted(f"udpout:{n}:{p}" for n, p in agents.values())
    # the service flies the same as on the cluster, only by pod names instead of the headless Service's
    cluster_gcs = cluster[("Deployment", "formation")]["spec"]["template"]["spec"]["containers"][0]["args"]
    assert [t for t in g["args"] if not t.startswith("udpout:")] == \
        [t for t in cluster_gcs if not t.startswith("udpout:")]


def test_the_swarm_host_script_numbers_hosts_from_their_names():
    assert swarm_host(["3", "-3"], "swarm-host-0") == ["spawn", "--count", "3", "--first-sysid", "1", "--offset=0,0,0"]
    assert swarm_host(["3", "-3", "--swarm", "x"], "swarm-host-10")[:6] == \
        ["spawn", "--count", "3", "--first-sysid", "31", "--offset=-30,0,0"]
    assert swarm_host(["4", "5"], "node-08")[3:5] == ["--first-sysid", "33"]          # not octal
    assert swarm_host(["2", "0"], "anything", {"QUADSWARM_HOST_INDEX": "2"})[3:5] == ["--first-sysid", "5"]
    assert swarm_host(["2", "0"], "h-1", {"QUADSWARM_OUT": "none"})[-2:] == ["--out", "none"]
    p = subprocess.run(["sh", os.path.join(DOCKER, "swarm-host.sh"), "3", "0"], capture_output=True, text=True,
                       env={"PATH": os.environ.get("PATH", ""), "HOSTNAME": "router", "QUADSWARM_HOST_DRY_RUN": "1"})
    assert p.returncode == 2 and "QUADSWARM_HOST_INDEX" in p.stderr


@fast
def test_the_dockerfile_builds_on_any_base_as_a_user_with_the_kernels_compiled():
    text = open(os.path.join(DOCKER, "Dockerfile"), encoding="utf-8").read()
    with open(os.path.join(REPO, "pyproject.toml"), "rb") as f:
        folders = set(tomllib.load(f)["tool"]["setuptools"]["package-dir"].values())
    copied = {os.path.basename(s) for s in re.findall(r"^COPY (\S+) ", text, re.M)}
    assert folders <= copied, folders - copied
    assert re.search(r'^ENTRYPOINT \["quadswarm"\]', text, re.M)
    assert re.search(r"^ARG BASE=python:3\.11-slim\S*$", text, re.M)
    assert re.search(r"^FROM \$\{BASE\}$", text, re.M)
    assert re.search(r"^ENV PATH=/opt/venv/bin:", text, re.M)               # an imported rootfs has no ENV
    assert "NUMBA_CACHE_DIR=" in text
    users = re.findall(r"^USER (\S+)$", text, re.M)
    assert users and users[-1].split(":")[0] not in ("root", "0")
    # the kernels are compiled as that user, after the last USER line
    assert re.search(r"^USER \S+$(?:.|\n)*^RUN python -c \"from quadswarm\.sitl\.warmup import warm_up; warm_up\(\)\"",
                     text, re.M)
    assert "COPY docker/swarm-host.sh /usr/local/bin/quadswarm-host" in text
    # the context is the repository root: its ignore file lets in exactly what is copied, no __pycache__
    ignore = open(os.path.join(DOCKER, "Dockerfile.dockerignore"), encoding="utf-8").read().split("\n")
    rules = [r.strip() for r in ignore if r.strip() and not r.startswith("#")]
    assert rules[0] == "*" and "**/__pycache__" in rules
    assert {r[1:] for r in rules if r.startswith("!")} == set(re.findall(r"^COPY (\S+) ", text, re.M))
    assert os.access(os.path.join(DOCKER, "swarm-host.sh"), os.X_OK)
    assert os.access(os.path.join(DOCKER, "base-image.sh"), os.X_OK)


@fast
def test_the_engine_settings_are_the_projects_own():
    text = open(os.path.join(DOCKER, "podman", "containers.conf"), encoding="utf-8").read()
    conf = tomllib.loads(text)
    assert conf["engine"]["runtime"] == "runc" and conf["engine"]["cgroup_manager"] == "cgroupfs"
    assert conf["containers"]["default_ulimits"] == []
    makefile = open(os.path.join(REPO, "Makefile"), encoding="utf-8").read()
    assert "CONTAINERS_CONF" in makefile and "docker/podman/containers.conf" in makefile
    assert "/etc/containers" not in re.sub(r"#.*", "", makefile)


@fast
def test_no_file_that_is_flown_says_unverified():
    for f in ("Dockerfile", "compose.yaml", "compose.hosts.yaml", "kubernetes/pods.yaml"):
        assert "UNVERIFIED" not in open(os.path.join(DOCKER, f), encoding="utf-8").read(), f
    # the cluster form runs on no cluster here, and says so
    assert "UNVERIFIED on a real cluster" in open(os.path.join(KUBE, "quadswarm.yaml"), encoding="utf-8").read()
