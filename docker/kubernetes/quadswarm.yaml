# quadswarm on a Kubernetes cluster: a Zenoh router, N swarm hosts (a StatefulSet: pod swarm-host-I
# flies sysids 3I+1..3I+3 on UDP 14560+3I.., quadswarm-host reading I from its pod name) and the
# formation service flying every vehicle over MAVLink.
#   kubectl apply -f docker/kubernetes/quadswarm.yaml
# UNVERIFIED on a real cluster (no cluster here): tests/test_docker.py checks every command line and
# that these containers are the ones of docker/kubernetes/pods.yaml, which tests/test_containers.py
# flies in podman 4.3 (`podman kube play`). What only a cluster adds: the Services' DNS names
# (router, swarm-host-I.swarm-host), the StatefulSet's ordinals, scheduling across nodes
# (docs/containers.md).
# The image: build docker/Dockerfile and push it where the nodes pull from; set `image:` below.
# More hosts: raise `replicas` and add their vehicles' --url lines to the formation service (host I:
# udpout:swarm-host-I.swarm-host:14560+3I .. +3I+2). QGroundControl: set QUADSWARM_OUT to
# udp:ITS-ADDRESS:14550 (a name must resolve in the pod: an unresolvable one stops the agents).
apiVersion: v1
kind: Service
metadata:
  name: router
  labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: router}
spec:
  selector: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: router}
  ports:
    - {name: zenoh, port: 7447, targetPort: 7447, protocol: TCP}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: router
  labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: router}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: router}
  template:
    metadata:
      labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: router}
    spec:
      containers:
        - name: router
          image: quadswarm:latest
          securityContext: {runAsNonRoot: true}
          imagePullPolicy: IfNotPresent
          args: ["router", "--listen", "tcp/0.0.0.0:7447"]
          ports:
            - {containerPort: 7447, protocol: TCP}
---
# headless: every swarm host gets a DNS name of its own, swarm-host-I.swarm-host
apiVersion: v1
kind: Service
metadata:
  name: swarm-host
  labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: swarm-host}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: swarm-host}
  ports:
    - {name: mavlink, port: 14560, protocol: UDP}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: swarm-host
  labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: swarm-host}
spec:
  serviceName: swarm-host
  replicas: 2
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: swarm-host}
  template:
    metadata:
      labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: swarm-host}
    spec:
      containers:
        - name: swarm
          image: quadswarm:latest
          securityContext: {runAsNonRoot: true}
          imagePullPolicy: IfNotPresent
          env:
            - {name: QUADSWARM_OUT, value: "none"}
          command: ["quadswarm-host"]
          args: ["3", "-3", "--layout", "line", "--spacing", "2", "--listen-all", "--swarm", "k8s", "--zenoh-connect", "tcp/router:7447", "--router", "none", "--speedup", "1"]
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: formation
  labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: formation}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: formation}
  template:
    metadata:
      labels: {app.kubernetes.io/name: quadswarm, app.kubernetes.io/component: formation}
    spec:
      containers:
        - name: gcs
          image: quadswarm:latest
          securityContext: {runAsNonRoot: true}
          imagePullPolicy: IfNotPresent
          args: ["gcs", "--url", "udpout:swarm-host-0.swarm-host:14560", "--url", "udpout:swarm-host-0.swarm-host:14561", "--url", "udpout:swarm-host-0.swarm-host:14562", "--url", "udpout:swarm-host-1.swarm-host:14563", "--url", "udpout:swarm-host-1.swarm-host:14564", "--url", "udpout:swarm-host-1.swarm-host:14565", "--start-timeout", "120", "--speedup-hint", "1", "--method", "geometric", "--shape", "circle", "--size", "1.5", "--takeoff-alt", "2", "--path", "0,0,-2;3,0,-2", "--dwell", "8", "--duration", "0"]
