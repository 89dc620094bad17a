# docker/kubernetes/quadswarm.yaml as plain Pods, for an engine with no cluster: a router, two swarm
# hosts and the formation service, on one named network where Pods reach each other by pod name.
#   podman network create quadswarm
#   podman kube play --network quadswarm docker/kubernetes/pods.yaml       # image built first
#   podman kube play --down docker/kubernetes/pods.yaml; podman network rm quadswarm
# Flown end to end in podman 4.3 by tests/test_containers.py. The swarm hosts' containers are the
# StatefulSet's of quadswarm.yaml (tests/test_docker.py checks it), QUADSWARM_OUT aside: here the agents
# stream MAVLink to UDP 14550 on the container host (host.containers.internal, podman's name for it).
# Each Pod's hostname is its name, so quadswarm-host reads the host number from it as in a StatefulSet.
apiVersion: v1
kind: Pod
metadata:
  name: router
  labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: router}
spec:
  hostname: router
  containers:
    - name: router
      image: quadswarm:latest
      securityContext: {runAsNonRoot: true}
      imagePullPolicy: Never
      args: ["router", "--listen", "tcp/0.0.0.0:7447"]
      ports:
        - {containerPort: 7447, protocol: TCP}
---
apiVersion: v1
kind: Pod
metadata:
  name: swarm-host-0
  labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: swarm-host}
spec:
  hostname: swarm-host-0
  containers:
    - name: swarm
      image: quadswarm:latest
      securityContext: {runAsNonRoot: true}
      imagePullPolicy: Never
      env:
        - {name: QUADSWARM_OUT, value: "udp:host.containers.internal:14550"}
      command: ["quadswarm-host"]
      args: ["3", "-3", "--layout", "line", "--spacing", "2", "--listen-all", "--swarm", "k8s", "--zenoh-connect", "tcp/router:7447", "--router", "none", "--speedup", "1"]
---
apiVersion: v1
kind: Pod
metadata:
  name: swarm-host-1
  labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: swarm-host}
spec:
  hostname: swarm-host-1
  containers:
    - name: swarm
      image: quadswarm:latest
      securityContext: {runAsNonRoot: true}
      imagePullPolicy: Never
      env:
        - {name: QUADSWARM_OUT, value: "udp:host.containers.internal:14550"}
      command: ["quadswarm-host"]
      args: ["3", "-3", "--layout", "line", "--spacing", "2", "--listen-all", "--swarm", "k8s", "--zenoh-connect", "tcp/router:7447", "--router", "none", "--speedup", "1"]
---
apiVersion: v1
kind: Pod
metadata:
  name: formation
  labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: formation}
spec:
  hostname: formation
  restartPolicy: Never
  containers:
    - name: gcs
      image: quadswarm:latest
      securityContext: {runAsNonRoot: true}
      imagePullPolicy: Never
      args: ["gcs", "--url", "udpout:swarm-host-0:14560", "--url", "udpout:swarm-host-0:14561", "--url", "udpout:swarm-host-0:14562", "--url", "udpout:swarm-host-1:14563", "--url", "udpout:swarm-host-1:14564", "--url", "udpout:swarm-host-1:14565", "--start-timeout", "120", "--speedup-hint", "1", "--method", "geometric", "--shape", "circle", "--size", "1.5", "--takeoff-alt", "2", "--path", "0,0,-2;3,0,-2", "--dwell", "8", "--duration", "0"]
