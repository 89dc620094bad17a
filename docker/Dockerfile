# One image for every role: agent, spawn, gcs, router. Build from the repository root:
#   docker build -f docker/Dockerfile -t quadswarm .
FROM python:3.11-slim
WORKDIR /opt/quadswarm
COPY pyproject.toml README.md ./
COPY quadswarm ./quadswarm
COPY sitl ./sitl
COPY formation ./formation
COPY gcs ./gcs
RUN pip install --no-cache-dir '.[plots]' \
    && python -c "from quadswarm.sitl.vehicle import Vehicle; Vehicle().advance(0.1)"  # warm the JIT cache
ENV MAVLINK20=1
ENTRYPOINT ["quadswarm"]
CMD ["--help"]
