# A swarm in containers: a Zenoh router, N agents (one `spawn`), the formation service.
# UNVERIFIED in a real engine: the machine this was written on has no container engine;
# tests/test_docker.py checks only that every command line below is accepted by the CLI.
#   docker compose -f docker/compose.yaml up --build
# Agents listen on every interface of their container (--listen-all), join the router by its
# service name, and stream MAVLink to a ground station on the docker host (QGroundControl on
# UDP 14550, reached as host.docker.internal). Their UDP ports 14560-14563 are published on the
# host's loopback, so a host tool can also dial one: `mavproxy.py --master udpout:127.0.0.1:14560`.
# The router's 7447 is published on the host's loopback too, for an observer of
# quadswarm/docker/agents/*/state. Keep `command:` lines one JSON-style list each (the test reads them).
name: quadswarm
services:
  router:
    build: {context: .., dockerfile: docker/Dockerfile}
    image: quadswarm:latest
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["127.0.0.1:7447:7447/tcp"]
  swarm:
    image: quadswarm:latest
    command: ["spawn", "--count", "4", "--layout", "circle", "--spacing", "3", "--listen-all", "--swarm", "docker", "--zenoh-connect", "tcp/router:7447", "--out", "udp:host.docker.internal:14550"]
    ports: ["127.0.0.1:14560-14563:14560-14563/udp"]
    extra_hosts: ["host.docker.internal:host-gateway"]
    depends_on: [router]
  gcs:
    image: quadswarm:latest
    command: ["gcs", "--count", "4", "--host", "swarm", "--base-port", "14560", "--start-timeout", "60", "--method", "geometric", "--shape", "circle", "--size", "1.5", "--takeoff-alt", "2", "--path", "0,0,-2;4,0,-2;4,4,-2;0,0,-2", "--dwell", "5", "--duration", "0"]
    depends_on: [swarm]
