# A swarm in containers: a zenoh router, N agents, the formation service.
#   docker compose -f docker/compose.yaml up --build
# Inside the compose network the services listen on all interfaces of their container
# (that is what the --listen-all / --listen flags are for); nothing is published to the host
# except the QGroundControl stream on UDP 14550.
services:
  router:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
  swarm:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["spawn", "--count", "4", "--layout", "circle", "--listen-all",
              "--out", "udp:gcs:14550", "--zenoh-connect", "tcp/router:7447"]
    depends_on: [router]
  gcs:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["gcs", "--count", "4", "--host", "swarm", "--method", "geometric",
              "--shape", "circle", "--size", "1.5"]
    depends_on: [swarm]
    ports: ["14550:14550/udp"]
