# A swarm in containers: a Zenoh router, 4 agents (one `spawn`), the formation service.
#   docker compose -f docker/compose.yaml up --build
#   podman-compose -f docker/compose.yaml up     # image built first (docs/containers.md), podman >= 4
# Flown end to end in podman 4.3 with podman-compose 1.6 by tests/test_containers.py, which also
# checks (tests/test_docker.py) that every command line below is accepted by the CLI.
# Agents listen on every interface of their container (--listen-all), join the router by its
# service name, and stream MAVLink to a ground station on the container host (QGroundControl on
# UDP 14550, reached as host.docker.internal). Their UDP ports 14560-14563 are published on the
# host's loopback, so a host tool can also dial one: `mavproxy.py --master udpout:127.0.0.1:14560`.
# The router's 7447 is published on the host's loopback too, for an observer of
# quadswarm/docker/agents/*/state.
# Settings from the environment (unset: the defaults after ":-"):
#   QS_HOST_GATEWAY  the host's address as the containers reach it. Docker and podman >= 5.3 know
#                    `host-gateway`; podman 4.x does not: give the network's gateway
#                    (`podman network inspect`) or any address of the host
#   QS_ROUTER_PORT   host port for the router (7447);  QS_AGENT_PORTS  host ports for the agents (14560-14563)
#   QS_IMAGE         the image (quadswarm:latest, which `build:` makes)
#   QS_SPEEDUP       sim seconds per wall second (1);  QS_DURATION  sim s the service flies, 0: on and on
# Keep `command:` lines one JSON-style list each (the tests read them).
name: quadswarm
services:
  router:
    build: {context: .., dockerfile: docker/Dockerfile}
    image: ${QS_IMAGE:-quadswarm:latest}
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["127.0.0.1:${QS_ROUTER_PORT:-7447}:7447/tcp"]
  swarm:
    image: ${QS_IMAGE:-quadswarm:latest}
    command: ["spawn", "--count", "4", "--layout", "circle", "--spacing", "3", "--listen-all", "--swarm", "docker", "--zenoh-connect", "tcp/router:7447", "--router", "none", "--speedup", "${QS_SPEEDUP:-1}", "--out", "udp:host.docker.internal:14550"]
    ports: ["127.0.0.1:${QS_AGENT_PORTS:-14560-14563}:14560-14563/udp"]
    extra_hosts: ["host.docker.internal:${QS_HOST_GATEWAY:-host-gateway}"]
    depends_on: [router]
  gcs:
    image: ${QS_IMAGE:-quadswarm:latest}
    command: ["gcs", "--count", "4", "--host", "swarm", "--base-port", "14560", "--start-timeout", "60", "--speedup-hint", "${QS_SPEEDUP:-1}", "--method", "geometric", "--shape", "circle", "--size", "1.5", "--takeoff-alt", "2", "--path", "0,0,-2;4,0,-2;4,4,-2;0,0,-2", "--dwell", "5", "--duration", "${QS_DURATION:-0}"]
    depends_on: [swarm]
