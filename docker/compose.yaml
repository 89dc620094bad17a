# A swarm in containers: N agents, the formation service, and a zenoh router (for the
# neighbour-data link still to come). Not run here: this machine has no Docker engine.
#   docker compose -f docker/compose.yaml up --build
# Inside the compose network the agents listen on all interfaces of their container (that is
# what --listen-all is for) and stream to a QGroundControl on the docker host (UDP 14550).
services:
  router:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
  swarm:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["spawn", "--count", "4", "--layout", "circle", "--listen-all",
              "--out", "udp:host.docker.internal:14550"]
    extra_hosts: ["host.docker.internal:host-gateway"]
  gcs:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["gcs", "--count", "4", "--host", "swarm", "--method", "geometric",
              "--shape", "circle", "--size", "1.5"]
    depends_on: [swarm]
