# One swarm on two hosts, each with its own Zenoh router, the routers linked; one formation service
# flying the vehicles of both. Here the "hosts" are services of one compose project; on real machines
# each host runs its router and spawn, with --connect naming the other host's router
# (docs/containers.md). Flown end to end in podman 4.3 by tests/test_containers.py.
#   docker compose -f docker/compose.hosts.yaml up --build
#   podman-compose -f docker/compose.hosts.yaml up         # image built first (docs/containers.md)
# host-a flies sysids 1-3 on its ports 14560-14562, host-b sysids 4-6 on 14563-14565 (agent K listens
# on 14560 + K - 1 wherever it runs), its row of starts 3 m south of host-a's. host-b's states reach
# an observer on host-a's router (published on the host's loopback) only over the routers' link.
# Settings from the environment as in docker/compose.yaml: QS_IMAGE, QS_HOST_GATEWAY, QS_ROUTER_PORT,
# QS_SPEEDUP, QS_DURATION. Keep `command:` lines one JSON-style list each (the tests read them).
name: quadswarm-hosts
services:
  router-a:
    build: {context: .., dockerfile: docker/Dockerfile}
    image: ${QS_IMAGE:-quadswarm:latest}
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["127.0.0.1:${QS_ROUTER_PORT:-7447}:7447/tcp"]
  router-b:
    image: ${QS_IMAGE:-quadswarm:latest}
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--connect", "tcp/router-a:7447"]
    depends_on: [router-a]
  host-a:
    image: ${QS_IMAGE:-quadswarm:latest}
    command: ["spawn", "--count", "3", "--first-sysid", "1", "--layout", "line", "--spacing", "2", "--listen-all", "--swarm", "hosts", "--zenoh-connect", "tcp/router-a:7447", "--router", "none", "--speedup", "${QS_SPEEDUP:-1}", "--out", "udp:host.docker.internal:14550"]
    extra_hosts: ["host.docker.internal:${QS_HOST_GATEWAY:-host-gateway}"]
    depends_on: [router-a]
  host-b:
    image: ${QS_IMAGE:-quadswarm:latest}
    command: ["spawn", "--count", "3", "--first-sysid", "4", "--offset=-3,0,0", "--layout", "line", "--spacing", "2", "--listen-all", "--swarm", "hosts", "--zenoh-connect", "tcp/router-b:7447", "--router", "none", "--speedup", "${QS_SPEEDUP:-1}", "--out", "udp:host.docker.internal:14550"]
    extra_hosts: ["host.docker.internal:${QS_HOST_GATEWAY:-host-gateway}"]
    depends_on: [router-b]
  gcs:
    image: ${QS_IMAGE:-quadswarm:latest}
    command: ["gcs", "--url", "udpout:host-a:14560", "--url", "udpout:host-a:14561", "--url", "udpout:host-a:14562", "--url", "udpout:host-b:14563", "--url", "udpout:host-b:14564", "--url", "udpout:host-b:14565", "--start-timeout", "60", "--speedup-hint", "${QS_SPEEDUP:-1}", "--method", "geometric", "--shape", "circle", "--size", "1.5", "--takeoff-alt", "2", "--path", "0,0,-2;3,0,-2", "--dwell", "8", "--duration", "${QS_DURATION:-0}"]
    depends_on: [host-a, host-b]
