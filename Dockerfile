# lanechange image: CPU torch, dependencies in their own layer, runs as a non-root user.
# The same image runs the bridge, the mock simulator, training and (profile "cluster") Ray.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# Dependency layer: built from the requirements files generated from pyproject.toml
# (docker/requirements.py), so editing pyproject's lint or test settings does not rebuild it.
# torch comes from the CPU-only index first, so the resolver never pulls a CUDA build.
# WITH_RAY=0 leaves out Ray (evaluate --ray, train --actors, sweep, the cluster profile).
ARG WITH_RAY=1
COPY docker/requirements.txt docker/requirements-ray.txt /tmp/requirements/
RUN pip install --index-url https://download.pytorch.org/whl/cpu "torch==2.13.0" \
 && pip install -r /tmp/requirements/requirements.txt \
 && if [ "$WITH_RAY" = "1" ]; then pip install -r /tmp/requirements/requirements-ray.txt; fi \
 && rm -r /tmp/requirements

# Code layer: the project itself, without dependencies (they are all above).
COPY pyproject.toml README.md ./
COPY bridge ./bridge
COPY planner ./planner
COPY agent ./agent
COPY mock_sim ./mock_sim
COPY lanechange ./lanechange
COPY examples ./examples
RUN pip install --no-deps . \
 && useradd --create-home --uid 10001 lanechange \
 && mkdir -p /results /runs && chown lanechange /results /runs

USER lanechange
WORKDIR /home/lanechange

# The root is read-only under compose: matplotlib's config, numba's cache of compiled kernels
# and the bridge's health record live on the /tmp tmpfs. `lanechange serve` writes the port it
# listens on to LANECHANGE_HEALTH_FILE and the HEALTHCHECK probes that port, so a bridge on
# another port is still checked right.
ENV MPLCONFIGDIR=/tmp/matplotlib \
    NUMBA_CACHE_DIR=/tmp/numba \
    LANECHANGE_HEALTH_FILE=/tmp/lanechange-serve.json

EXPOSE 4567
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
  CMD ["python", "-m", "lanechange.healthcheck"]

# Inside the container the bridge must listen on all interfaces; docker-compose publishes it on
# the host's loopback only (127.0.0.1:4567:4567). With host networking (docker run --network
# host, Linux) this would listen on every host interface: run `lanechange serve --host
# 127.0.0.1` there instead (README, "Docker").
CMD ["lanechange", "serve", "--host", "0.0.0.0", "--port", "4567"]
