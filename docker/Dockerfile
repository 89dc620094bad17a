# One image for every role of docker/compose.yaml: router, spawn (the agents), gcs. Build from the
# repository root:  docker build -f docker/Dockerfile -t quadswarm .
# UNVERIFIED: written without a container engine to build it on (see the README).
FROM python:3.11-slim
WORKDIR /opt/quadswarm
COPY pyproject.toml README.md ./
COPY quadswarm ./quadswarm
COPY sitl ./sitl
COPY formation ./formation
COPY gcs ./gcs
# warm numba's on-disk cache for the kernel, so agents start without compiling
RUN pip install --no-cache-dir '.[plots]' \
    && python -c "from quadswarm.sitl.vehicle import Vehicle; Vehicle().advance(0.1)"
ENV MAVLINK20=1 PYTHONUNBUFFERED=1
EXPOSE 7447/tcp 14560-14563/udp
ENTRYPOINT ["quadswarm"]
CMD ["--help"]
